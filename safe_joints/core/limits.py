"""Joint limits: the robot's data, validated once and frozen.

*Limits* are properties of the robot (``q_min``, ``q_max``, ``dq_max``, ``ddq_max``). The per-step
acceleration interval computed from them is called *bounds* (see :mod:`safe_joints.core.bounds`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .errors import LimitsError

__all__ = ["JointLimits"]

_FIELDS = ("q_min", "q_max", "dq_max", "ddq_max")


def _frozen(x: np.ndarray) -> np.ndarray:
    x = np.array(x, dtype=np.float64, copy=True)
    x.setflags(write=False)
    return x


@dataclass(frozen=True, eq=False)
class JointLimits:
    """Position, velocity and acceleration limits of ``n`` independent joints.

    Args:
        q_min: lower position limits, rad (or m for slide joints), shape ``(n,)`` or scalar.
        q_max: upper position limits, same units, shape ``(n,)`` or scalar; ``q_max > q_min``.
            ``q_min = -inf`` with ``q_max = +inf`` is a joint without position limits (a continuous
            joint): its bounds hold the velocity and acceleration limits only (:attr:`limited`).
        dq_max: symmetric velocity limits ``|dq| <= dq_max``, rad/s, ``(n,)`` or scalar, ``> 0``.
        ddq_max: symmetric acceleration limits ``|ddq| <= ddq_max``, rad/s², ``(n,)`` or scalar,
            ``> 0``.

    Scalars broadcast against the arrays; all four fields are stored as read-only float64 arrays
    of shape ``(n,)``. Invalid data raises :class:`~safe_joints.LimitsError` naming the field, the
    joint index and the value.

    Example:
        >>> limits = JointLimits(q_min=-2.0, q_max=2.0, dq_max=5.0, ddq_max=10.0)
        >>> limits.n
        1
    """

    q_min: np.ndarray
    q_max: np.ndarray
    dq_max: np.ndarray
    ddq_max: np.ndarray
    _cache: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        raw = {}
        for name in _FIELDS:
            value = getattr(self, name)
            try:
                arr = np.asarray(value, dtype=np.float64)
            except (TypeError, ValueError) as exc:
                raise LimitsError(f"{name} must be a number or a 1-D array of numbers. Got: {value!r}") from exc
            if arr.ndim > 1:
                raise LimitsError(f"{name} must be a scalar or a 1-D array. Got: shape {arr.shape}")
            raw[name] = arr
        lengths = {name: arr.shape[0] for name, arr in raw.items() if arr.ndim == 1}
        if len(set(lengths.values())) > 1:
            raise LimitsError(f"q_min, q_max, dq_max and ddq_max must have one length n. Got: lengths {lengths}")
        n = next(iter(lengths.values()), 1)
        if n == 0:
            raise LimitsError("limits must describe at least one joint. Got: n = 0")
        for name in _FIELDS:
            raw[name] = np.broadcast_to(raw[name], (n,))
        unlimited = (raw["q_min"] == -np.inf) & (raw["q_max"] == np.inf)  # a continuous joint
        for name, arr in raw.items():
            bad = np.flatnonzero(~np.isfinite(arr) & ~(unlimited if name in ("q_min", "q_max") else False))
            if bad.size:
                j = int(bad[0])
                if name in ("q_min", "q_max") and not np.isnan(arr[j]):
                    raise LimitsError(f"{name} must be finite, or q_min = -inf with q_max = +inf (a joint without "
                                      f"position limits). Got: {arr[j]} at joint {j}")
                raise LimitsError(f"{name} must be finite. Got: {arr[j]} at joint {j}")
        for name in ("dq_max", "ddq_max"):
            bad = np.flatnonzero(raw[name] <= 0)
            if bad.size:
                j = int(bad[0])
                raise LimitsError(f"{name} must be positive. Got: {raw[name][j]} at joint {j}")
        bad = np.flatnonzero(raw["q_min"] >= raw["q_max"])
        if bad.size:
            j = int(bad[0])
            raise LimitsError(
                f"q_min must be below q_max. Got: q_min = {raw['q_min'][j]}, q_max = {raw['q_max'][j]} "
                f"at joint {j}"
            )
        with np.errstate(over="ignore"):  # the bounds use q_max - q_min: it must not overflow to inf
            width = raw["q_max"] - raw["q_min"]
        bad = np.flatnonzero(~np.isfinite(width) & ~unlimited)
        if bad.size:
            j = int(bad[0])
            raise LimitsError(f"q_max - q_min must be finite. Got: {width[j]} at joint {j}")
        for name, arr in raw.items():
            object.__setattr__(self, name, _frozen(arr))

    @property
    def n(self) -> int:
        """Number of joints."""
        return int(self.q_min.shape[0])

    @property
    def q_range(self) -> np.ndarray:
        """``q_max - q_min``, shape ``(n,)`` (``inf`` for a joint without position limits)."""
        return self.q_max - self.q_min

    @property
    def limited(self) -> np.ndarray:
        """Whether each joint has a position range, bool ``(n,)`` (False: ``q_min = -inf``, ``q_max = +inf``)."""
        return np.isfinite(self.q_min)

    def __len__(self) -> int:
        return self.n

    def __getitem__(self, index: Any) -> JointLimits:
        """Limits of a subset of joints (an index, slice, mask or index array)."""
        idx = np.atleast_1d(np.arange(self.n)[index])
        return JointLimits(self.q_min[idx], self.q_max[idx], self.dq_max[idx], self.ddq_max[idx])

    def replace(self, **changes: Any) -> JointLimits:
        """A copy with some fields replaced, validated again."""
        unknown = set(changes) - set(_FIELDS)
        if unknown:
            raise LimitsError(f"replace() fields must be among {_FIELDS}. Got: {sorted(unknown)}")
        values = {name: changes.get(name, getattr(self, name)) for name in _FIELDS}
        return JointLimits(**values)

    def shrink_positions(self, margin: Any) -> JointLimits:
        """Limits whose position range is narrowed by ``margin`` (scalar or ``(n,)``) on each side.

        Raises :class:`~safe_joints.LimitsError` when the margin leaves no range.
        """
        try:
            margin = np.broadcast_to(np.asarray(margin, dtype=np.float64), (self.n,))
        except (TypeError, ValueError) as exc:
            raise LimitsError(f"margin must be a number or an array of shape ({self.n},). Got: {margin!r}") from exc
        if np.any(margin < 0) or not np.all(np.isfinite(margin)):
            raise LimitsError(f"margin must be finite and non-negative. Got: {margin}")
        lo, hi = self.q_min + margin, self.q_max - margin
        bad = np.flatnonzero(lo >= hi)
        if bad.size:
            j = int(bad[0])
            raise LimitsError(
                f"margin must be smaller than half the position range. Got: margin {margin[j]} for "
                f"range {self.q_range[j]} at joint {j}"
            )
        return self.replace(q_min=lo, q_max=hi)

    def contains(self, q: Any, dq: Any, atol: float = 0.0) -> np.ndarray:
        """Whether ``(q, dq)`` (shape ``(..., n)``) is inside the position and velocity limits.

        Returns a bool array of shape ``(...)``: True where every joint is within
        ``[q_min - atol, q_max + atol]`` and ``|dq| <= dq_max + atol``.
        """
        q = np.asarray(q, dtype=np.float64)
        dq = np.asarray(dq, dtype=np.float64)
        ok = (q >= self.q_min - atol) & (q <= self.q_max + atol) & (np.abs(dq) <= self.dq_max + atol)
        return np.all(ok, axis=-1)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, JointLimits):
            return NotImplemented
        return all(np.array_equal(getattr(self, f), getattr(other, f)) for f in _FIELDS)

    def __hash__(self) -> int:
        return hash(tuple(getattr(self, f).tobytes() for f in _FIELDS))

    def __repr__(self) -> str:
        parts = ", ".join(f"{f}={np.array2string(getattr(self, f), precision=4, separator=', ')}" for f in _FIELDS)
        return f"JointLimits({parts})"
