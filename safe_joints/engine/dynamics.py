"""What the controlled joints' actuators can always do: :func:`estimate_ddq_max`.

The joints themselves are chosen by :func:`safe_joints.engine.selection.select_joints`; the controls
that realise a commanded acceleration are set by :class:`safe_joints.engine.controller.AccelerationController`.
"""

from __future__ import annotations

from typing import NamedTuple

import mujoco
import numpy as np
import numpy.typing as npt

from ..core.errors import UnsupportedEnvError
from .actuators import implicit_diagonal, torque_interval
from .selection import JointSelection, select_joints

__all__ = ["common_scale", "deliverable_fraction", "estimate_ddq_max", "state_terms"]

EDGE = 0.05  # fraction of a joint's range at each end left out of the sampled positions (see below)


def _reduced_inertia(full: np.ndarray, implicit: np.ndarray, dofs: np.ndarray, tree: np.ndarray) -> tuple:
    """``(S, K)``: the Schur complement ``S = Mt_GG - Mt_GC Mt_CC^-1 Mt_CG`` (the inertia the
    controlled dofs G feel when the tree dofs C move freely) and ``K = Mt_GC Mt_CC^-1``, with
    ``Mt = M + diag(implicit)``."""
    mt = full + np.diag(implicit)
    gg = mt[np.ix_(dofs, dofs)]
    if tree.size == 0:
        return gg, np.zeros((dofs.size, 0))
    k = np.linalg.solve(mt[np.ix_(tree, tree)], mt[np.ix_(tree, dofs)]).T
    return gg - k @ mt[np.ix_(tree, dofs)], k


def state_terms(model: mujoco.MjModel, data: mujoco.MjData, sel: JointSelection, implicit: np.ndarray,
                full: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(S, K, load, interval)`` at the state in ``data`` (``mj_forward`` is called here): ``S`` the
    ``(n, n)`` inertia the controlled joints feel and ``K`` its tree coupling (:func:`_reduced_inertia`),
    ``load`` the ``(n,)`` torque that holds them at zero acceleration (bias, passive and tree forces, N m),
    ``interval`` the ``(n, 2)`` torques their actuators can give there
    (:func:`~safe_joints.engine.actuators.torque_interval`). ``implicit``:
    :func:`~safe_joints.engine.actuators.implicit_diagonal`; ``full``: ``(nv, nv)`` scratch."""
    am, dofs = sel.actuators, sel.dof_adr
    mujoco.mj_forward(model, data)
    mujoco.mj_fullM(model, data, full)
    S, K = _reduced_inertia(full, implicit, dofs, sel.tree_dofs)
    net = data.qfrc_passive - data.qfrc_bias
    load = -net[dofs] + K @ net[sel.tree_dofs]
    q, dq = data.qpos[sel.qpos_adr], data.qvel[dofs]
    interval = np.array([torque_interval(am, j, q[j], dq[j], data.qfrc_gravcomp[dofs[j]]) for j in range(sel.n)])
    return S, K, load, interval


def common_scale(mats: np.ndarray, spares: np.ndarray, tau: np.ndarray) -> tuple[float, np.ndarray]:
    """``(t, shape)``: accelerations in the shape ``tau / S_jj`` (rad/s² per unit ``t``; ``S`` = ``mats[0]``,
    the inertia the joints feel at the first sample) and the largest ``t`` for which ``|S| t shape`` fits
    every row's spare torque at every sample (``mats`` ``(samples, n, n)`` of ``|S|``, ``spares``
    ``(samples, n)`` N m): all joints accelerating at once, the worst signs."""
    shape = tau / np.diagonal(mats[0])
    return float(np.min(spares / (mats @ shape))), shape


class _Samples(NamedTuple):
    """What :func:`_sample` saw: per sampled state ``|S|`` (``(samples, n, n)``) and the spare torque
    ``min(hi - load, load - lo) - friction`` (``(samples, n)``), and ``tau_max`` (``(n,)``) at ``qpos0``."""

    mats: np.ndarray
    spares: np.ndarray
    tau_max: np.ndarray


def _sample(model: mujoco.MjModel, sel: JointSelection, dq_max: np.ndarray, samples: int, seed: int) -> _Samples:
    """The torque demand of the controlled joints at ``samples`` states (see :func:`estimate_ddq_max`).

    Reads the model's dynamics through ``mj_forward`` (bodies' masses, inertias and frames, joint
    axes, armature, stiffness, springs, damping, gravity, gravity compensation, fluid forces), its
    ``qpos0`` and ``dof_frictionloss``: what ``safe_joints.engine.model_watch.DYNAMICS_FIELDS`` watches."""
    dofs, tree = sel.dof_adr, sel.tree_dofs
    implicit = implicit_diagonal(model)
    # dof friction is a constraint (qfrc_constraint) the inverse dynamics cancels: up to frictionloss, N m
    friction = model.dof_frictionloss
    rng = np.random.default_rng(seed)
    data = mujoco.MjData(model)
    full = np.zeros((model.nv, model.nv))
    width = sel.q_high - sel.q_low
    low = np.where(sel.limited, sel.q_low + EDGE * width, -np.pi)
    high = np.where(sel.limited, sel.q_high - EDGE * width, np.pi)
    mats, spares, tau_max = [], [], None
    for i in range(samples):
        data.qpos[:] = model.qpos0
        data.qvel[:] = 0.0
        if i > 0:
            data.qpos[sel.qpos_adr] = rng.uniform(low, high)
            data.qvel[dofs] = rng.uniform(-dq_max, dq_max)
        S, K, load, interval = state_terms(model, data, sel, implicit, full)
        if i == 0:
            tau_max = np.minimum(-interval[:, 0], interval[:, 1])
        mats.append(np.abs(S))
        spares.append(np.minimum(interval[:, 1] - load, load - interval[:, 0]) - friction[dofs]
                      - np.abs(K) @ friction[tree])
    return _Samples(np.array(mats), np.array(spares), tau_max)


def estimate_ddq_max(model: mujoco.MjModel, selection: JointSelection | None = None, *,
                     dq_max: npt.ArrayLike = 0.0, samples: int = 256, safety: float = 0.5, seed: int = 0) -> np.ndarray:
    """Acceleration each selected joint can always reach with its actuators, rad/s², ``(n,)``.

    Samples ``samples`` states: positions uniform in the joint ranges without their outer
    :data:`EDGE` (5 %) at each end (``±pi`` for unlimited joints; the other dofs at ``qpos0``) and
    velocities ``|dq| <= dq_max``. At each state the actuator's torque interval ``[lo, hi]``
    (:func:`~safe_joints.engine.actuators.torque_interval`: control range, state-dependent servo bias,
    ``forcerange``, ``actuatorfrcrange``) must cover ``tau = S a + load`` with ``S`` the inertia
    the joint feels (mass matrix plus the integrator's implicit term, reduced over the uncontrolled
    dofs of its tree) and ``load`` the bias, passive and tree forces, with ``frictionloss`` (N m) to
    spare on each side. The result is ``s * r`` with
    ``r_j = tau_max_j / S_jj(qpos0)`` (``tau_max = min(-lo, hi)`` at ``qpos0``, at rest) and the
    largest ``s`` such that every row satisfies ``sum_j |S_ij| s r_j <= min(hi_i - load_i,
    load_i - lo_i) - frictionloss_i`` at every sample, times ``safety``: the default 0.5 keeps half of the torque
    in reserve for contact forces, model error and the range edges left out of the samples (a
    servo whose control range equals the joint range pushes outward only weakly near a limit).

    Raises :class:`~safe_joints.UnsupportedEnvError` if an actuator's torque range at ``qpos0`` is
    unbounded (give the selection a user's ``torque_limits``) or one-sided, or it cannot even hold
    its joint at some sampled state.
    """
    sel = select_joints(model) if selection is None else selection
    dq_max = np.broadcast_to(np.asarray(dq_max, dtype=np.float64), (sel.n,))
    mats, spares, tau_max = _sample(model, sel, dq_max, samples, seed)
    unlimited = np.flatnonzero(~np.isfinite(tau_max))
    if unlimited.size:  # (a servo's target range bounds its torque at a state: that one is taken)
        raise UnsupportedEnvError(
            f"the actuator of joint {sel.names[int(unlimited[0])]!r} must have a torque limit to estimate "
            "ddq_max: it has none in the model (actuator forcerange, joint actuatorfrcrange or control "
            "range); pass torque_limits=[...] (N m per joint, e.g. the datasheet's) or ddq_max. Got: "
            f"tau_max {tau_max} N m at qpos0")
    if np.any(tau_max <= 0):
        raise UnsupportedEnvError(
            "actuators must have a two-sided torque range (control range, forcerange or actuatorfrcrange) "
            f"to estimate ddq_max. Got: tau_max {tau_max}")
    if np.any(spares <= 0):
        i, j = np.unravel_index(int(np.argmin(spares)), spares.shape)
        raise UnsupportedEnvError(
            f"actuators must be able to hold the joints. Got: joint {sel.names[j]!r} has {spares[i, j]:.4g} N m "
            f"of torque to spare (range minus load and frictionloss) at a sampled state")
    scale, shape = common_scale(mats, spares, tau_max)
    return safety * scale * shape


def deliverable_fraction(model: mujoco.MjModel, selection: JointSelection, ddq_max: npt.ArrayLike, *,
                         dq_max: npt.ArrayLike = 0.0, samples: int = 256, seed: int = 0) -> float:
    """The largest ``t`` such that the actuators deliver every acceleration ``|a_j| <= t ddq_max_j``
    (rad/s²) at each of :func:`estimate_ddq_max`'s sampled states (the same samples, the same
    torque rows, all joints at once with the worst signs): ``>= 1`` when ``ddq_max`` is deliverable
    there, ``<= 0`` when some joint cannot even be held. Raises nothing."""
    dq_max = np.broadcast_to(np.asarray(dq_max, dtype=np.float64), (selection.n,))
    mats, spares, _ = _sample(model, selection, dq_max, samples, seed)
    demand = mats @ np.asarray(ddq_max, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(demand > 0, spares / demand, np.where(spares >= 0, np.inf, -np.inf))
    ratio = np.where(np.isnan(ratio), -np.inf, ratio)
    return float(np.min(ratio)) if ratio.size else float("inf")
