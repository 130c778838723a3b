"""The robust viability kernel and the largest admissible disturbance (paper Sec. III-A/B).

With braking capability ``A = ddq_max - wbar`` the robust viability kernel of one joint is
(paper eqs. 7-9)::

    q_min <= q <= q_max,   |dq| <= dq_max,   -sqrt(2 A (q - q_min)) <= dq <= sqrt(2 A (q_max - q))

It equals the discrete-time kernel (control held for ``dt``) when ``wbar`` is admissible, i.e. when
``wbar <= max_wbar(limits, dt)`` (paper eqs. 20-24, corrected: see :func:`max_wbar`).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from .checks import as_dt, as_limits, as_state, as_tolerance, as_wbar, broadcast_states
from .errors import DisturbanceTooLargeError, LimitsError
from .joint_kernel import viable_batch
from .limits import JointLimits

__all__ = ["check_dt", "check_wbar", "is_viable", "max_wbar"]


def check_dt(limits: JointLimits, dt: float) -> None:
    """Raise :class:`LimitsError` when the limits are too tight for a control period ``dt``.

    Even without disturbance (``wbar = 0``) the viability guarantee needs
    ``q_max - q_min >= dt² ddq_max`` and ``dq_max >= dt ddq_max`` (paper eqs. 12 and 20).
    """
    too_short = np.flatnonzero(limits.q_range < dt * dt * limits.ddq_max)
    if too_short.size:
        j = int(too_short[0])
        raise LimitsError(
            f"q_max - q_min must be at least dt² * ddq_max = {dt * dt * limits.ddq_max[j]:.6g} for dt = {dt}. "
            f"Got: {limits.q_range[j]:.6g} at joint {j}"
        )
    too_slow = np.flatnonzero(limits.dq_max < dt * limits.ddq_max)
    if too_slow.size:
        j = int(too_slow[0])
        raise LimitsError(
            f"dq_max must be at least dt * ddq_max = {dt * limits.ddq_max[j]:.6g} for dt = {dt}. "
            f"Got: {limits.dq_max[j]:.6g} at joint {j}"
        )


def max_wbar(limits: JointLimits, dt: float) -> np.ndarray:
    """Largest admissible disturbance ``wbar`` per joint, rad/s², shape ``(n,)``.

    ``wbar = alpha * ddq_max`` with ``alpha = min(alpha_1, 1/3, alpha_3)`` (paper eq. 24):

    * ``alpha_1 = (q_r - dt² ddq_max) / (q_r + dt² ddq_max)``, ``q_r = q_max - q_min``: the
      position range must hold the worst discrete-time excursion (1 for a joint without position
      limits). A joint that reaches a limit at
      rest just after a step starts is pushed away by ``ddq_max + wbar`` for the whole step, then
      brakes with ``A = ddq_max - wbar``; it travels ``dt² ddq_max (ddq_max + wbar) / A``
      ``= dt² (ddq_max + 2 wbar + 2 wbar² / A)``. The paper's eqs. (19)-(21) print the last term
      as ``wbar² / A``: that bound is too loose (a rollout at it overshoots the far limit).
    * ``1/3``: the velocity must change sign within three steps (eq. 16);
    * ``alpha_3 = (dq_max - dt ddq_max) / (dt ddq_max)``: the velocity after that step stays
      within ``dq_max`` (eq. 23, numerator corrected to ``dq_max``).

    Raises :class:`LimitsError` when no disturbance at all is admissible (see :func:`check_dt`).
    """
    limits = as_limits(limits)
    dt = as_dt(dt)
    key = ("max_wbar", dt)
    cached = limits._cache.get(key)
    if cached is not None:
        return cached.copy()
    check_dt(limits, dt)
    acc = limits.ddq_max
    step = dt * dt * acc  # <= q_range after check_dt
    with np.errstate(invalid="ignore"):  # inf / inf for a joint without position limits: alpha_1 = 1 there
        alpha_1 = np.where(limits.limited, (limits.q_range - step) / (limits.q_range + step), 1.0)
    alpha_3 = (limits.dq_max - dt * acc) / (dt * acc)
    alpha = np.minimum(np.minimum(alpha_1, 1.0 / 3.0), alpha_3)
    result = np.maximum(alpha, 0.0) * acc
    result.setflags(write=False)
    limits._cache[key] = result
    return result.copy()


def check_wbar(limits: JointLimits, dt: float, wbar: np.ndarray, names: Sequence[str] | None = None) -> None:
    """Raise :class:`DisturbanceTooLargeError` naming the first joint whose ``wbar`` (rad/s², ``(n,)``)
    exceeds :func:`max_wbar` of ``limits`` for the period ``dt`` (relative slack 1e-12: a ``wbar`` set
    to ``max_wbar`` itself passes). ``names``: the joints' names, given by the wrapper, whose
    ``limits`` are the nominal ones narrowed by ``h dq_max / 2`` and the margins (the message says so)."""
    if not wbar.any():
        return
    bound = max_wbar(limits, dt)
    bad = np.flatnonzero(wbar > bound * (1.0 + 1e-12))
    if bad.size:
        j = int(bad[0])
        if names is None:
            raise DisturbanceTooLargeError(
                f"wbar must be at most max_wbar(limits, dt) = {bound[j]:.10g} at joint {j} (dt = {dt}). "
                f"Got: {wbar[j]:.10g}")
        raise DisturbanceTooLargeError(
            f"wbar must be at most {bound[j]:.10g} for joint {names[j]!r} (max_wbar of the limits "
            f"narrowed by h*dq_max/2 and the margins, dt = {dt}). Got: {wbar[j]:.10g}")


def is_viable(q: npt.ArrayLike, dq: npt.ArrayLike, limits: JointLimits, wbar: npt.ArrayLike = 0.0, *,
              tol: float = 0.0) -> np.ndarray:
    """Whether states are in the robust viability kernel for disturbances ``|w| <= wbar``.

    Args:
        q: positions, shape ``(..., n)``.
        dq: velocities, shape ``(..., n)`` (broadcast with ``q``).
        limits: the joint limits.
        wbar: disturbance bound, rad/s², scalar or ``(n,)``; must be below ``ddq_max``.
        tol: slack (in position and velocity units) accepted on every inequality.

    Returns:
        bool array of shape ``(...)``: True where every joint is in the kernel.
    """
    limits = as_limits(limits)
    q = as_state("q", q, limits.n)
    dq = as_state("dq", dq, limits.n)
    wbar = as_wbar(wbar, limits.n)
    tol = as_tolerance("tol", tol)
    bad = np.flatnonzero(wbar >= limits.ddq_max)
    if bad.size:
        j = int(bad[0])
        raise DisturbanceTooLargeError(
            f"wbar must be below ddq_max = {limits.ddq_max[j]}. Got: {wbar[j]} at joint {j}"
        )
    brake = limits.ddq_max - wbar
    q, dq = broadcast_states(q, dq)
    shape = q.shape[:-1]
    out = np.empty(int(np.prod(shape, dtype=np.int64)), dtype=bool)
    viable_batch(np.ascontiguousarray(q).reshape(-1, limits.n), np.ascontiguousarray(dq).reshape(-1, limits.n),
                 limits.q_min, limits.q_max, limits.dq_max, brake, float(tol), out)
    return out.reshape(shape)
