"""The nominal limits of an environment's controlled joints, from the arguments or from the env.

:func:`resolve_joint_limits` is the one place that decides them; :class:`SafeJointsWrapper` and
the training scripts both call it:

* position: the model's ``jnt_range`` (unlimited joints get a placeholder range, never used);
* velocity ``dq_max`` (rad/s): the argument, else ``env.unwrapped.joint_limits``;
* acceleration ``ddq_max`` (rad/s²): the argument, else ``env.unwrapped.joint_limits``, else
  :func:`~safe_joints.estimate_ddq_max` capped so that a full control period at that acceleration
  plus the disturbance stays inside the velocity limit the bounds enforce:
  ``dt (ddq_max (1 + wbar_fraction) + wbar) <= dq_max - velocity_margin``.

An env declares the joints it guards with ``env.unwrapped.joint_names`` (a sequence of joint
names, :func:`declared_joints`): the wrapper, the monitors and the disturbances then default to
those joints, and ``env.unwrapped.joint_limits`` holds one row per declared joint, in that order
(the rows of the selected joints are looked up by name). An env without ``joint_names`` may give
``joint_limits`` for the controlled joints, or for all actuators of the model (then the rows of
the selected ones are used).
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import numpy.typing as npt

from ..core.checks import as_per_joint
from ..core.errors import DisturbanceTooLargeError, LimitsError, ParameterError
from ..core.limits import JointLimits
from ..engine.dynamics import estimate_ddq_max
from ..engine.selection import JointIndices, JointSelection, actuated_joint_ids

__all__ = ["declared_joints", "estimates_ddq_max", "limits_of_selection", "resolve_joint_limits"]


def declared_joints(env: gym.Env) -> tuple[str, ...] | None:
    """The joints ``env`` declares it guards: ``env.unwrapped.joint_names`` as a tuple of names, or None
    when it declares none (then the default is every actuated hinge/slide joint).

    Raises :class:`~safe_joints.ParameterError` when ``joint_names`` is not a sequence of names.
    """
    names = getattr(getattr(env, "unwrapped", env), "joint_names", None)
    if names is None:
        return None
    if isinstance(names, str) or not all(isinstance(name, str) for name in names):
        raise ParameterError(f"env.unwrapped.joint_names must be a sequence of joint names. Got: {names!r}")
    return tuple(names)


def _by_name(limits: JointLimits, declared: tuple[str, ...] | None, names: tuple[str, ...]) -> JointLimits | None:
    """The rows of ``limits`` (one per declared joint) for the joints ``names``; None unless all are declared."""
    if declared is None or len(declared) != limits.n or not set(names) <= set(declared):
        return None
    return limits[[declared.index(name) for name in names]]


def _provided(env: gym.Env, selection: JointSelection) -> JointLimits | None:
    provided = getattr(env.unwrapped, "joint_limits", None)
    if provided is None:
        return None
    if isinstance(provided, JointLimits):
        rows = _by_name(provided, declared_joints(env), selection.names)
        if rows is not None:
            return rows
    n, nu = selection.n, env.unwrapped.model.nu
    if isinstance(provided, JointLimits) and provided.n == nu and n != nu:
        return provided[[int(a) for a in selection.actuator_ids]]
    if not (isinstance(provided, JointLimits) and provided.n == n):
        raise LimitsError(f"env.unwrapped.joint_limits must be a JointLimits for {n} joints. Got: {provided!r}")
    return provided


def estimates_ddq_max(env: gym.Env, ddq_max: npt.ArrayLike | None) -> bool:
    """Whether :func:`resolve_joint_limits` estimates ``ddq_max`` (given neither here nor by
    ``env.unwrapped.joint_limits``)."""
    return ddq_max is None and getattr(env.unwrapped, "joint_limits", None) is None


def resolve_joint_limits(env: gym.Env, selection: JointSelection, *, dq_max: npt.ArrayLike | None = None,
                         ddq_max: npt.ArrayLike | None = None, dt: float, velocity_margin: npt.ArrayLike = 0.0,
                         wbar: npt.ArrayLike = 0.0, wbar_fraction: float = 0.0) -> JointLimits:
    """The nominal :class:`JointLimits` of ``selection``'s joints (see the module docstring).

    Args:
        env: a Gymnasium MuJoCo env (any wrappers around it).
        selection: the controlled joints (:func:`~safe_joints.select_joints`).
        dq_max, ddq_max: rad/s and rad/s², scalar or ``(n,)``; None: from the env or estimated.
        dt: control period, s (for the cap of an estimated ``ddq_max``).
        velocity_margin: rad/s, ``(n,)`` or scalar, subtracted from ``dq_max`` in the cap.
        wbar: absolute disturbance bound, rad/s², and ``wbar_fraction``: a bound given as a fraction
            of ``ddq_max``; both enter the cap.

    Raises:
        LimitsError: ``dq_max`` missing with no env limits, non-finite or non-positive limits, a
            ``dq_max`` so large that the estimate's forces overflow, or a malformed ``joint_limits`` on the env.
        ParameterError: a wrong shape, or ``velocity_margin >= dq_max``.
        DisturbanceTooLargeError: ``ddq_max`` is to be estimated but ``dt wbar >= dq_max - velocity_margin``
            leaves no positive acceleration under the velocity cap.
    """
    sel, n = selection, selection.n
    provided = _provided(env, sel)
    if dq_max is None:
        if provided is None:
            raise LimitsError("dq_max must be given (rad/s, scalar or per joint) when the env provides no "
                              "joint_limits. Got: None")
        dq_max = provided.dq_max
    dq_max = as_per_joint("dq_max", dq_max, n)
    for ok, rule in ((np.isfinite(dq_max), "finite"), (dq_max > 0, "positive")):
        if not ok.all():
            j = int(np.flatnonzero(~ok)[0])
            raise LimitsError(f"dq_max must be {rule}. Got: {dq_max[j]} at joint {j}")
    velocity_margin = as_per_joint("velocity_margin", velocity_margin, n)
    bad = np.flatnonzero(velocity_margin >= dq_max)
    if bad.size:
        j = int(bad[0])
        raise ParameterError(f"velocity_margin must be below dq_max ({dq_max[j]:.6g} rad/s for joint "
                             f"{sel.names[j]!r}). Got: {velocity_margin[j]:.6g}")
    if ddq_max is None and provided is not None:
        ddq_max = provided.ddq_max
    if ddq_max is None:
        wbar = np.broadcast_to(np.asarray(wbar, dtype=np.float64), (n,))
        room = dq_max - velocity_margin  # the velocity limit the bounds enforce
        bad = np.flatnonzero(dt * wbar >= room)
        if bad.size:  # no ddq_max > 0 satisfies dt (ddq_max (1 + wbar_fraction) + wbar) <= room
            j = int(bad[0])
            raise DisturbanceTooLargeError(
                f"wbar must be below (dq_max - velocity_margin) / dt = {room[j] / dt:.6g} rad/s² for joint "
                f"{sel.names[j]!r} (an estimated ddq_max is capped so that dq_max - velocity_margin >= "
                f"dt (ddq_max + wbar)). Got: {wbar[j]:.6g}")
        estimate = estimate_ddq_max(env.unwrapped.model, sel, dq_max=dq_max)
        bad = np.flatnonzero(~(np.isfinite(estimate) & (estimate > 0)))
        if bad.size:  # the velocity-dependent forces at the sampled |dq| <= dq_max overflowed
            j = int(bad[0])
            raise LimitsError(f"dq_max must be small enough for the forces at the velocities |dq| <= dq_max to stay "
                              f"finite (ddq_max is estimated at sampled velocities up to dq_max; joint "
                              f"{sel.names[j]!r}). Got: {dq_max[j]:g}")
        cap = (room - dt * wbar) / (dt * (1.0 + wbar_fraction))
        ddq_max = np.minimum(estimate, cap)
    ddq_max = as_per_joint("ddq_max", ddq_max, n)
    span = np.maximum(1.0, np.abs(sel.q_low) + np.abs(sel.q_high))
    q_min = np.where(sel.limited, sel.q_low, -span)  # placeholders for unlimited joints
    q_max = np.where(sel.limited, sel.q_high, span)
    return JointLimits(q_min, q_max, dq_max, ddq_max)


def limits_of_selection(env: gym.Env, selection: JointIndices) -> JointLimits | None:
    """The :class:`~safe_joints.JointLimits` of the selected joints, from ``env.unwrapped.joint_limits``.

    ``joint_limits`` describes the joints the env declares (:func:`declared_joints`), else the
    actuated joints in actuator order; returns None when the env has none or when a selected joint
    is not among them.
    """
    unwrapped = getattr(env, "unwrapped", env)
    limits = getattr(unwrapped, "joint_limits", None)
    if limits is None:
        return None
    rows = _by_name(limits, declared_joints(env), selection.names)
    if rows is not None:
        return rows
    actuated = actuated_joint_ids(unwrapped.model)
    if len(actuated) != limits.n or any(int(j) not in actuated for j in selection.joint_ids):
        return None
    return limits[[actuated.index(int(j)) for j in selection.joint_ids]]
