"""Exact rollouts of ``n`` independent double-integrator joints under acceleration bounds.

Each control step of length ``dt`` computes the bounds ``[lower, upper]`` of
:func:`safe_joints.acc_bounds` at the current state, picks a command ``a`` in it, draws a
disturbance ``w`` and integrates exactly with the applied acceleration ``a + w`` held over the
step::

    q(t)  = q + t dq + t² (a + w) / 2
    dq(t) = dq + t (a + w),          t in [0, dt]

Violations are measured in continuous time *inside* every step: the position's extremes over
``[0, dt]`` (the ends and the vertex of the parabola) and the velocity's extremes (the ends, since
velocity is linear in ``t``). Units: rad (or m), rad/s, rad/s², s.

Only numpy and :mod:`safe_joints` are imported, so this module is usable as ``envs.joint_sim``
without MuJoCo or Gymnasium.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from safe_joints import JointLimits, ParameterError, acc_bounds, as_count, as_per_joint

__all__ = ["DISTURBANCES", "COMMANDS", "VIOLATION_TOL", "RolloutResult", "rollout", "step_extremes"]

DISTURBANCES = ("max", "uniform", "adversarial")
COMMANDS = ("upper", "bang_bang")
VIOLATION_TOL = 1e-9
"""Overshoots up to this (rad for positions, rad/s for velocities) are not counted as violations."""


def step_extremes(q: np.ndarray, dq: np.ndarray, acc: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Highest and lowest position over each step, in continuous time.

    Args:
        q, dq: state at the start of each step, any common shape ``S``.
        acc: applied acceleration ``a + w`` held over the step, shape ``S``.
        dt: step length, s.

    Returns:
        ``(q_high, q_low)``, each of shape ``S``: the max and min of ``q + t dq + t² acc / 2`` over
        ``t`` in ``[0, dt]`` (the step's two ends and, when it lies inside the step, the vertex).
    """
    q = np.asarray(q, dtype=np.float64)
    dq = np.asarray(dq, dtype=np.float64)
    acc = np.asarray(acc, dtype=np.float64)
    q_end = q + dt * dq + 0.5 * dt * dt * acc
    with np.errstate(divide="ignore", invalid="ignore"):
        t_v = np.where(acc != 0.0, -dq / np.where(acc != 0.0, acc, 1.0), 0.0)
    t_v = np.clip(t_v, 0.0, dt)
    q_vertex = q + t_v * dq + 0.5 * t_v * t_v * acc
    q_high = np.maximum(np.maximum(q, q_end), q_vertex)
    q_low = np.minimum(np.minimum(q, q_end), q_vertex)
    return q_high, q_low


@dataclass(frozen=True)
class RolloutResult:
    """Trajectory and constraint violations of one rollout of ``steps`` control steps, ``n`` joints.

    Attributes:
        q, dq: positions (rad) and velocities (rad/s) at the step boundaries, ``(steps + 1, n)``.
        a: commanded accelerations, rad/s², ``(steps, n)``.
        w: disturbances actually applied, rad/s², ``(steps, n)``.
        lower, upper: the bounds computed at the start of each step, rad/s², ``(steps, n)``.
        pos_over_upper: per step and joint, how far the position rises above ``q_max`` at any
            instant of the step (0 when it does not), rad, ``(steps, n)``.
        pos_over_lower: how far it falls below ``q_min``, rad, ``(steps, n)``.
        vel_over: how far ``|dq|`` exceeds ``dq_max`` at any instant of the step (the larger of the
            two ends), rad/s, ``(steps, n)``.
        limits, dt, method, wbar: the rollout's set-up.
    """

    q: np.ndarray
    dq: np.ndarray
    a: np.ndarray
    w: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    pos_over_upper: np.ndarray
    pos_over_lower: np.ndarray
    vel_over: np.ndarray
    limits: JointLimits
    dt: float
    method: str
    wbar: np.ndarray

    @property
    def steps(self) -> int:
        return int(self.a.shape[0])

    @property
    def pos_overshoot(self) -> np.ndarray:
        """Position violation per step and joint (either limit), rad, ``(steps, n)``."""
        return np.maximum(self.pos_over_upper, self.pos_over_lower)

    @property
    def pos_violation_steps(self) -> int:
        """Number of steps in which some joint leaves ``[q_min, q_max]`` by more than ``VIOLATION_TOL``."""
        return int(np.count_nonzero((self.pos_overshoot > VIOLATION_TOL).any(axis=1)))

    @property
    def vel_violation_steps(self) -> int:
        """Number of steps in which some joint's ``|dq|`` exceeds ``dq_max`` by more than ``VIOLATION_TOL``."""
        return int(np.count_nonzero((self.vel_over > VIOLATION_TOL).any(axis=1)))

    @property
    def pos_violation_steps_per_joint(self) -> np.ndarray:
        """Steps with a position violation, per joint, ``(n,)``."""
        return np.count_nonzero(self.pos_overshoot > VIOLATION_TOL, axis=0)

    @property
    def vel_violation_steps_per_joint(self) -> np.ndarray:
        """Steps with a velocity violation, per joint, ``(n,)``."""
        return np.count_nonzero(self.vel_over > VIOLATION_TOL, axis=0)

    @property
    def max_pos_overshoot(self) -> float:
        """Largest position violation over all steps and joints, rad (0 if none)."""
        return float(self.pos_overshoot.max(initial=0.0))

    @property
    def max_vel_overshoot(self) -> float:
        """Largest velocity violation over all steps and joints, rad/s (0 if none)."""
        return float(self.vel_over.max(initial=0.0))


DisturbanceFn = Callable[[int, np.ndarray, np.ndarray, np.random.Generator], Any]
CommandFn = Callable[[int, np.ndarray, np.ndarray, np.ndarray, np.ndarray], Any]


def _vector(name: str, x: Any, n: int, default: np.ndarray) -> np.ndarray:
    if x is None:
        return default.copy()
    arr = as_per_joint(name, x, n)
    if not np.all(np.isfinite(arr)):
        raise ParameterError(f"{name} must be finite. Got: {arr}")
    return arr


def rollout(
    limits: JointLimits,
    dt: float,
    steps: int,
    *,
    method: str = "robust",
    wbar: Any = 0.0,
    disturbance: str | DisturbanceFn = "max",
    w_size: Any = None,
    command: str | CommandFn = "upper",
    q0: Any = None,
    dq0: Any = None,
    seed: int | None = None,
    max_run: int = 30,
) -> RolloutResult:
    """Simulate ``steps`` control steps of ``n = limits.n`` independent joints.

    Args:
        limits: the joints' limits.
        dt: control period, s.
        steps: number of control steps (>= 1).
        method: bounds method passed to :func:`safe_joints.acc_bounds` (``"robust"``,
            ``"viability"`` or ``"naive"``).
        wbar: the disturbance bound the bounds *assume*, rad/s², scalar or ``(n,)``
            (ignored by the non-robust methods, as in :func:`~safe_joints.acc_bounds`).
        disturbance: the disturbance actually applied each step: ``"max"`` (``+w_size`` every
            step), ``"uniform"`` (uniform in ``[-w_size, w_size]``), ``"adversarial"``
            (``w_size * sign(dq)`` at the start of the step, ``+w_size`` where ``dq == 0``), or a
            callable ``(step, q, dq, rng) -> w`` returning a scalar or ``(n,)`` array.
        w_size: magnitude of the applied disturbance, rad/s², scalar or ``(n,)``; defaults to
            ``wbar``.
        command: ``"upper"`` (always the upper bound), ``"bang_bang"`` (the upper bound for a run
            of steps, then the lower bound for a run, and so on; run lengths uniform in
            ``1..max_run``, drawn from the rollout's generator), or a callable
            ``(step, q, dq, lower, upper) -> a`` whose result is clipped to ``[lower, upper]``.
        q0, dq0: initial state, scalar or ``(n,)``; default: mid-range at rest.
        seed: seed of the ``numpy`` generator used for ``"uniform"``, ``"bang_bang"`` and passed
            to a disturbance callable.
        max_run: longest bang-bang run, steps.

    Returns:
        :class:`RolloutResult` with the trajectory and the violations per step.

    Raises:
        safe_joints.ParameterError: unknown disturbance/command, bad ``steps``, ``w_size``,
            ``q0`` or ``dq0``; any error of :func:`~safe_joints.acc_bounds` for the bounds.
    """
    if not isinstance(limits, JointLimits):
        raise ParameterError(f"limits must be a safe_joints.JointLimits. Got: {type(limits).__name__}")
    as_count("steps", steps)
    if not (callable(disturbance) or disturbance in DISTURBANCES):
        raise ParameterError(f"disturbance must be one of {DISTURBANCES} or a callable. Got: {disturbance!r}")
    if not (callable(command) or command in COMMANDS):
        raise ParameterError(f"command must be one of {COMMANDS} or a callable. Got: {command!r}")
    n = limits.n
    steps = int(steps)
    dt = float(dt)
    wbar = _vector("wbar", wbar, n, np.zeros(n))
    size = _vector("w_size", w_size, n, wbar)
    if np.any(size < 0):
        raise ParameterError(f"w_size must be non-negative. Got: {size}")
    q_now = _vector("q0", q0, n, 0.5 * (limits.q_min + limits.q_max))
    dq_now = _vector("dq0", dq0, n, np.zeros(n))
    rng = np.random.default_rng(seed)

    Q = np.empty((steps + 1, n))
    DQ = np.empty((steps + 1, n))
    A = np.empty((steps, n))
    W = np.empty((steps, n))
    LO = np.empty((steps, n))
    UP = np.empty((steps, n))
    Q[0], DQ[0] = q_now, dq_now

    if disturbance == "max":
        W[:] = size
    elif disturbance == "uniform":
        W[:] = rng.uniform(-1.0, 1.0, (steps, n)) * size
    use_upper = np.ones(steps, dtype=bool)
    if command == "bang_bang":
        k, up = 0, True
        while k < steps:
            run = int(rng.integers(1, max_run + 1))
            use_upper[k:k + run] = up
            k += run
            up = not up
    wbar_arg = wbar if np.any(wbar != wbar[0]) else float(wbar[0])
    dt2 = 0.5 * dt * dt

    for k in range(steps):
        lower, upper = acc_bounds(q_now, dq_now, limits, dt, wbar_arg, method=method)
        if callable(command):
            a = np.clip(np.broadcast_to(np.asarray(command(k, q_now.copy(), dq_now.copy(), lower, upper),
                                                   dtype=np.float64), (n,)), lower, upper)
        else:
            a = upper if use_upper[k] else lower
        if disturbance == "adversarial":
            W[k] = np.where(dq_now < 0.0, -size, size)
        elif callable(disturbance):
            W[k] = np.broadcast_to(np.asarray(disturbance(k, q_now.copy(), dq_now.copy(), rng), dtype=np.float64),
                                   (n,))
        g = a + W[k]
        q_now = q_now + dt * dq_now + dt2 * g
        dq_now = dq_now + dt * g
        A[k], LO[k], UP[k] = a, lower, upper
        Q[k + 1], DQ[k + 1] = q_now, dq_now

    q_high, q_low = step_extremes(Q[:-1], DQ[:-1], A + W, dt)
    over_up = np.maximum(q_high - limits.q_max, 0.0)
    over_lo = np.maximum(limits.q_min - q_low, 0.0)
    speed = np.maximum(np.abs(DQ[:-1]), np.abs(DQ[1:]))
    vel_over = np.maximum(speed - limits.dq_max, 0.0)
    return RolloutResult(q=Q, dq=DQ, a=A, w=W, lower=LO, upper=UP, pos_over_upper=over_up, pos_over_lower=over_lo,
                         vel_over=vel_over, limits=limits, dt=dt, method=method, wbar=wbar)
