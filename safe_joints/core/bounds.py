"""Per-step joint acceleration bounds: one kernel for the naive, viability and robust methods.

A control step holds the commanded acceleration ``a`` for ``dt`` seconds; the joint receives
``a + w`` with ``|w| <= wbar``. Every constraint is monotone in ``w``, so the upper bound is
computed for ``w = +wbar`` and the lower bound for ``w = -wbar``; both are computed on the
*effective* acceleration ``gamma = a + w`` and shifted by ``wbar`` at the end (paper Sec. III-D..F).

The lower bound of state ``(q, dq)`` is minus the upper bound of the mirrored state
``(-q, -dq)`` with limits ``(-q_max, -q_min)``; the kernel therefore evaluates one *upper-side*
formula on a stacked array ``[upper side, lower side]`` of distances ``D`` to the limit ahead and
velocities ``V`` toward it.

Upper-side candidates, in effective acceleration (``D = q_max - q``, ``V = dq``):

* position over the whole step (Alg. 1, corrected): ``2 (D - dt V) / dt²`` when the position's
  peak is not inside the step (``2 D > dt V``), else ``-V² / (2 D)``;
* velocity at the end of the step (eq. 31): ``(dq_max - V) / dt``;
* next state in the kernel (Alg. 2, closed form): ``max(-V/dt, (sqrt(S) - (2 V + A dt)) / (2 dt))``
  with ``A = ddq_max - wbar`` and ``S = A (A dt² - 4 dt V + 8 D)`` (``-V/dt`` alone if ``S < 0``).

Then ``upper = min(candidates - wbar, ddq_max)`` (Alg. 3; the box is not shifted). States for which
the interval is empty or that are outside the kernel get Algorithm 4's full braking. The
per-joint formulas live in :mod:`safe_joints.core.joint_kernel` (compiled with numba, looped over the batch).
"""

from __future__ import annotations

from enum import IntEnum
from typing import Any, NamedTuple

import numpy as np
import numpy.typing as npt

from . import joint_kernel as _kernel
from .checks import as_dt, as_limits, as_state, as_wbar, broadcast_states
from .errors import ParameterError
from .limits import JointLimits
from .status import StepStatus, decode_status
from .viability import check_dt, check_wbar, max_wbar

__all__ = ["AccBounds", "ActiveConstraints", "Constraint", "METHODS", "acc_bounds", "acc_bounds_with_active"]

METHODS = ("robust", "viability", "naive")
_METHOD_CODES = {"robust": _kernel.ROBUST, "viability": _kernel.VIABILITY_METHOD, "naive": _kernel.NAIVE}


class Constraint(IntEnum):
    """Which constraint sets a bound (the codes of :class:`ActiveConstraints`)."""

    POSITION = _kernel.POSITION
    VELOCITY = _kernel.VELOCITY
    VIABILITY = _kernel.VIABILITY
    ACCELERATION = _kernel.ACCELERATION
    RECOVERY = _kernel.RECOVERY


class AccBounds(NamedTuple):
    """Acceleration bounds, rad/s², each of shape ``(..., n)``; ``lower <= upper``."""

    lower: np.ndarray
    upper: np.ndarray


class ActiveConstraints(NamedTuple):
    """:class:`Constraint` codes (int8) of the constraint that sets each bound, shape ``(..., n)``."""

    lower: np.ndarray
    upper: np.ndarray


def _packed_limits(limits: JointLimits, dt: float, method: str) -> np.ndarray:
    """``(5, n)`` rows ``q_min, q_max, dq_max, ddq_max, wbar_max`` for the kernel, cached per ``dt``."""
    key = ("packed", dt, method)
    packed = limits._cache.get(key)
    if packed is None:
        if method == "naive":
            wmax = np.full(limits.n, np.inf)
        else:
            check_dt(limits, dt)
            wmax = max_wbar(limits, dt) * (1.0 + 1e-12) if method == "robust" else np.full(limits.n, np.inf)
        packed = np.ascontiguousarray(np.vstack([limits.q_min, limits.q_max, limits.dq_max, limits.ddq_max, wmax]))
        limits._cache[key] = packed
    return packed


def _wbar_array(wbar: Any, n: int) -> np.ndarray:
    if type(wbar) is float:
        return np.array((wbar,))
    try:
        raw = np.asarray(wbar)
        if raw.dtype.kind not in "iuf":  # numpy would convert "1" or a bool silently
            raise TypeError(f"dtype {raw.dtype}")
        w = raw.astype(np.float64, copy=False)
    except (TypeError, ValueError) as exc:
        raise ParameterError(f"wbar must be a non-negative number or an array of shape ({n},). Got: {wbar!r}") from exc
    if w.ndim == 0:
        return w.reshape(1)
    if w.shape != (n,):
        raise ParameterError(f"wbar must be a scalar or have shape ({n},). Got: shape {w.shape}")
    return w


def _raise_for(status: int, q: np.ndarray, dq: np.ndarray, w: np.ndarray, limits: JointLimits, dt: float,
               method: str) -> None:
    if decode_status(status).kind == StepStatus.WBAR_OUT_OF_RANGE:
        w = np.broadcast_to(w, (limits.n,))
        as_wbar(w, limits.n)
        check_wbar(limits, dt, w)
    as_state("q", q, limits.n)
    as_state("dq", dq, limits.n)
    raise AssertionError(f"unexplained kernel status {status}")  # pragma: no cover


def _run(q: Any, dq: Any, limits: Any, dt: Any, wbar: Any, method: Any, want_active: bool):
    limits = as_limits(limits)
    code = _METHOD_CODES.get(method) if isinstance(method, str) else None
    if code is None:
        raise ParameterError(f"method must be one of {METHODS}. Got: {method!r}")
    n = limits.n
    q = as_state("q", q, n, check_finite=False)  # the kernel reports non-finite entries
    dq = as_state("dq", dq, n, check_finite=False)
    dt = as_dt(dt)
    packed = _packed_limits(limits, dt, method)
    w = _wbar_array(wbar, n)
    q, dq = broadcast_states(q, dq)
    shape = q.shape
    Q = np.ascontiguousarray(q).reshape(-1, n)
    DQ = np.ascontiguousarray(dq).reshape(-1, n)
    out = np.empty((2,) + Q.shape)
    codes = np.empty((2,) + Q.shape, dtype=np.int8) if want_active else _kernel.NO_CODES
    status = _kernel.bounds_batch(Q, DQ, packed, w, dt, code, out, codes)
    if status:
        _raise_for(status, q, dq, w, limits, dt, method)
    bounds = AccBounds(out[0].reshape(shape), out[1].reshape(shape))
    if not want_active:
        return bounds
    return bounds, ActiveConstraints(codes[0].reshape(shape), codes[1].reshape(shape))


def acc_bounds(q: npt.ArrayLike, dq: npt.ArrayLike, limits: JointLimits, dt: float, wbar: npt.ArrayLike = 0.0,
               method: str = "robust") -> AccBounds:
    """Acceleration bounds that keep every joint safe for one control step and forever after.

    Args:
        q: joint positions, shape ``(..., n)`` (any leading batch dimensions).
        dq: joint velocities, shape ``(..., n)``, broadcast against ``q``.
        limits: :class:`~safe_joints.JointLimits` of the ``n`` joints.
        dt: control period, s: the commanded acceleration is held this long.
        wbar: bound on the additive acceleration disturbance ``|w| <= wbar``, rad/s², scalar or
            ``(n,)``. Used by ``"robust"`` only; must not exceed :func:`~safe_joints.max_wbar`.
        method: ``"robust"`` (Zanolli & Del Prete 2022, Algs. 1-4), ``"viability"`` (Del Prete
            2018: robust with ``wbar = 0``) or ``"naive"`` (one-step bounds, paper eq. 2).

    Returns:
        :class:`AccBounds` ``(lower, upper)``, rad/s², each of the broadcast shape ``(..., n)``:
        finite, ``lower <= upper`` and inside ``[-ddq_max, ddq_max]``. Any commanded acceleration
        in the interval keeps ``q`` within its limits at every instant of the step, ``|dq| <=
        dq_max`` at its end and the next state in the robust viability kernel, for every
        disturbance ``|w| <= wbar``. States outside the kernel get full braking
        (``lower == upper == ∓ddq_max``, Alg. 4).

    Raises:
        StateError: ``q`` or ``dq`` has the wrong shape or is not finite.
        ParameterError: ``dt <= 0``, ``wbar < 0`` or an unknown ``method``.
        DisturbanceTooLargeError: ``wbar > max_wbar(limits, dt)`` with ``method="robust"``.
        LimitsError: the limits are too tight for ``dt`` (see :func:`~safe_joints.core.viability.check_dt`).
    """
    return _run(q, dq, limits, dt, wbar, method, want_active=False)


def acc_bounds_with_active(q: npt.ArrayLike, dq: npt.ArrayLike, limits: JointLimits, dt: float,
                           wbar: npt.ArrayLike = 0.0, method: str = "robust") -> tuple[AccBounds, ActiveConstraints]:
    """:func:`acc_bounds` plus which :class:`Constraint` sets each bound (for Fig. 2-style maps)."""
    return _run(q, dq, limits, dt, wbar, method, want_active=True)
