"""The compiled per-joint kernel behind :func:`safe_joints.acc_bounds` and :func:`safe_joints.is_viable`.

One scalar formula per joint, compiled with numba and looped over a ``(m, n)`` batch; with
``NUMBA_DISABLE_JIT=1`` the same code runs as plain scalar Python (the benchmark's baseline).
The math is documented in :mod:`safe_joints.core.bounds`. numpy and numba only: no MuJoCo here (the
wrapper's per-step kernels are in :mod:`safe_joints.core.step_kernels`).
"""

from __future__ import annotations

import math

import numpy as np

from .jit import kernel
from .status import DQ_NOT_FINITE, Q_NOT_FINITE, WBAR_OUT_OF_RANGE

# Constraint codes (mirrored by safe_joints.core.bounds.Constraint).
POSITION, VELOCITY, VIABILITY, ACCELERATION, RECOVERY = 0, 1, 2, 3, 4
# Method codes.
ROBUST, VIABILITY_METHOD, NAIVE = 0, 1, 2
TOL = 1e-9  # relative slack for rounding on the kernel boundary



@kernel
def upper_side(D, V, dt, dq_max, brake, naive):
    """Upper-side bound on the effective acceleration, and the code of the constraint setting it.

    ``D``: distance to the limit ahead (``q_max - q``); ``V``: velocity toward it (``dq``);
    ``brake``: braking capability ``A = ddq_max - wbar``. The lower side is the same function of
    ``(q - q_min, -dq)``, negated.

    A joint without position limits has ``D = inf``: ``room``, ``pos`` and ``S`` are ``+inf``
    (``A > 0``: ``wbar <= ddq_max / 3``), so ``viab`` is ``+inf`` and the velocity candidate binds;
    no ``inf - inf`` arises (``tests/test_unlimited_bounds.py``).
    """
    room = D - dt * V
    pos = 2.0 * room / (dt * dt)
    vel = (dq_max - V) / dt
    if naive:
        if vel < pos:
            return vel, VELOCITY
        return pos, POSITION
    if not (D + D > dt * V):
        # The position peaks inside the step: bound -V²/(2D). The floor on the denominator keeps
        # it finite and >= -4A without loosening it above -ddq_max (unrecoverable either way).
        v2 = V * V
        pos = -v2 / max(D + D, v2 / (4.0 * brake), 1e-300)
    adt = brake * dt
    s = brake * (adt * dt - 4.0 * dt * V + 8.0 * D)
    viab = max(math.sqrt(max(s, 0.0)) - (V + V + adt), -(V + V)) * (0.5 / dt)
    best, code = pos, POSITION
    if vel < best:
        best, code = vel, VELOCITY
    if viab < best:
        best, code = viab, VIABILITY
    return best, code


@kernel
def side_inside(D, V, dq_max, brake, tol_q, tol_v):
    """Whether one side of a state is inside the robust viability kernel (up to the tolerances)."""
    if D < 0.0:
        return D >= -tol_q and V <= tol_v
    return V <= min(dq_max, math.sqrt(2.0 * brake * D)) + tol_v


@kernel
def joint_bounds(q, dq, q_min, q_max, dq_max, ddq_max, dt, wbar, method):
    """``(lower, upper, lower_code, upper_code)`` for one joint (Algorithms 1-4)."""
    naive = method == NAIVE
    shift = wbar if method == ROBUST else 0.0
    brake = ddq_max - shift
    ub, cu = upper_side(q_max - q, dq, dt, dq_max, brake, naive)
    lbn, cl = upper_side(q - q_min, -dq, dt, dq_max, brake, naive)
    ub -= shift
    if not (ub < ddq_max):
        ub, cu = ddq_max, ACCELERATION
    lb = shift - lbn
    if not (lb > -ddq_max):
        lb, cl = -ddq_max, ACCELERATION
    crossed = lb > ub
    if naive:
        recover = crossed
    else:
        tol_q = TOL * (q_max - q_min)
        tol_v = TOL * dq_max
        inside = side_inside(q_max - q, dq, dq_max, brake, tol_q, tol_v) and side_inside(
            q - q_min, -dq, dq_max, brake, tol_q, tol_v)
        recover = (not inside) or (lb - ub > TOL * ddq_max)
    if recover:
        # Algorithm 4 (brake against the threatened limit; with dq == 0 the nearer limit decides), but
        # never past what the other side allows: braking toward q_min stops at lb, the other side's
        # robust bound, which holds dq >= -dq_max (+ wbar) and the kernel of q_min. From beyond q_max
        # (a reset at a nominal limit outside the narrowed range) the joint thus moves in at <= dq_max
        # instead of accelerating at -ddq_max all the way, which passes dq_max once the overshoot
        # exceeds dq_max^2 / (2 ddq_max). Where the other side does not bind (lb <= -ddq_max) this is
        # the paper's full braking. docs/theory.md "Recovery" states what holds.
        down = q >= q_max or (dq > 0.0 and q >= q_min) or (dq == 0.0 and q + q >= q_min + q_max)
        a = min(lb, ddq_max) if down else max(ub, -ddq_max)
        return a, a, RECOVERY, RECOVERY
    if crossed:  # rounding on the kernel boundary: collapse to the midpoint (inside the box)
        mid = min(max(0.5 * (lb + ub), -ddq_max), ddq_max)
        return mid, mid, cl, cu
    return lb, ub, cl, cu


@kernel
def bounds_batch(Q, DQ, P, W, dt, method, out, codes):
    """Fill ``out[0]`` (lower), ``out[1]`` (upper) and, unless it is empty, ``codes`` (both
    ``(2, m, n)``) for a ``(m, n)`` batch of states.

    ``P`` is ``(5, n)``: rows ``q_min, q_max, dq_max, ddq_max, wbar_max``; ``W`` holds ``wbar``,
    shape ``(n,)`` or ``(1,)``. Returns a :mod:`~safe_joints.core.status` code: 0 when every input is
    valid, ``Q_NOT_FINITE | k`` when ``Q.flat[k]`` is not finite, ``DQ_NOT_FINITE | k`` when ``DQ.flat[k]``
    is not, ``WBAR_OUT_OF_RANGE | j`` when ``W`` is out of ``[0, wbar_max]`` at joint ``j`` (the caller
    builds the message).
    """
    m, n = Q.shape
    stride = 1 if W.shape[0] > 1 else 0
    for j in range(n):
        w = W[j * stride]
        if not (w >= 0.0 and w <= P[4, j]):
            return WBAR_OUT_OF_RANGE | j
    want = codes.size > 0
    for i in range(m):
        for j in range(n):
            q = Q[i, j]
            dq = DQ[i, j]
            if not math.isfinite(q):
                return Q_NOT_FINITE | (i * n + j)
            if not math.isfinite(dq):
                return DQ_NOT_FINITE | (i * n + j)
            lb, ub, cl, cu = joint_bounds(q, dq, P[0, j], P[1, j], P[2, j], P[3, j], dt, W[j * stride], method)
            out[0, i, j] = lb
            out[1, i, j] = ub
            if want:
                codes[0, i, j] = cl
                codes[1, i, j] = cu
    return 0


@kernel
def viable_batch(Q, DQ, q_min, q_max, dq_max, brake, tol, out):
    """``out[i] = all_j inside(Q[i, j], DQ[i, j])`` for a ``(m, n)`` batch of finite states."""
    m, n = Q.shape
    for i in range(m):
        ok = True
        for j in range(n):
            q = Q[i, j]
            dq = DQ[i, j]
            if not (side_inside(q_max[j] - q, dq, dq_max[j], brake[j], tol, tol)
                    and side_inside(q - q_min[j], -dq, dq_max[j], brake[j], tol, tol)):
                ok = False
                break
        out[i] = ok


NO_CODES = np.empty((0, 0, 0), dtype=np.int8)
