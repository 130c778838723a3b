"""Per-joint velocity scales that no recorded impact can push past ``dq_max`` (pure numpy).

An inelastic impact maps the controlled joints' velocities ``dq`` (each ``|dq_j| <= s_j dq_max_j``) to
``dq+ = (I - P) dq`` (:mod:`safe_joints.engine.impact_margin`), so joint ``i`` leaves it with at most

    |dq+_i| / dq_max_i <= sum_j r_j s_j,    r_j = |(I - P)_ij| dq_max_j / dq_max_i,

one *row* ``r`` ``(n,)`` per joint and impact case (a contact subset, frictionless or sticking, a metric).
Every joint stays within its limit after every recorded impact iff ``r . s <= 1`` for every row.
:class:`ImpactRows` keeps the rows of each joint that no other row of it dominates (a row ``<=`` another
entrywise can never bind first); :func:`velocity_scales` finds the per-joint scales: the uniform scale
``s_u = 1 / max_i max_r sum_j r_j`` (one scale for all joints, what the rows allow at most), raised joint by
joint where no row binds, maximising ``sum_j s_j`` with every ``s_j`` in ``[s_u, 1]``: no joint slower than
under the uniform scale, and a joint whose momentum hardly moves the others faster. :func:`braking_room`
bounds the extra braking distance each joint needs after those impacts.
"""

from __future__ import annotations

import numpy as np

from .errors import ParameterError
from .linprog import maximize

__all__ = ["ImpactRows", "braking_room", "velocity_scales"]

_SLACK = 1e-9  # a row within this of 1 counts as satisfied (the simplex's rounding, not physics)
_CHUNK = 256  # impact cases compared at once


def _undominated(rows: np.ndarray) -> np.ndarray:
    """The rows of ``rows`` ``(k, n)`` that no other row is ``>=`` entrywise (of equal rows, the first)."""
    if rows.shape[0] <= 1:
        return rows
    ge = (rows[None, :, :] >= rows[:, None, :]).all(-1)  # ge[a, b]: row b >= row a everywhere
    strictly = ge & ~ge.T  # b >= a and a is not >= b
    earlier_equal = np.triu(ge & ge.T, k=1).T  # b == a with b before a
    return rows[~(strictly | earlier_equal).any(1)]


class ImpactRows:
    """The undominated rows ``r`` of each of ``n`` joints (see the module docstring), as impacts are added."""

    def __init__(self, n: int) -> None:
        self.n = n
        self._rows = [np.zeros((0, n)) for _ in range(n)]

    def add(self, cases: np.ndarray) -> None:
        """Add ``cases`` ``(c, n, n)``: per impact case, ``cases[k, i, j]`` the row entry ``r_j`` of joint ``i``."""
        cases = np.asarray(cases, dtype=float)
        if cases.ndim != 3 or cases.shape[1:] != (self.n, self.n) or not np.isfinite(cases).all():
            raise ParameterError(f"cases must be finite, of shape (c, {self.n}, {self.n}). Got: shape {cases.shape}")
        for i in range(self.n):
            self.add_rows(i, cases[:, i, :])

    def add_rows(self, i: int, rows: np.ndarray) -> None:
        """Add rows ``(k, n)`` of joint ``i`` (e.g. another estimate's), keeping the undominated ones."""
        rows = np.asarray(rows, dtype=float)
        if rows.ndim != 2 or rows.shape[1] != self.n or not np.isfinite(rows).all():
            raise ParameterError(f"rows must be finite, of shape (k, {self.n}). Got: shape {rows.shape}")
        if rows.shape[0] > _CHUNK:  # bounded temporaries: (chunk, chunk, n) and (chunk, kept, n) booleans
            order = np.argsort(-rows.sum(axis=1))  # likely dominators first
            for start in range(0, rows.shape[0], _CHUNK):
                self.add_rows(i, rows[order[start:start + _CHUNK]])
            return
        kept, new = self._rows[i], _undominated(rows)
        if kept.shape[0]:
            new = new[~(kept[None, :, :] >= new[:, None, :]).all(-1).any(1)]  # dominated by a kept row
            if new.shape[0]:
                kept = kept[~(new[None, :, :] >= kept[:, None, :]).all(-1).any(1)]  # kept rows a new one dominates
        self._rows[i] = np.vstack([kept, new])

    def rows(self, i: int) -> np.ndarray:
        """The undominated rows ``(k, n)`` of joint ``i``."""
        return self._rows[i]

    def all_rows(self) -> tuple[np.ndarray, np.ndarray]:
        """``(rows (k, n), joint (k,))``: every kept row and the joint it bounds."""
        joint = np.concatenate([np.full(r.shape[0], i) for i, r in enumerate(self._rows)]).astype(np.intp)
        return np.vstack(self._rows), joint


def velocity_scales(rows: np.ndarray) -> tuple[float, np.ndarray]:
    """``(s_u, s)``: the uniform scale and the per-joint scales ``(n,)`` of the module docstring for the rows
    ``(k, n)`` (non-negative; ``k = 0``: no impact, all ones). ``r . s <= 1`` holds for every row (to 1e-9)."""
    rows = np.asarray(rows, dtype=float)
    if rows.ndim != 2 or not np.isfinite(rows).all() or (rows < 0).any():
        raise ParameterError(f"rows must be a finite non-negative (k, n) array. Got: shape {rows.shape}")
    n = rows.shape[1]
    if rows.shape[0] == 0:
        return 1.0, np.ones(n)
    uniform = min(1.0, 1.0 / max(float(rows.sum(1).max()), 1e-300))
    floor = np.full(n, uniform)
    room = np.maximum(1.0 - rows @ floor, 0.0)  # each row's slack at the uniform scales (>= 0: they satisfy it)
    # cutting planes: the LP over the rows that bind, adding the rows the candidate breaks most, until none is broken
    active = np.zeros(rows.shape[0], bool)
    active[np.argsort(room)[: 4 * n]] = True
    for _ in range(rows.shape[0]):
        extra = maximize(np.ones(n), rows[active], room[active], 1.0 - floor)
        violation = np.where(active, 0.0, rows @ extra - room)
        if not violation.max() > _SLACK:
            break
        worst = np.argsort(-violation)[: 4 * n]  # the most violated few: the LP stays small
        active[worst[violation[worst] > _SLACK]] = True
    scales = floor + extra
    excess = float((rows @ scales).max() - 1.0)
    # (cannot happen with the loop above: every row ends satisfied or active)
    if not (excess <= _SLACK and np.isfinite(scales).all() and (scales >= uniform - 1e-12).all()):
        raise ArithmeticError(f"the per-joint scales break a row by {excess:.3g}")
    return uniform, scales


def braking_room(rows: np.ndarray, row_joint: np.ndarray, scales: np.ndarray, dq_max: np.ndarray,
                 brake: np.ndarray, dt: float) -> np.ndarray:
    """The extra braking distance (rad, ``(n,)``) each joint needs after any of the impacts ``rows`` ``(k, n)``
    (``row_joint`` ``(k,)``: the joint each bounds), every joint entering with ``|dq_j| <= scales_j dq_max_j``
    and braking with ``brake`` (rad/s², ``(n,)``) in control periods of ``dt`` (s).

    Joint ``i`` entering toward its limit at ``v0`` (``0 <= v0 <= V = s_i dq_max_i``: the bounds kept it able
    to stop from ``v0``) leaves a row's impact at most at ``a v0 + D`` (``a = r_i``, ``D = dq_max_i sum_{j != i}
    r_j s_j``: the other joints' momentum), which needs ``g(v) = v² / (2 b) + v dt / 2`` of room (the
    discrete-time braking distance, as the bounds' kernel); the extra room is the largest
    ``g(a v0 + D) - g(v0)`` over ``v0`` in ``[0, V]``, a quadratic: its ends and its stationary point. Over
    the rows, so also the joint thrown from rest (``v0 = 0``) and a joint the impact slows (``a < 1``)."""
    n = dq_max.shape[0]
    room = np.zeros(n)
    for i in range(n):
        own = rows[row_joint == i]
        if own.shape[0] == 0:
            continue
        a = own[:, i]
        push = (own @ scales - a * scales[i]) * dq_max[i]
        top = scales[i] * dq_max[i]

        def extra(v0: np.ndarray, a=a, push=push, b=brake[i]) -> np.ndarray:
            v = a * v0 + push
            return (v * v - v0 * v0) / (2.0 * b) + (v - v0) * dt / 2.0

        with np.errstate(divide="ignore", invalid="ignore"):  # a = 1: linear, no stationary point
            stationary = (a * push + (a - 1.0) * brake[i] * dt / 2.0) / (1.0 - a * a)
        stationary = np.clip(np.where(np.isfinite(stationary), stationary, 0.0), 0.0, top)
        room[i] = max(0.0, float(np.max([extra(np.zeros_like(a)), extra(np.full_like(a, top)),
                                         extra(stationary)])))
    return room
