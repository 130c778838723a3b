"""What the controlled joints' actuators can do: MuJoCo's actuator force law, in one place.

For an actuator with a joint transmission on a hinge or slide joint, MuJoCo 4 (``mj_fwdActuation``)
computes, with ``length = gear q`` and ``velocity = gear dq``::

    c     = clip(ctrl, ctrlrange)                                  (unless mjDSBL_CLAMPCTRL)
    force = clip(gainprm[0] c + biasprm[0] + biasprm[1] length + biasprm[2] velocity, forcerange)
    qfrc_actuator[dof] = clip(gear force [+ qfrc_gravcomp[dof] if jnt_actgravcomp], actuatorfrcrange)

for ``gaintype`` fixed and ``biastype`` none or affine. ``<motor>`` (gain 1, no bias),
``<position>`` (gain ``kp``, bias ``(0, -kp, -kv)``), ``<velocity>`` (gain ``kv``, bias
``(0, 0, -kv)``) and affine ``<general>`` actuators all have this form; the compiler turns a
``<position dampratio=...>`` into ``kv`` (``biasprm[2] < 0`` in the compiled model, checked in
``tests/test_actuators.py``). Per unit of *joint* state the force is therefore
``gain c + bias0 + bias_q q + bias_dq dq`` with ``bias_q = gear biasprm[1]`` and
``bias_dq = gear biasprm[2]``.

:class:`ActuatorModel` holds those numbers for the controlled joints as arrays (a NamedTuple, so
numba kernels take it); :func:`joint_torque`, :func:`torque_interval` and
:func:`control_for_torque` are the force law, its range at the current state and its inverse, and
:func:`implicit_diagonal` is the part of it that the integrators treat implicitly;
:func:`capacity_range` is where in a joint's range the law, its control clipped to ``ctrlrange``,
still covers a given torque interval at every velocity up to ``dq_max`` (a position servo's target
cannot be set beyond its ``ctrlrange``, so near the end of that range the servo cannot push further).
Actuators with
an activation state, muscles, user or other nonlinear gains, and non-joint transmissions cannot
be inverted this way: :func:`check_controllable` refuses them with an
:class:`~safe_joints.UnsupportedEnvError`.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import mujoco
import numpy as np

from ..core.errors import UnsupportedEnvError
from ..core.jit import kernel

__all__ = ["ActuatorModel", "actuator_model", "capacity_range", "check_controllable", "implicit_diagonal",
           "joint_torque", "torque_interval", "control_for_torque", "torque_limit"]



class ActuatorModel(NamedTuple):
    """The controlled joints' actuators, one entry per joint; float64 ``(n,)`` unless stated.

    Attributes:
        ids: actuator ids (intp).
        dofs: dof of the driven joint (intp).
        gear: transmission ``gear[0]``: joint torque per unit actuator force.
        gain: actuator force per unit control (``gainprm[0]``).
        bias0: constant actuator force (``biasprm[0]``).
        bias_q: actuator force per unit joint position (``gear biasprm[1]``, ``-gear kp`` for a servo).
        bias_dq: actuator force per unit joint velocity (``gear biasprm[2]``, ``-gear kv``).
        ctrl_low, ctrl_high: control range (``±inf`` if unlimited or clamping is disabled).
        force_low, force_high: actuator ``forcerange`` (``±inf`` if not forcelimited).
        torque_low, torque_high: the joint's ``actuatorfrcrange`` (``±inf`` if not limited), narrowed
            to a user's ``torque_limits`` (:func:`actuator_model`).
        gravcomp: 1.0 where the joint has ``actuatorgravcomp`` (``qfrc_gravcomp`` is then part of
            the actuator torque, inside its clamp, instead of the passive force), else 0.0.
        implicit_kv: ``-h gear bias_dq`` (``h gear^2 kv`` for a servo) under implicit(fast), else 0:
            this actuator's share of :func:`implicit_diagonal` at its dof, which MuJoCo drops while
            ``forcerange`` clamps the force or ``actuatorfrcrange`` the joint torque.
    """

    ids: np.ndarray
    dofs: np.ndarray
    gear: np.ndarray
    gain: np.ndarray
    bias0: np.ndarray
    bias_q: np.ndarray
    bias_dq: np.ndarray
    ctrl_low: np.ndarray
    ctrl_high: np.ndarray
    force_low: np.ndarray
    force_high: np.ndarray
    torque_low: np.ndarray
    torque_high: np.ndarray
    gravcomp: np.ndarray
    implicit_kv: np.ndarray

    @property
    def n(self) -> int:
        """Number of actuators described."""
        return int(self.ids.shape[0])


def _name(model: mujoco.MjModel, obj: mujoco.mjtObj, idx: int) -> str:
    return mujoco.mj_id2name(model, obj, idx) or f"#{idx}"


def check_controllable(model: mujoco.MjModel, a: int) -> None:
    """Raise :class:`UnsupportedEnvError` unless actuator ``a`` follows the affine law above.

    Refused, naming the actuator and what it is: a transmission other than ``joint`` (tendon,
    site, body, slider-crank, joint-in-parent), an activation state (``dyntype`` integrator,
    filter, filterexact, muscle, ...: ``<intvelocity>``, ``<cylinder>``, ``<muscle>``), a gain
    other than fixed (affine, muscle, user, ...), a bias other than none/affine, a zero gain,
    a control delay, a nonlinear damping polynomial, several controls, or a plugin.
    """
    name = _name(model, mujoco.mjtObj.mjOBJ_ACTUATOR, a)
    trn = int(model.actuator_trntype[a])
    if trn != int(mujoco.mjtTrn.mjTRN_JOINT):
        raise UnsupportedEnvError(
            f"actuator {name!r} of a controlled joint must drive it directly (transmission joint). "
            f"Got: {mujoco.mjtTrn(trn).name} transmission")
    gain, bias = int(model.actuator_gaintype[a]), int(model.actuator_biastype[a])
    if gain != int(mujoco.mjtGain.mjGAIN_FIXED) or bias not in (int(mujoco.mjtBias.mjBIAS_NONE),
                                                                int(mujoco.mjtBias.mjBIAS_AFFINE)):
        raise UnsupportedEnvError(
            f"actuator {name!r} of a controlled joint must be affine in its control (gaintype fixed, biastype "
            f"none or affine). Got: {mujoco.mjtGain(gain).name}, {mujoco.mjtBias(bias).name}")
    dyn = int(model.actuator_dyntype[a])
    if dyn != int(mujoco.mjtDyn.mjDYN_NONE):
        raise UnsupportedEnvError(
            f"actuator {name!r} of a controlled joint must have no activation state (dyntype none). "
            f"Got: dyntype {mujoco.mjtDyn(dyn).name}")
    checks = (
        (model.actuator_gainprm[a, 0] != 0.0, "a nonzero gain", f"gainprm[0] = {model.actuator_gainprm[a, 0]}"),
        (model.actuator_delay[a] == 0, "no control delay", f"delay {model.actuator_delay[a]}"),
        (model.actuator_ctrlnum[a] == 1, "one control", f"{model.actuator_ctrlnum[a]} controls"),
        (model.actuator_plugin[a] < 0, "no plugin", f"plugin {model.actuator_plugin[a]}"),
        (not np.any(model.actuator_dampingpoly[a]), "a linear damping", "a damping polynomial"),
    )
    for ok, want, got in checks:
        if not ok:
            raise UnsupportedEnvError(f"actuator {name!r} of a controlled joint must have {want}. Got: {got}")


def actuator_model(model: mujoco.MjModel, actuator_ids: np.ndarray,
                   torque_limits: np.ndarray | None = None) -> ActuatorModel:
    """The :class:`ActuatorModel` of ``actuator_ids`` (each checked by :func:`check_controllable`).

    ``torque_limits``: N m, ``(n,)`` positive, a limit of each joint's actuator torque given by the
    user (a datasheet's, for a model without one): it narrows ``torque_low``/``torque_high`` to
    ``±torque_limits`` (with the joint's ``actuatorfrcrange`` the tighter binds). MuJoCo does not
    enforce it; the wrapper never asks for more (:func:`control_for_torque` clips to it), so every
    control it sets produces a torque within it.
    """
    acts = np.asarray(actuator_ids, dtype=np.intp)
    for a in acts:
        check_controllable(model, int(a))
    joints = model.actuator_trnid[acts, 0]
    gear = model.actuator_gear[acts, 0].astype(np.float64)
    affine = model.actuator_biastype[acts] == int(mujoco.mjtBias.mjBIAS_AFFINE)
    bias = np.where(affine[:, None], model.actuator_biasprm[acts, :3], 0.0)
    clamp = not model.opt.disableflags & int(mujoco.mjtDisableBit.mjDSBL_CLAMPCTRL)
    ctrl_limited = (model.actuator_ctrllimited[acts] > 0) & clamp
    force_limited = model.actuator_forcelimited[acts] > 0
    torque_limited = model.jnt_actfrclimited[joints] > 0
    inf = np.full(acts.shape[0], np.inf)
    user = inf if torque_limits is None else np.asarray(torque_limits, dtype=np.float64)
    bias_dq = gear * bias[:, 2]
    return ActuatorModel(
        ids=acts, dofs=model.jnt_dofadr[joints].astype(np.intp), gear=gear,
        gain=model.actuator_gainprm[acts, 0].astype(np.float64), bias0=bias[:, 0].copy(),
        bias_q=gear * bias[:, 1], bias_dq=bias_dq,
        ctrl_low=np.where(ctrl_limited, model.actuator_ctrlrange[acts, 0], -inf),
        ctrl_high=np.where(ctrl_limited, model.actuator_ctrlrange[acts, 1], inf),
        force_low=np.where(force_limited, model.actuator_forcerange[acts, 0], -inf),
        force_high=np.where(force_limited, model.actuator_forcerange[acts, 1], inf),
        torque_low=np.maximum(np.where(torque_limited, model.jnt_actfrcrange[joints, 0], -inf), -user),
        torque_high=np.minimum(np.where(torque_limited, model.jnt_actfrcrange[joints, 1], inf), user),
        gravcomp=model.jnt_actgravcomp[joints].astype(np.float64),
        implicit_kv=-model.opt.timestep * gear * bias_dq * _implicit_actuation(model)
        * np.array([_enabled(model, int(a)) for a in acts], dtype=np.float64),
    )


def torque_limit(am: ActuatorModel) -> np.ndarray:
    """Largest joint torque each actuator can give in both directions whatever the state, N m, ``(n,)``
    (``inf`` where nothing limits it): the one reading of an actuator's torque limit.

    The actuator's ``forcerange`` times ``|gear|`` and the joint's ``actuatorfrcrange`` (with a
    user's ``torque_limits``, see :func:`actuator_model`): the tighter binds. An actuator whose force
    does not depend on the state (a motor: no ``bias_q``, ``bias_dq``) is also limited by its control
    range, ``gear (gain ctrlrange + bias0)``. A servo's control range is a target range: it limits
    the torque only through the state (``kp (target - q)``), not by a fixed amount, so it is not a
    torque limit.
    """
    gear = np.abs(am.gear)
    limit = np.minimum(np.minimum(-am.force_low, am.force_high) * gear, np.minimum(-am.torque_low, am.torque_high))
    fixed = (am.bias_q == 0.0) & (am.bias_dq == 0.0)
    with np.errstate(invalid="ignore"):  # gain * inf + bias0 with an unlimited control range
        ends = am.gear * (am.gain * np.stack([am.ctrl_low, am.ctrl_high]) + am.bias0)
    by_ctrl = np.minimum(-ends.min(axis=0), ends.max(axis=0))
    return np.where(fixed, np.minimum(limit, by_ctrl), limit)


def capacity_range(am: ActuatorModel, need_low: np.ndarray, need_high: np.ndarray,
                   dq_max: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(q_low, q_high)``, ``(n,)`` each (rad, or m for a slide joint): the joint positions at which
    each actuator's torque, its control anywhere in ``ctrlrange``, reaches both ends of
    ``[need_low, need_high]`` (N m, ``(n,)``) at every velocity ``|dq| <= dq_max`` (rad/s, ``(n,)``).

    Before the clamps the joint torque is ``gear (gain c + bias0 + bias_q q + bias_dq dq)``, affine in
    the control ``c``, the position and the velocity, so over ``c`` in ``ctrlrange`` its largest value
    is ``top + gear bias_q q + gear bias_dq dq`` (``top = max(gear gain c_low, gear gain c_high) + gear
    bias0``) and its smallest ``bottom + ...``. The worst velocity takes ``|gear bias_dq| dq_max`` off
    both ends (a servo's ``kv`` damps the motion either way), so with ``k = gear bias_q`` (``-gear^2 kp``
    for a servo) the conditions ``top + k q - |gear bias_dq| dq_max >= need_high`` and
    ``bottom + k q + |gear bias_dq| dq_max <= need_low`` bound ``q`` on one side each: a servo
    (``k < 0``) gives ``q_high = (need_high - top + |gear bias_dq| dq_max) / k`` and ``q_low =
    (need_low - bottom - |gear bias_dq| dq_max) / k``. Exact (no sampling), and linear in the needs.

    The clamps (``forcerange``, ``actuatorfrcrange``, a user's ``torque_limits``) bound the torque
    independently of the state: :func:`torque_limit`, counted by the estimates of ``ddq_max``, not here.
    Where the torque does not depend on the position (``k = 0``) no position is better than another: a
    motor gets ``(-inf, inf)`` (its control range limits the torque by a fixed amount, which
    :func:`torque_limit` and the torque checks count); a velocity servo (``bias_dq != 0``: ``kv (c - dq)``)
    gets ``(-inf, inf)`` where ``top - |gear bias_dq| dq_max >= need_high`` and ``bottom + ... <= need_low``
    (its target range reaches the needs at the worst velocity), else ``(inf, -inf)``. ``q_low > q_high``
    means no position will do. Gravity compensation through the actuator (``actuatorgravcomp``) is not part
    of this law: subtract it from the needs.
    """
    need_low, need_high = np.asarray(need_low, dtype=np.float64), np.asarray(need_high, dtype=np.float64)
    with np.errstate(invalid="ignore"):  # gain * inf with an unlimited control range
        ends = am.gear * am.gain * np.stack([am.ctrl_low, am.ctrl_high]) + am.gear * am.bias0
    ends = np.where(np.isnan(ends), 0.0, ends)
    top, bottom = ends.max(axis=0), ends.min(axis=0)
    k = am.gear * am.bias_q
    rate = np.abs(am.gear * am.bias_dq) * np.asarray(dq_max, dtype=np.float64)
    safe = np.where(k == 0.0, 1.0, k)
    with np.errstate(invalid="ignore"):  # inf - inf where the control range is unlimited
        by_high = (need_high - top + rate) / safe  # where the top end reaches need_high
        by_low = (need_low - bottom - rate) / safe  # where the bottom end reaches need_low
    by_high = np.where(np.isnan(by_high), np.where(k < 0, np.inf, -np.inf), by_high)
    by_low = np.where(np.isnan(by_low), np.where(k < 0, -np.inf, np.inf), by_low)
    q_low = np.where(k < 0, by_low, np.where(k > 0, by_high, -np.inf))
    q_high = np.where(k < 0, by_high, np.where(k > 0, by_low, np.inf))
    # a velocity servo's target range bounds its torque at the worst velocity, wherever the joint is
    short = (k == 0.0) & (am.bias_dq != 0.0) & ((top - rate < need_high) | (bottom + rate > need_low))
    return np.where(short, np.inf, q_low), np.where(short, -np.inf, q_high)


def _integrator(model: mujoco.MjModel) -> str:
    return mujoco.mjtIntegrator(int(model.opt.integrator)).name


def implicit_diagonal(model: mujoco.MjModel) -> np.ndarray:
    """``(nv,)`` ``h (damping - d qfrc_actuator / d dq)``: what the integrator treats implicitly on the diagonal.

    An acceleration ``a`` of the substep is realised by the generalised force
    ``(M + diag(implicit_diagonal)) a`` (plus, where :mod:`safe_joints.engine.implicit` finds more, its
    state-dependent rest). From MuJoCo 4's ``mj_EulerSkip``, ``mj_implicitSkip``,
    ``mjd_passive_vel`` and ``mjd_actuator_vel``:

    * Euler: ``M + h diag(dof_damping + actuator damping gear^2)`` (joint damping only, none with
      ``mjDSBL_EULERDAMP`` or ``mjDSBL_DAMPER``);
    * implicitfast and implicit: ``M - h qDeriv`` with ``qDeriv`` the velocity derivative of passive and
      actuator forces (implicit: and of minus the bias forces). Its constant diagonal is this: the same
      damping (unless ``mjDSBL_DAMPER``) plus, for every joint-transmission actuator with an affine bias,
      ``-gear^2 biasprm[2]`` (``gear^2 kv`` for a servo), unless actuation or the actuator's group is
      disabled. MuJoCo drops an actuator's term while its force is clamped by ``forcerange`` and (4.2,
      measured) while its joint's ``actuatorfrcrange`` clamps the joint torque
      (:func:`safe_joints.engine.implicit.kv_dropped`); this diagonal assumes the unclamped case, where a
      commanded acceleration can be realised at all. Fixed gains have no velocity term.
      Coriolis terms (implicit), tendon damping, fluid forces and non-joint actuators enter ``qDeriv``
      off the diagonal and with the state: :func:`safe_joints.engine.implicit.has_velocity_coupling`;
    * RK4: nothing (zeros).
    """
    kind = _integrator(model)
    out = np.zeros(model.nv)
    if kind not in ("mjINT_EULER", "mjINT_IMPLICITFAST", "mjINT_IMPLICIT"):
        return out
    flags = int(model.opt.disableflags)
    damper_off = flags & int(mujoco.mjtDisableBit.mjDSBL_DAMPER)
    if not damper_off and not (kind == "mjINT_EULER" and flags & int(mujoco.mjtDisableBit.mjDSBL_EULERDAMP)):
        out += model.dof_damping
        for a in _joint_actuators(model):  # actuator damping is inherited by its joint (mj_actuatorDamping)
            gear = model.actuator_gear[a, 0]
            out[model.jnt_dofadr[model.actuator_trnid[a, 0]]] += model.actuator_damping[a] * gear * gear
    if _implicit_actuation(model):
        for a in _joint_actuators(model):
            if model.actuator_biastype[a] == int(mujoco.mjtBias.mjBIAS_AFFINE) and _enabled(model, a):
                gear = model.actuator_gear[a, 0]
                out[model.jnt_dofadr[model.actuator_trnid[a, 0]]] -= gear * gear * model.actuator_biasprm[a, 2]
    return model.opt.timestep * out


def _implicit_actuation(model: mujoco.MjModel) -> float:
    """1.0 when the integrator treats actuator velocity terms implicitly (implicit(fast), actuation on)."""
    off = int(model.opt.disableflags) & int(mujoco.mjtDisableBit.mjDSBL_ACTUATION)
    return 1.0 if _integrator(model) in ("mjINT_IMPLICITFAST", "mjINT_IMPLICIT") and not off else 0.0


def _enabled(model: mujoco.MjModel, a: int) -> bool:
    group = int(model.actuator_group[a])
    return not (0 <= group < 31 and (int(model.opt.disableactuator) >> group) & 1)


def _joint_actuators(model: mujoco.MjModel) -> list[int]:
    """Actuators with a joint transmission on a hinge or slide joint."""
    one_dof = (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))
    return [a for a in range(model.nu) if model.actuator_trntype[a] == int(mujoco.mjtTrn.mjTRN_JOINT)
            and model.jnt_type[model.actuator_trnid[a, 0]] in one_dof]


# ---------------------------------------------------------------- the force law (compiled)
@kernel(inline="always")
def _clamp(x, lo, hi):
    return min(max(x, lo), hi)


@kernel(inline="always")
def _clamp_interval(lo, hi, r_lo, r_hi):
    """The image of ``[lo, hi]`` under ``clip(., r_lo, r_hi)``."""
    return _clamp(lo, r_lo, r_hi), _clamp(hi, r_lo, r_hi)


@kernel(inline="always")
def joint_torque(am, i, ctrl, q, dq, gravcomp):
    """``qfrc_actuator`` at joint ``i`` for the control ``ctrl`` at joint state ``(q, dq)``.

    ``gravcomp``: ``qfrc_gravcomp`` at the joint's dof (used only where ``am.gravcomp[i]``).
    """
    c = _clamp(ctrl, am.ctrl_low[i], am.ctrl_high[i])
    force = am.gain[i] * c + am.bias0[i] + am.bias_q[i] * q + am.bias_dq[i] * dq
    tau = am.gear[i] * _clamp(force, am.force_low[i], am.force_high[i])
    tau += am.gravcomp[i] * gravcomp
    return _clamp(tau, am.torque_low[i], am.torque_high[i])


@kernel(inline="always")
def torque_interval(am, i, q, dq, gravcomp):
    """``(low, high)``: the ``qfrc_actuator`` joint ``i``'s actuator can produce at ``(q, dq)``.

    The control range mapped through the gain and the state-dependent bias (for a servo the
    control is a target, so this interval moves with the state), then the actuator's force range,
    the gear, gravity compensation and the joint's ``actuatorfrcrange``.
    """
    bias = am.bias0[i] + am.bias_q[i] * q + am.bias_dq[i] * dq
    g = am.gain[i]
    f1 = g * am.ctrl_low[i] + bias
    f2 = g * am.ctrl_high[i] + bias
    lo, hi = _clamp_interval(min(f1, f2), max(f1, f2), am.force_low[i], am.force_high[i])
    t1, t2 = am.gear[i] * lo, am.gear[i] * hi
    lo, hi = min(t1, t2), max(t1, t2)
    lo += am.gravcomp[i] * gravcomp
    hi += am.gravcomp[i] * gravcomp
    return _clamp_interval(lo, hi, am.torque_low[i], am.torque_high[i])


@kernel(inline="always")
def control_for_torque(am, i, tau, q, dq, gravcomp):
    """``(ctrl, saturated)``: the control whose :func:`joint_torque` at ``(q, dq)`` is ``tau``.

    When ``tau`` is outside :func:`torque_interval`, the control of the nearest reachable torque
    and ``saturated = True``.
    """
    lo, hi = torque_interval(am, i, q, dq, gravcomp)
    saturated = False
    if tau < lo:
        tau, saturated = lo, True
    elif tau > hi:
        tau, saturated = hi, True
    tau -= am.gravcomp[i] * gravcomp
    force = tau / am.gear[i]
    c = (force - (am.bias0[i] + am.bias_q[i] * q + am.bias_dq[i] * dq)) / am.gain[i]
    if not math.isfinite(c):  # an infinite reachable torque cannot be asked for; keep the range's side
        c = am.ctrl_high[i] if c > 0 else am.ctrl_low[i]
    return _clamp(c, am.ctrl_low[i], am.ctrl_high[i]), saturated
