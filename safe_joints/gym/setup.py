"""What :class:`~safe_joints.SafeJointsWrapper` derives from its options and the env's model (private).

Pure functions of the robot's limits and the wrapper's options: the limits its bounds enforce (the
nominal ones narrowed by the margins and the Euler/implicitfast half substep), the check of ``wbar``
against their :func:`~safe_joints.max_wbar`, the check of the disturbances attached to the same
env against ``wbar``, the check that a model changed between episodes still delivers a given
``ddq_max``, and the checks of disabled actuators (which MuJoCo skips silently) and of ``frame_skip``.
"""

from __future__ import annotations

from collections.abc import Sequence

import mujoco
import numpy as np

from ..core.errors import LimitsError, ParameterError, UnsupportedEnvError
from ..core.limits import JointLimits
from ..engine.capacity import HeldRange
from ..engine.dynamics import deliverable_fraction
from ..engine.selection import JointSelection

__all__ = ["check_actuation_enabled", "check_frame_skip", "deliverable_ddq_max", "disturbance_excess",
           "limits_for_bounds"]


def limits_for_bounds(limits: JointLimits, names: Sequence[str], limited: np.ndarray, dt: float, half_h: float,
                      position_margin: np.ndarray, velocity_margin: np.ndarray,
                      held: HeldRange | None = None) -> JointLimits:
    """The limits the bounds enforce, from the nominal ``limits`` (``(n,)`` each):

    * velocity: ``dq_max - velocity_margin``;
    * position, limited joints: the range, first cut to ``held`` (where the actuators can give every
      torque the bounds may ask for, :func:`~safe_joints.engine.capacity.held_range`; a range of the
      joint position ``q`` itself), then narrowed on each side by ``half_h (dq_max - velocity_margin)
      + position_margin`` (``half_h``: ``h / 2`` under Euler/implicitfast, whose position update
      ``q' = q + h dq'`` the bounds model at ``p = q - h dq / 2``; 0 under RK4);
    * position, unlimited joints (``limited`` False): a virtual range so wide that it never binds
      (their bounds are computed at ``p = 0``).

    Raises :class:`~safe_joints.LimitsError` naming the first joint whose range is too short for that.
    """
    dq_max = limits.dq_max - velocity_margin
    margin = half_h * dq_max + position_margin
    far = 100.0 * (limits.dq_max**2 / limits.ddq_max + limits.dq_max * dt + limits.ddq_max * dt**2 + 1.0)
    low, high = limits.q_min, limits.q_max
    if held is not None:
        low, high = np.maximum(low, held.q_low), np.minimum(high, held.q_high)
    q_min = np.where(limited, low + margin, -far)
    q_max = np.where(limited, high - margin, far)
    bad = np.flatnonzero(q_min >= q_max)
    if bad.size:
        j = int(bad[0])
        what = "the position range" if held is None or not held.narrowed[j] else "the held position range"
        raise LimitsError(f"{what} of joint {names[j]!r} must exceed "
                          f"h*(dq_max - velocity_margin) + 2*position_margin = {2 * margin[j]:.4g}. "
                          f"Got: {high[j] - low[j]:.4g}")
    return JointLimits(q_min, q_max, dq_max, limits.ddq_max)


def disturbance_excess(hooks: Sequence, nv: int, dof_adr: np.ndarray,
                       wbar: np.ndarray) -> tuple[tuple[int, float], ...]:
    """``(joint index, summed bound rad/s²)`` of each controlled joint where the hooks that declare a
    disturbance (a ``disturbance_bound()`` method returning ``(dof ids, bound rad/s²)``) add up to more
    than its ``wbar``; empty when none does."""
    total = np.zeros(nv)
    for hook in hooks:
        probe = getattr(hook, "disturbance_bound", None)
        if probe is not None:
            dofs, bound = probe()
            np.add.at(total, np.asarray(dofs, dtype=np.intp), np.asarray(bound, dtype=np.float64))
    applied = total[dof_adr]
    bad = np.flatnonzero(applied > wbar * (1 + 1e-12))
    return tuple((int(j), float(applied[j])) for j in bad)


def check_actuation_enabled(model: mujoco.MjModel, selection: JointSelection) -> None:
    """Raise :class:`~safe_joints.UnsupportedEnvError` when a controlled joint's actuator is disabled
    (``opt.disableflags`` with ``mjDSBL_ACTUATION``, or its group in ``opt.disableactuator``): MuJoCo
    skips it without a word, so no command would be realised and nothing would report saturation."""
    all_off = bool(model.opt.disableflags & int(mujoco.mjtDisableBit.mjDSBL_ACTUATION))
    for a in selection.actuator_ids:
        group = int(model.actuator_group[a])
        if all_off:
            got = "all actuation disabled (opt.disableflags has mjDSBL_ACTUATION)"
        elif 0 <= group <= 30 and model.opt.disableactuator & (1 << group):  # MuJoCo's 31 actuator groups
            got = f"its group {group} disabled by opt.disableactuator"
        else:
            continue
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_ACTUATOR, int(a)) or f"#{int(a)}"
        raise UnsupportedEnvError(f"actuator {name!r} of a controlled joint must be enabled (the wrapper realises "
                                  f"its commands through it). Got: {got}")


def check_frame_skip(frame_skip: object) -> None:
    """Raise :class:`~safe_joints.ParameterError` unless the env's ``frame_skip`` (substeps per step) is a
    positive integer (Gymnasium's ``MujocoEnv`` takes any; a negative one made ``dt`` negative)."""
    if isinstance(frame_skip, (bool, np.bool_)) or not isinstance(frame_skip, (int, np.integer)) or frame_skip < 1:
        raise ParameterError(f"frame_skip must be a positive integer (physics substeps per env step). Got: "
                             f"{frame_skip!r}")


def deliverable_ddq_max(model: mujoco.MjModel, selection: JointSelection, limits: JointLimits,
                        built: float | None) -> float:
    """The fraction of a given (not estimated) ``limits.ddq_max`` the actuators deliver at every sampled
    state (:func:`~safe_joints.engine.dynamics.deliverable_fraction`), checked at a rebuild against
    ``built``, the fraction when the wrapper was first built (None then): a model changed between
    episodes (armature, masses, stiffness, gear, ...) must deliver at least ``min(1, built)`` of it, else
    :class:`~safe_joints.LimitsError` (the controls would saturate and the joints leave their limits)."""
    now = deliverable_fraction(model, selection, limits.ddq_max, dq_max=limits.dq_max)
    if built is not None and now < min(1.0, built) * (1.0 - 1e-9):
        got = f"{now:.4g} of it" if now > 0 else "a joint the actuators cannot even hold at a sampled state"
        raise LimitsError(f"ddq_max must be deliverable by the actuators of the model changed since the wrapper was "
                          f"built (at least {min(1.0, built):.4g} of it at every sampled state, as when it was built; "
                          f"give a smaller ddq_max, or new joint_limits on the env). Got: {got}, ddq_max "
                          f"{np.round(limits.ddq_max, 4).tolist()} rad/s²")
    return now
