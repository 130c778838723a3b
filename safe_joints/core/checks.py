"""Input validation shared by the numeric functions (private)."""

from __future__ import annotations

from typing import Any

import numpy as np

from .errors import LimitsError, ParameterError, StateError
from .limits import JointLimits


def as_limits(limits: Any) -> JointLimits:
    """``limits`` itself if it is a :class:`JointLimits`, else :class:`LimitsError`."""
    if not isinstance(limits, JointLimits):
        raise LimitsError(f"limits must be a safe_joints.JointLimits. Got: {type(limits).__name__}")
    return limits


def as_state(name: str, x: Any, n: int, check_finite: bool = True) -> np.ndarray:
    """``x`` as a float64 array of shape ``(..., n)`` (with finite entries unless told not to check)."""
    try:
        arr = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise StateError(f"{name} must be an array of numbers of shape (..., {n}). Got: {x!r}") from exc
    if arr.ndim == 0 or arr.shape[-1] != n:
        raise StateError(f"{name} must have shape (..., {n}). Got: shape {arr.shape}")
    if check_finite and not np.isfinite(arr).all():
        bad = np.argwhere(~np.isfinite(arr))[0]
        raise StateError(f"{name} must be finite. Got: {arr[tuple(bad)]} at index {tuple(int(i) for i in bad)}")
    return arr


def broadcast_states(q: np.ndarray, dq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``q`` and ``dq`` broadcast to one shape, as writable arrays."""
    if q.shape == dq.shape:
        return q, dq
    try:
        shape = np.broadcast_shapes(q.shape, dq.shape)
    except ValueError as exc:
        raise StateError(f"q and dq must broadcast together. Got: shapes {q.shape} and {dq.shape}") from exc
    return np.broadcast_to(q, shape).copy(), np.broadcast_to(dq, shape).copy()


def as_count(name: str, value: Any, minimum: int = 1) -> int:
    """``value`` as an int ``>= minimum`` (0 or 1: a step count, a seed); a bool is not a count."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        what = {0: "a non-negative integer", 1: "a positive integer"}.get(minimum, f"an integer >= {minimum}")
        raise ParameterError(f"{name} must be {what}. Got: {value!r}")
    return int(value)


def as_dt(dt: Any) -> float:
    """``dt`` (s) as a positive finite float, else :class:`ParameterError`."""
    if isinstance(dt, (bool, np.bool_)) or not isinstance(dt, (int, float, np.integer, np.floating)):
        raise ParameterError(f"dt must be a positive finite number of seconds. Got: {dt!r}")
    value = float(dt)
    if not (value > 0 and np.isfinite(value)):
        raise ParameterError(f"dt must be a positive finite number of seconds. Got: {dt!r}")
    return value


def as_per_joint(name: str, value: Any, n: int, *, what: str = "a number") -> np.ndarray:
    """``value`` (scalar or ``(n,)``) as a new float64 array of shape ``(n,)``; checks type and shape only.
    Only real numbers are taken: a string (``"1"``), a bool, a complex or an object array is refused, where
    numpy would convert it silently."""
    try:
        raw = np.asarray(value)
        if raw.dtype.kind not in "iuf":
            raise TypeError(f"dtype {raw.dtype}")
        arr = raw.astype(np.float64, copy=False)  # (copied once, by the broadcast below)
    except (TypeError, ValueError) as exc:
        raise ParameterError(f"{name} must be {what} or an array of shape ({n},). Got: {value!r}") from exc
    if arr.ndim > 1 or (arr.ndim == 1 and arr.shape[0] != n):
        raise ParameterError(f"{name} must be a scalar or have shape ({n},). Got: shape {arr.shape}")
    return np.broadcast_to(arr, (n,)).copy()


def as_positive(name: str, value: Any, n: int, unit: str) -> np.ndarray:
    """``value`` (scalar or ``(n,)``, in ``unit``) as a float64 array ``(n,)``, finite and positive."""
    arr = as_per_joint(name, value, n, what=f"a positive number ({unit})")
    bad = np.flatnonzero(~(np.isfinite(arr) & (arr > 0)))
    if bad.size:
        j = int(bad[0])
        raise ParameterError(f"{name} must be finite and positive ({unit}). Got: {arr[j]} at joint {j}")
    return arr


def as_torque_limits(value: Any, n: int) -> np.ndarray:
    """A user's ``torque_limits`` (N m, scalar or ``(n,)``, e.g. a datasheet's) as a float64 array
    ``(n,)``, finite and positive: the largest actuator torque of each joint, both ways."""
    return as_positive("torque_limits", value, n, "N m")


def as_nonnegative(name: str, value: Any, n: int) -> np.ndarray:
    """``value`` (scalar or ``(n,)``) as a float64 array of shape ``(n,)``, finite and non-negative."""
    arr = as_per_joint(name, value, n, what="a non-negative number")
    bad = np.flatnonzero(~(np.isfinite(arr) & (arr >= 0)))
    if bad.size:
        j = int(bad[0])
        raise ParameterError(f"{name} must be finite and non-negative. Got: {arr[j]} at joint {j}")
    return arr


def as_wbar(wbar: Any, n: int) -> np.ndarray:
    """``wbar`` as a float64 array of shape ``(n,)``, finite and non-negative."""
    return as_nonnegative("wbar", wbar, n)


def as_tolerance(name: str, tol: Any) -> float:
    """``tol`` as a finite float >= 0, else :class:`ParameterError` naming ``name``."""
    if isinstance(tol, (bool, np.bool_)) or not isinstance(tol, (int, float, np.integer, np.floating)):
        raise ParameterError(f"{name} must be a finite number >= 0. Got: {tol!r}")
    value = float(tol)
    if not (value >= 0 and np.isfinite(value)):
        raise ParameterError(f"{name} must be a finite number >= 0. Got: {tol!r}")
    return value
