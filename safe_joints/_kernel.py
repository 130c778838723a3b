"""The compiled per-joint kernel behind :func:`safe_joints.acc_bounds` and :func:`safe_joints.is_viable`.

One scalar formula per joint, compiled with numba and looped over a ``(m, n)`` batch; with
``NUMBA_DISABLE_JIT=1`` the same code runs as plain scalar Python (the benchmark's baseline).
The math is documented in :mod:`safe_joints.bounds`. The wrapper's per-step helpers live here too
(:func:`project_action`, :func:`native_accel`, :func:`count_violations`, and :func:`solve_small`,
which the impact search shares).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# Constraint codes (mirrored by safe_joints.bounds.Constraint).
POSITION, VELOCITY, VIABILITY, ACCELERATION, RECOVERY = 0, 1, 2, 3, 4
# Method codes.
ROBUST, VIABILITY_METHOD, NAIVE = 0, 1, 2
TOL = 1e-9  # relative slack for rounding on the kernel boundary

_JIT = dict(cache=True, nogil=True, error_model="numpy")


@njit(**_JIT)
def upper_side(D, V, dt, dq_max, brake, naive):
    """Upper-side bound on the effective acceleration, and the code of the constraint setting it.

    ``D``: distance to the limit ahead (``q_max - q``); ``V``: velocity toward it (``dq``);
    ``brake``: braking capability ``A = ddq_max - wbar``. The lower side is the same function of
    ``(q - q_min, -dq)``, negated.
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


@njit(**_JIT)
def side_inside(D, V, dq_max, brake, tol_q, tol_v):
    """Whether one side of a state is inside the robust viability kernel (up to the tolerances)."""
    if D < 0.0:
        return D >= -tol_q and V <= tol_v
    return V <= min(dq_max, math.sqrt(2.0 * brake * D)) + tol_v


@njit(**_JIT)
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
        # Algorithm 4; with dq == 0 the nearer limit decides.
        down = q >= q_max or (dq > 0.0 and q >= q_min) or (dq == 0.0 and q + q >= q_min + q_max)
        a = -ddq_max if down else ddq_max
        return a, a, RECOVERY, RECOVERY
    if crossed:  # rounding on the kernel boundary: collapse to the midpoint (inside the box)
        mid = min(max(0.5 * (lb + ub), -ddq_max), ddq_max)
        return mid, mid, cl, cu
    return lb, ub, cl, cu


@njit(**_JIT)
def bounds_batch(Q, DQ, P, W, dt, method, out, codes):
    """Fill ``out[0]`` (lower), ``out[1]`` (upper) and, unless it is empty, ``codes`` (both
    ``(2, m, n)``) for a ``(m, n)`` batch of states.

    ``P`` is ``(5, n)``: rows ``q_min, q_max, dq_max, ddq_max, wbar_max``; ``W`` holds ``wbar``,
    shape ``(n,)`` or ``(1,)``. Returns 0 when every input is valid, ``1 + k`` when ``Q.flat[k]``
    is not finite, ``-1 - k`` when ``DQ.flat[k]`` is not, and ``2**40 + j`` when ``W`` is out of
    ``[0, wbar_max]`` at joint ``j`` (the caller builds the message).
    """
    m, n = Q.shape
    stride = 1 if W.shape[0] > 1 else 0
    for j in range(n):
        w = W[j * stride]
        if not (w >= 0.0 and w <= P[4, j]):
            return 2**40 + j
    want = codes.size > 0
    for i in range(m):
        for j in range(n):
            q = Q[i, j]
            dq = DQ[i, j]
            if not math.isfinite(q):
                return 1 + i * n + j
            if not math.isfinite(dq):
                return -1 - (i * n + j)
            lb, ub, cl, cu = joint_bounds(q, dq, P[0, j], P[1, j], P[2, j], P[3, j], dt, W[j * stride], method)
            out[0, i, j] = lb
            out[1, i, j] = ub
            if want:
                codes[0, i, j] = cl
                codes[1, i, j] = cu
    return 0


@njit(**_JIT)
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


@njit(**_JIT)
def project_action(unit, qpos, qvel, qadr, dofs, limited, half_h, P, W, dt, method, scale, lower, upper, accel,
                   accel_full, damping, damped, ctrl_sum):
    """Bounds for the current state of the selected joints and the projected acceleration.

    ``unit``: the action as fractions of ``ddq_max`` (``(n,)``, clipped to [-1, 1] here); the
    bounds are computed for ``p = q - half_h dq`` on limited joints and ``p = 0`` on unlimited ones
    (``P`` holds the matching narrowed/virtual limits). ``scale`` False: clip ``unit * ddq_max``
    into ``[lower, upper]``; True: map [-1, 1] affinely onto it. Fills ``lower``, ``upper``,
    ``accel`` (rad/s²), and the controller's buffers: ``accel_full[dofs] = accel``,
    ``damped = damping * accel``, ``ctrl_sum = 0``. Returns ``(intervention, recovering, status)``: the normalised size
    ``‖accel - desired‖ / ‖ddq_max‖``, whether a joint is in Algorithm 4's recovery, and 0, or
    ``1 + j`` if ``unit[j]`` is not finite, or ``-1 - j`` if joint ``j``'s state is not finite.
    """
    n = unit.shape[0]
    stride = 1 if W.shape[0] > 1 else 0
    change = 0.0
    norm = 0.0
    recovering = False
    for j in range(n):
        u = unit[j]
        if not math.isfinite(u):
            return 0.0, False, 1 + j
        q = qpos[qadr[j]]
        dq = qvel[dofs[j]]
        if not (math.isfinite(q) and math.isfinite(dq)):
            return 0.0, False, -1 - j
        p = q - half_h * dq if limited[j] else 0.0
        dd = P[3, j]
        lb, ub, cl, cu = joint_bounds(p, dq, P[0, j], P[1, j], P[2, j], dd, dt, W[j * stride], method)
        u = min(max(u, -1.0), 1.0)
        desired = u * dd
        if scale:
            a = lb + 0.5 * (u + 1.0) * (ub - lb)
        else:
            a = min(max(desired, lb), ub)
        lower[j] = lb
        upper[j] = ub
        accel[j] = a
        accel_full[dofs[j]] = a
        damped[j] = damping[j] * a
        ctrl_sum[j] = 0.0
        change += (a - desired) ** 2
        norm += dd * dd
        if cu == RECOVERY:
            recovering = True
    return math.sqrt(change / norm), recovering, 0


@njit(**_JIT)
def solve_small(S, r):
    """Solve ``S x = r`` (``n`` small) by Gaussian elimination with partial pivoting; None if singular."""
    n = r.shape[0]
    A = S.copy()
    x = r.copy()
    for k in range(n):
        p = k + np.argmax(np.abs(A[k:, k]))
        if abs(A[p, k]) < 1e-12:
            return None
        if p != k:
            for col in range(n):
                A[k, col], A[p, col] = A[p, col], A[k, col]
            x[k], x[p] = x[p], x[k]
        for row in range(k + 1, n):
            f = A[row, k] / A[k, k]
            for col in range(k, n):
                A[row, col] -= f * A[k, col]
            x[row] -= f * x[k]
    for k in range(n - 1, -1, -1):
        acc = x[k]
        for col in range(k + 1, n):
            acc -= A[k, col] * x[col]
        x[k] = acc / A[k, k]
    return x


@njit(**_JIT)
def native_accel(mass, dofs, damping, ctrl, acts, lo, hi, gain, bias, passive, ddq_max, out):
    """Accelerations, as fractions of ``ddq_max``, that the controls ``ctrl`` (``(nu,)``) give the
    selected dofs this substep: ``(M[dofs, dofs] + diag(damping)) a = gain clip(ctrl[acts], lo, hi)
    - bias[dofs] + passive[dofs]``, ``out = a / ddq_max`` (``(n,)``). ``mass``: the dense ``(nv, nv)``
    inertia. Returns False when that matrix is singular."""
    n = dofs.shape[0]
    S = np.empty((n, n))
    r = np.empty(n)
    for i in range(n):
        for j in range(n):
            S[i, j] = mass[dofs[i], dofs[j]]
        S[i, i] += damping[i]
        c = min(max(ctrl[acts[i]], lo[i]), hi[i])
        r[i] = gain[i] * c - bias[dofs[i]] + passive[dofs[i]]
    a = solve_small(S, r)
    if a is None:
        return False
    for i in range(n):
        out[i] = a[i] / ddq_max[i]
    return True


@njit(**_JIT)
def count_violations(q_log, dq_log, q_min, q_max, dq_max, limited, tol):
    """Number of (substep, joint) entries of ``(K, n)`` logs outside the limits (+ ``tol``)."""
    count = 0
    K, n = q_log.shape
    for k in range(K):
        for j in range(n):
            q = q_log[k, j]
            if abs(dq_log[k, j]) > dq_max[j] + tol or (limited[j] and (q > q_max[j] + tol or q < q_min[j] - tol)):
                count += 1
    return count
