"""Count joint-limit violations at every physics substep, independently of the safety wrapper.

:class:`SubstepViolationMonitor` checks the state after each substep's integration against the
*nominal* limits: the model's ``jnt_range`` (MuJoCo enforces ranges softly, so states beyond them
happen) and velocity limits ``|dq| <= dq_max``. It reads nothing from ``safe_joints``' wrapper or
bounds code, so it can be used to check them; it only borrows the substep loop to be called.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np
from numba import njit

from safe_joints import (
    CompiledWork,
    HookedWrapper,
    JointIndices,
    ParameterError,
    StaleHook,
    StateLog,
    SubstepHook,
    SubstepLoop,
    declared_joints,
    limits_of_selection,
)

__all__ = ["SubstepViolationMonitor"]


@njit(cache=True)
def _count(q, dq, k, lo, hi, dq_max, tolerance, per_joint, per_joint_total):
    """Violations among the first ``k`` rows of the recorded states ``q``, ``dq`` (``(rows, n)``):
    ``per_joint`` (``(n,)`` int64) receives the substeps each joint violated, and they are added to
    ``per_joint_total``; returns ``(violations, violating_substeps, max_position_overshoot,
    max_velocity_overshoot)``, ``violations`` the sum of ``per_joint`` (one kernel call a step: the
    sum and the running total cost more as numpy calls than the count). A joint without a range has
    ``lo, hi = -inf, inf`` (overshoot 0)."""
    n = q.shape[1]
    violating = 0
    max_position = 0.0
    max_velocity = 0.0
    for j in range(n):
        per_joint[j] = 0
    for r in range(k):
        any_joint = False
        for j in range(n):
            position = max(max(q[r, j] - hi[j], lo[j] - q[r, j]), 0.0)
            velocity = max(abs(dq[r, j]) - dq_max[j], 0.0)
            max_position = max(max_position, position)
            max_velocity = max(max_velocity, velocity)
            if position > tolerance or velocity > tolerance:
                per_joint[j] += 1
                any_joint = True
        violating += any_joint
    violations = 0
    for j in range(n):
        violations += per_joint[j]
        per_joint_total[j] += per_joint[j]
    return violations, violating, max_position, max_velocity


class _ViolationCounter(SubstepHook):
    """Records the end state of every substep; :meth:`evaluate` counts the violations among them."""

    def __init__(self, selection: JointIndices, dq_max: np.ndarray, tolerance: float) -> None:
        self.qpos_ids = np.asarray(selection.qpos_ids, dtype=np.intp)
        self.dof_ids = np.asarray(selection.dof_ids, dtype=np.intp)
        self.lo, self.hi = selection.ranges[:, 0].copy(), selection.ranges[:, 1].copy()
        self.dq_max = dq_max
        self.tolerance = tolerance
        self._row = np.zeros(1, dtype=np.int64)  # substeps recorded since clear()
        self._grow(16)
        self.clear()

    def __reduce__(self) -> tuple:  # copied with its loop: stale, the rebuilt monitor attaches its own
        return (StaleHook, ())

    def _grow(self, rows: int) -> None:
        n = len(self.dof_ids)
        q, dq = np.zeros((rows, n)), np.zeros((rows, n))
        if hasattr(self, "_q"):
            q[: self._q.shape[0]], dq[: self._q.shape[0]] = self._q, self._dq
        self._q, self._dq = q, dq
        self._work = CompiledWork(log=StateLog(self.qpos_ids, self.dof_ids, self._q, self._dq, self._row))

    @property
    def substeps(self) -> int:
        return int(self._row[0])

    def clear(self) -> None:
        self._row[0] = 0

    def compiled_work(self, n_frames: int) -> CompiledWork:
        """The state after each substep, recorded by the compiled loop."""
        if self.substeps + n_frames > self._q.shape[0]:
            self._grow(2 * (self.substeps + n_frames))
        return self._work

    def end_substep(self, model: mujoco.MjModel, data: mujoco.MjData, substep: int) -> None:
        k = self.substeps
        if k == self._q.shape[0]:  # more substeps than expected (an inner reset simulated): grow
            self._grow(2 * k)
        self._q[k] = data.qpos[self.qpos_ids]
        self._dq[k] = data.qvel[self.dof_ids]
        self._row[0] = k + 1

    def evaluate(self, per_joint_total: np.ndarray) -> tuple[np.ndarray, int, int, float, float]:
        """``(per_joint, violations, violating_substeps, max_position_overshoot, max_velocity_overshoot)``
        of the substeps recorded since :meth:`clear`; ``per_joint`` (a new ``(n,)`` array) is also
        added to ``per_joint_total``."""
        per_joint = np.empty(len(self.dof_ids), dtype=np.int64)
        violations, violating, max_position, max_velocity = _count(
            self._q, self._dq, int(self._row[0]), self.lo, self.hi, self.dq_max, self.tolerance, per_joint,
            per_joint_total)
        return per_joint, violations, violating, max_position, max_velocity


class SubstepViolationMonitor(HookedWrapper, gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Counts, at every physics substep, joints outside their nominal position or velocity limits.

    Args:
        env: a Gymnasium ``MujocoEnv`` (any wrappers around it).
        joints: names of the monitored hinge/slide joints; default: those the env declares
            (``env.unwrapped.joint_names``, :func:`safe_joints.declared_joints`), else the actuated
            ones in actuator order. Joints without a range (``jnt_limited`` false) are checked for velocity only.
        dq_max: velocity limits, scalar or ``(n,)``; default ``env.unwrapped.joint_limits.dq_max``
            when the env has it, else velocities are not checked.
        tolerance: a joint violates a limit when it is beyond it by more than this (rad, rad/s).

    ``info["monitor"]`` of each step holds ``violations`` (joint × substep count), ``violating_substeps``,
    ``max_position_overshoot`` (rad), ``max_velocity_overshoot`` (rad/s), ``per_joint`` (int ``(n,)``,
    substeps each joint was violating) and ``substeps``. Running totals across steps and resets
    are attributes (``total_violations``, ``total_violating_substeps``, ``total_substeps``,
    ``total_steps``, ``steps_with_violation``, ``per_joint_total``, ``max_position_overshoot``,
    ``max_velocity_overshoot``); :meth:`summary` returns them as a dict, :meth:`reset_totals` zeroes them.
    Substeps simulated inside an inner wrapper's ``reset`` are counted too (``info["monitor"]`` of
    ``reset``, and in ``steps_with_violation``).

    A copy (``copy.deepcopy``, pickling) is a monitor built anew around the copied env, with the
    running totals of the original.

    Example:
        >>> import gymnasium as gym
        >>> import numpy as np
        >>> from envs import SubstepViolationMonitor
        >>> env = SubstepViolationMonitor(gym.make("Reacher-v5"), dq_max=5.0)
        >>> obs, info = env.reset(seed=0)
        >>> for _ in range(50):  # full torque on both joints: the elbow soon spins past 5 rad/s
        ...     info = env.step(np.ones(2))[4]
        >>> env.total_substeps, env.total_violations > 0
        (100, True)
    """

    def __init__(
        self,
        env: gym.Env,
        *,
        joints: Sequence[str] | None = None,
        dq_max: Any = None,
        tolerance: float = 1e-9,
    ) -> None:
        gym.utils.RecordConstructorArgs.__init__(self, joints=joints, dq_max=dq_max, tolerance=tolerance)
        gym.Wrapper.__init__(self, env)
        if not (isinstance(tolerance, (int, float)) and tolerance >= 0 and np.isfinite(tolerance)):
            raise ParameterError(f"tolerance must be a finite number >= 0. Got: {tolerance!r}")
        self.loop = SubstepLoop.attach(env)
        self.selection = JointIndices.from_model(self.loop.model, declared_joints(env) if joints is None else joints)
        self.dq_max = self._velocity_limits(env, dq_max)
        self._counter = _ViolationCounter(self.selection, self.dq_max, float(tolerance))
        self.loop.add(self._counter)
        self.reset_totals()

    def _velocity_limits(self, env: gym.Env, dq_max: Any) -> np.ndarray:
        n = self.selection.n
        if dq_max is None:
            limits = limits_of_selection(env, self.selection)
            return np.full(n, np.inf) if limits is None else np.array(limits.dq_max, dtype=np.float64)
        try:
            arr = np.asarray(dq_max, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise ParameterError(f"dq_max must be positive, a scalar or shape ({n},). Got: {dq_max!r}") from exc
        if arr.ndim > 1 or (arr.ndim == 1 and arr.shape[0] != n) or np.any(~(arr > 0)):
            raise ParameterError(f"dq_max must be positive, a scalar or shape ({n},). Got: {dq_max!r}")
        return np.broadcast_to(arr, (n,)).copy()

    @property
    def joint_names(self) -> tuple[str, ...]:
        return self.selection.names

    _TOTALS = ("total_violations", "total_violating_substeps", "total_substeps", "total_steps",
               "steps_with_violation", "per_joint_total", "max_position_overshoot", "max_velocity_overshoot")

    def _extra_state(self) -> dict[str, Any]:
        return {name: getattr(self, name) for name in self._TOTALS}

    def _restore_extra_state(self, extra: dict[str, Any]) -> None:
        for name, value in extra.items():
            setattr(self, name, value)

    def reset_totals(self) -> None:
        """Zero the running totals."""
        self.total_violations = 0
        self.total_violating_substeps = 0
        self.total_substeps = 0
        self.total_steps = 0
        self.steps_with_violation = 0
        self.per_joint_total = np.zeros(self.selection.n, dtype=np.int64)
        self.max_position_overshoot = 0.0
        self.max_velocity_overshoot = 0.0

    def summary(self) -> dict[str, Any]:
        """Running totals since construction or the last :meth:`reset_totals`."""
        return {
            "violations": self.total_violations,
            "violating_substeps": self.total_violating_substeps,
            "substeps": self.total_substeps,
            "steps": self.total_steps,
            "steps_with_violation": self.steps_with_violation,
            "per_joint": self.per_joint_total.copy(),
            "max_position_overshoot": self.max_position_overshoot,
            "max_velocity_overshoot": self.max_velocity_overshoot,
        }

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict]:
        self._check_open("reset")
        self._counter.clear()
        obs, info = self.env.reset(seed=seed, options=options)
        if self._counter.substeps:  # an inner wrapper simulated during its reset: count those too
            info = dict(info)
            info["monitor"] = self._collect(count_step=False)
        return obs, info

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict]:
        self._check_open("step")
        self._counter.clear()
        obs, reward, terminated, truncated, info = self.env.step(action)
        info = dict(info)
        info["monitor"] = self._collect(count_step=True)
        return obs, reward, terminated, truncated, info

    def _collect(self, count_step: bool) -> dict[str, Any]:
        """This step's counts as an info dict, folded into the running totals; clears the counter."""
        counter = self._counter
        substeps = counter.substeps
        per_joint, violations, violating_substeps, max_position, max_velocity = counter.evaluate(self.per_joint_total)
        step_info = {
            "violations": violations,
            "violating_substeps": violating_substeps,
            "max_position_overshoot": max_position,
            "max_velocity_overshoot": max_velocity,
            "per_joint": per_joint,
            "substeps": substeps,
        }
        self.total_violations += violations
        self.total_violating_substeps += violating_substeps
        self.total_substeps += substeps
        self.total_steps += int(count_step)
        self.steps_with_violation += int(violating_substeps > 0)
        self.max_position_overshoot = max(self.max_position_overshoot, max_position)
        self.max_velocity_overshoot = max(self.max_velocity_overshoot, max_velocity)
        counter.clear()
        return step_info

    def _detach(self) -> None:
        self.loop.remove(self._counter)

    def close(self) -> None:
        self._close_hooks()
        super().close()
