"""The wrapper's compiled per-step kernels: projection, violation count and unrealised substeps.

:func:`project_action` computes one step's bounds with :func:`safe_joints.core.joint_kernel.joint_bounds`
and projects the action; :func:`count_violations` counts logged substeps outside the limits;
:func:`count_unrealised` the logged substeps whose acceleration left the command by more than the
disturbance bound. numpy and numba
only (native controls are turned into accelerations by :func:`safe_joints.engine.inverse_dynamics.native_accel`).
"""

from __future__ import annotations

import math

from .jit import kernel
from .joint_kernel import RECOVERY, joint_bounds
from .status import ACTION_NOT_FINITE, DQ_NOT_FINITE, Q_NOT_FINITE


@kernel(inline="always")
def project_action(unit, s, c, accel):
    """Bounds for the current state of the controlled joints and the projected acceleration.

    ``unit``: the action as fractions of ``ddq_max`` (``(n,)``, clipped to [-1, 1] here); ``s``: a
    :class:`~safe_joints.engine.arrays.ProjectionSetup`; ``c``: the controller's
    :class:`~safe_joints.engine.arrays.ControlArrays` (state read from ``c.qpos``/``c.qvel``). The bounds
    are computed for ``p = q - half_h dq`` on limited joints and ``p = 0`` on unlimited ones
    (``s.packed`` holds the matching narrowed/virtual limits). ``s.scale`` False: clip
    ``unit * ddq_max`` into ``[lower, upper]``; True: map [-1, 1] affinely onto it. Fills
    ``c.bounds`` (lower, upper), ``accel`` (``(n,)``, rad/s²) and the controller's step buffers:
    ``c.accel[dofs] = accel``, ``c.ctrl_sum = 0``. Returns
    ``(intervention, recovering, status)``: the normalised size ``‖accel - unit ddq_max‖ / ‖ddq_max‖`` of the
    change (clipping ``unit`` to [-1, 1] included: a native control beyond ``ddq_max`` is changed too),
    whether a joint is in Algorithm 4's recovery, and a :mod:`~safe_joints.core.status` code: 0, or
    ``ACTION_NOT_FINITE | j`` if ``unit[j]`` is not finite, ``Q_NOT_FINITE | j`` / ``DQ_NOT_FINITE | j`` if
    joint ``j``'s state is not.
    """
    n = unit.shape[0]
    P, W = s.packed, s.wbar
    stride = 1 if W.shape[0] > 1 else 0
    change = 0.0
    norm = 0.0
    recovering = False
    for j in range(n):
        u = unit[j]
        if not math.isfinite(u):
            return 0.0, False, ACTION_NOT_FINITE | j
        dof = c.dofs[j]
        q = c.qpos[c.qadr[j]]
        dq = c.qvel[dof]
        if not (math.isfinite(q) and math.isfinite(dq)):
            return 0.0, False, (Q_NOT_FINITE if not math.isfinite(q) else DQ_NOT_FINITE) | j
        p = q - s.half_h * dq if s.limited[j] else 0.0
        dd = P[3, j]
        lb, ub, cl, cu = joint_bounds(p, dq, P[0, j], P[1, j], P[2, j], dd, s.dt, W[j * stride], s.method)
        desired = u * dd  # the command as given: clipping it to ddq_max below is part of the intervention
        u = min(max(u, -1.0), 1.0)
        if s.scale:
            a = lb + 0.5 * (u + 1.0) * (ub - lb)
        else:
            a = min(max(u * dd, lb), ub)
        c.bounds[0, j] = lb
        c.bounds[1, j] = ub
        accel[j] = a
        c.accel[dof] = a
        c.ctrl_sum[j] = 0.0
        change += (a - desired) ** 2
        norm += dd * dd
        if cu == RECOVERY:
            recovering = True
    intervention = math.sqrt(change / norm)
    if not math.isfinite(intervention):  # an action so large that its square overflowed: the same, scaled
        intervention = _scaled_intervention(unit, accel, P[3], math.sqrt(norm))
    return intervention, recovering, 0


@kernel(inline="always")
def _scaled_intervention(unit, accel, ddq_max, norm):
    """``‖accel - unit ddq_max‖ / norm`` without overflow for any finite ``unit`` (each term is
    ``(ddq_max_j / norm) (accel_j / ddq_max_j - unit_j)``, at most ``|accel_j / ddq_max_j - unit_j|``,
    summed by hypot)."""
    total = 0.0
    for j in range(unit.shape[0]):
        total = math.hypot(total, ddq_max[j] / norm * (accel[j] / ddq_max[j] - unit[j]))
    return total






@kernel(inline="always")  # inlined into run_substeps (a call costs ~0.15 µs); callable from Python too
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


@kernel
def count_unrealised(dq0, dq_log, accel, wbar, h, tol):
    """Number of substeps of a step in which some controlled joint's realised acceleration left
    ``[a - wbar, a + wbar]`` (by more than ``tol``, rad/s²): what the bounds' premise excludes.

    ``dq0``: ``(n,)`` velocities at the step's start (rad/s); ``dq_log``: ``(K, n)`` at the end of each of
    its ``K`` substeps; ``accel``: the step's command ``a`` (``(n,)``, rad/s²); ``wbar``: ``(n,)`` or
    ``(1,)`` (one for all joints), rad/s²; ``h``: the substep, s. The realised acceleration of substep
    ``k`` is ``(dq_log[k] - dq_log[k - 1]) / h``: exact under Euler and implicitfast (the velocity update
    of one substep) and, with an acceleration held over the substep, under RK4."""
    K, n = dq_log.shape
    stride = 1 if wbar.shape[0] > 1 else 0
    count = 0
    for k in range(K):
        for j in range(n):
            before = dq0[j] if k == 0 else dq_log[k - 1, j]
            if abs((dq_log[k, j] - before) / h - accel[j]) > wbar[j * stride] + tol:
                count += 1
                break
    return count
