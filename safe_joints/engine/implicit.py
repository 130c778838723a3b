"""The integrator's implicit velocity term beyond its constant diagonal.

MuJoCo's ``implicit`` and ``implicitfast`` integrators (``mj_implicitSkip``) realise in a substep
the acceleration ``a`` with

    (M - h qDeriv) a = qfrc_smooth + qfrc_constraint,

``qDeriv`` being the velocity derivative of the smooth forces (``mjd_smooth_vel``): of the actuator
forces (every actuator whose force depends on velocity, of any transmission; MuJoCo drops one while
its ``forcerange`` clamps it), of the passive forces (dof and tendon damping, fluid forces) and,
under ``implicit`` only, of minus the bias forces: the Coriolis and centrifugal terms, which depend
on the state and are not symmetric. ``implicitfast`` leaves those out. Euler keeps joint damping
alone implicit.

The constant diagonal of ``-h qDeriv`` (dof damping, the joint actuators' ``kv``) is
:func:`safe_joints.engine.actuators.implicit_diagonal`. Where a model has more on the controlled
joints' trees (:func:`has_velocity_coupling`), the compiled inverse dynamics evaluates the rest at
every substep with MuJoCo's own ``mjd_smooth_vel`` (:func:`fill_velocity_terms`, into a
:class:`~safe_joints.engine.arrays.VelocityTerms`) and solves with ``M + diag(implicit) + deriv``.
:func:`velocity_matrix` is the same evaluation from Python.
"""

from __future__ import annotations

import mujoco
import numpy as np

from ..core.errors import UnsupportedEnvError
from ..core.jit import kernel
from .arrays import VelocityTerms
from .mjlib import mjd_smooth_vel, smooth_vel

__all__ = ["fill_velocity_terms", "has_velocity_coupling", "kv_dropped", "velocity_matrix", "velocity_terms"]

_AFFINE_OR_NONE = (int(mujoco.mjtGain.mjGAIN_FIXED), int(mujoco.mjtGain.mjGAIN_AFFINE))


def _name(model: mujoco.MjModel, obj: mujoco.mjtObj, idx: int) -> str:
    return mujoco.mj_id2name(model, obj, idx) or f"#{idx}"


def _kind(model: mujoco.MjModel) -> int:
    return int(model.opt.integrator)


def _velocity_dependent(model: mujoco.MjModel, a: int) -> bool:
    """Whether actuator ``a``'s force depends on velocity other than through an affine bias on a joint
    (the part :func:`~safe_joints.engine.actuators.implicit_diagonal` holds): an affine bias ``kv`` on a
    transmission other than a joint, an affine gain's ``kv``, actuator damping on a tendon, or a gain or
    bias that is neither fixed nor affine (muscle, user, ...)."""
    gain, bias = int(model.actuator_gaintype[a]), int(model.actuator_biastype[a])
    joint = int(model.actuator_trntype[a]) == int(mujoco.mjtTrn.mjTRN_JOINT)
    if gain not in _AFFINE_OR_NONE or bias not in (int(mujoco.mjtBias.mjBIAS_NONE), int(mujoco.mjtBias.mjBIAS_AFFINE)):
        return True
    if gain == int(mujoco.mjtGain.mjGAIN_AFFINE) and model.actuator_gainprm[a, 2] != 0:
        return True
    return not joint and bool(model.actuator_biasprm[a, 2] != 0 or model.actuator_damping[a] != 0)


def _clamped_joint_kv(model: mujoco.MjModel, a: int) -> bool:
    """Whether joint actuator ``a`` has an affine bias ``kv`` that MuJoCo leaves out of ``qDeriv`` while its
    force is clamped: a ``forcerange``, or an ``actuatorfrcrange`` on its joint."""
    if int(model.actuator_trntype[a]) != int(mujoco.mjtTrn.mjTRN_JOINT) or model.actuator_biasprm[a, 2] == 0:
        return False
    return bool(model.actuator_forcelimited[a]) or bool(model.jnt_actfrclimited[int(model.actuator_trnid[a, 0])])


def _tendon_jacobian(model: mujoco.MjModel) -> np.ndarray:
    """``(ntendon, nv)`` tendon Jacobians at ``qpos0``."""
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    jac = np.zeros((model.ntendon, model.nv))
    if model.ntendon:
        mujoco.mju_sparse2dense(jac, data.ten_J, model.ten_J_rownnz, model.ten_J_rowadr, model.ten_J_colind)
    return jac


def has_velocity_coupling(model: mujoco.MjModel, tree_dofs: np.ndarray, moments: np.ndarray,
                          pass_through: np.ndarray | None = None) -> bool:
    """Whether the integrator's implicit term on the dofs ``tree_dofs`` (the controlled joints' and their
    trees' other dofs) is more than :func:`~safe_joints.engine.actuators.implicit_diagonal`: always under
    ``implicit`` (Coriolis terms); under ``implicitfast`` when fluid forces, a damped tendon, a
    velocity-dependent actuator that is not an affine joint servo (a tendon gripper), or a pass-through
    joint servo whose force can clamp acts on them.

    ``moments``: ``(nu, nv)``, nonzero where an actuator's moment arm on a dof is nonzero at some sampled
    state. ``pass_through``: ids of the actuators that drive no controlled joint (default: none). MuJoCo
    drops a joint servo's ``kv`` from ``qDeriv`` while its force is clamped (``forcerange``, and the
    joint's ``actuatorfrcrange``); :func:`kv_dropped` follows that for the controlled servos, and the
    implicit term evaluated at every substep does for the pass-through ones (a finger servo).

    Raises :class:`~safe_joints.UnsupportedEnvError` for a nonlinear dof damping on those dofs
    (Euler, implicit, implicitfast) and, where the term is evaluated, for a damped tendon or a
    velocity-dependent actuator that couples them to another kinematic tree.
    """
    kind = _kind(model)
    if kind == int(mujoco.mjtIntegrator.mjINT_RK4) or tree_dofs.size == 0:
        return False
    poly = np.flatnonzero(np.any(model.dof_dampingpoly[tree_dofs] != 0, axis=1))
    if poly.size:
        joint = _name(model, mujoco.mjtObj.mjOBJ_JOINT, int(model.dof_jntid[tree_dofs[poly[0]]]))
        raise UnsupportedEnvError(f"joints coupled to the controlled ones must have linear damping. Got: a damping "
                                  f"polynomial on joint {joint!r}")
    if kind == int(mujoco.mjtIntegrator.mjINT_EULER):
        return False
    on_tree = np.zeros(model.nv, dtype=bool)
    on_tree[tree_dofs] = True
    coupled = kind == int(mujoco.mjtIntegrator.mjINT_IMPLICIT) or model.opt.density > 0 or model.opt.viscosity > 0
    jac = _tendon_jacobian(model)
    rows = [(f"tendon {_name(model, mujoco.mjtObj.mjOBJ_TENDON, t)!r}", jac[t] != 0)
            for t in range(model.ntendon) if model.tendon_damping[t] > 0]
    passing = set() if pass_through is None else set(pass_through.tolist())
    rows += [(f"actuator {_name(model, mujoco.mjtObj.mjOBJ_ACTUATOR, a)!r}", moments[a] != 0)
             for a in range(model.nu)
             if _velocity_dependent(model, a) or (a in passing and _clamped_joint_kv(model, a))]
    for what, touched in rows:
        if not touched[on_tree].any():
            continue
        coupled = True
        if touched[~on_tree].any():
            raise UnsupportedEnvError(
                f"velocity-dependent forces on the controlled joints' trees must act within those trees (the "
                f"integrator's implicit term would couple them to another one). Got: {what} also moves dof "
                f"{int(np.flatnonzero(touched & ~on_tree)[0])}")
    return bool(coupled)


def velocity_terms(model: mujoco.MjModel, data: mujoco.MjData, joint_ids: np.ndarray, coupled: bool) -> VelocityTerms:
    """The :class:`~safe_joints.engine.arrays.VelocityTerms` of a controller of the joints ``joint_ids`` on
    ``model``/``data``; ``coupled`` (:func:`has_velocity_coupling`): evaluated at every substep, else
    ``deriv`` is ``(0, 0)``."""
    nv = model.nv
    limited = model.jnt_actfrclimited[joint_ids] > 0
    return VelocityTerms(
        deriv=np.zeros((nv, nv) if coupled else (0, 0)), qderiv=data.qDeriv,
        rowadr=model.D_rowadr.astype(np.intp), rownnz=model.D_rownnz.astype(np.intp),
        colind=model.D_colind.astype(np.intp),
        frc_low=np.where(limited, model.jnt_actfrcrange[joint_ids, 0], -np.inf),
        frc_high=np.where(limited, model.jnt_actfrcrange[joint_ids, 1], np.inf), h=float(model.opt.timestep),
        bias=int(_kind(model) == int(mujoco.mjtIntegrator.mjINT_IMPLICIT)))


def velocity_matrix(model: mujoco.MjModel, data: mujoco.MjData, bias: bool | None = None) -> np.ndarray:
    """``(nv, nv)`` dense ``-h qDeriv`` at the state and actuator forces in ``data`` (after ``mj_forward``,
    or ``mj_step1`` and ``mj_fwdActuation``): the whole term ``implicit``/``implicitfast`` add to ``M``.
    ``bias``: include the Coriolis terms (default: as the model's integrator does, ``implicit`` only)."""
    if bias is None:
        bias = _kind(model) == int(mujoco.mjtIntegrator.mjINT_IMPLICIT)
    smooth_vel(model, data, bias)
    out = np.zeros((model.nv, model.nv))
    for i in range(model.nv):
        k = slice(model.D_rowadr[i], model.D_rowadr[i] + model.D_rownnz[i])
        out[i, model.D_colind[k]] = -model.opt.timestep * data.qDeriv[k]
    return out


@kernel(inline="always")
def kv_dropped(am, v, i, ctrl, q, dq, gravcomp):
    """Whether MuJoCo leaves controlled actuator ``i``'s ``kv`` share (``am.implicit_kv[i]``) out of ``qDeriv``
    for the control ``ctrl`` at the joint state ``(q, dq)``: while ``forcerange`` clamps its force
    (``mjd_actuator_vel``) and, MuJoCo 4.2 quirk (measured, ``tests/test_actuators.py``), while the joint's
    ``actuatorfrcrange`` clamps the joint torque. ``am``: the ActuatorModel, ``v``: the VelocityTerms;
    ``gravcomp``: ``qfrc_gravcomp`` at the joint's dof."""
    u = min(max(ctrl, am.ctrl_low[i]), am.ctrl_high[i])
    force = am.gain[i] * u + am.bias0[i] + am.bias_q[i] * q + am.bias_dq[i] * dq
    if force <= am.force_low[i] or force >= am.force_high[i]:
        return True
    tau = am.gear[i] * force + am.gravcomp[i] * gravcomp
    return tau <= v.frc_low[i] or tau >= v.frc_high[i]


@kernel
def fill_velocity_terms(mp, dp, c):
    """``c.velocity.deriv`` on the rows of G and C at the substep's state: ``-h qDeriv - diag(c.implicit)``
    (``c`` a :class:`~safe_joints.engine.arrays.ControlArrays`), with each controlled actuator's ``kv``
    share (``implicit_kv``) kept as if its force were not clamped: the controls asked for are unclamped
    ones (:func:`~safe_joints.engine.inverse_dynamics.native_accel` takes the share out for given
    controls that clamp). Needs ``mj_fwdActuation`` of the substep: the other actuators' forces decide
    which of them MuJoCo drops, as it will at the end of the substep."""
    v = c.velocity
    mjd_smooth_vel(mp, dp, v.bias)
    D = v.deriv
    for i in c.block_dofs:
        for j in range(D.shape[1]):
            D[i, j] = 0.0
        for k in range(v.rowadr[i], v.rowadr[i] + v.rownnz[i]):
            D[i, v.colind[k]] = -v.h * v.qderiv[k]
        D[i, i] -= c.implicit[i]
    am = c.actuators
    for i in range(c.dofs.shape[0]):
        g = c.dofs[i]
        if kv_dropped(am, v, i, c.ctrl[c.acts[i]], c.qpos[c.qadr[i]], c.qvel[g], c.qfrc_gravcomp[g]):
            D[g, g] += am.implicit_kv[i]  # MuJoCo left it out at the controls of this call: put it back
