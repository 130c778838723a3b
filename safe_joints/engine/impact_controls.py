"""Controls for an impact the actuators cannot cancel (private; used by :mod:`safe_joints.engine.inverse_dynamics`).

When cancelling a constraint force would need more torque than the actuators have, the wrapper
cannot realise the commanded acceleration. :func:`keep_accelerations_in_bounds` then looks for the
controls whose realised accelerations leave the step's bounds as little as possible, by forward
solves of the current substep (MuJoCo's C functions called from numba-compiled code).
"""

from __future__ import annotations

import numpy as np

from ..core.jit import kernel
from ..core.linalg import copy_into, principal_block, solve_small
from .mjlib import mj_fwdAcceleration, mj_fwdActuation, mj_fwdConstraint, mj_mulM

REFINE_STEPS = 3  # Gauss-Newton steps of the search


@kernel
def implicit_block(c):
    """``c.block`` = the block of ``Mt = M + diag(implicit) + deriv`` on G then C (needs ``c.mass``)."""
    T = c.block_dofs
    principal_block(c.block, c.mass, c.implicit, T)
    D = c.velocity.deriv
    if D.shape[0] > 0:
        for i in range(T.shape[0]):
            for j in range(T.shape[0]):
                c.block[i, j] += D[T[i], T[j]]


@kernel
def realised_accel(mp, dp, c):
    """``(n + nc,)``: the realised accelerations of G then C for the continuous-time ``c.qacc`` of a
    forward solve, ``Mt_TT a_T = (M qacc)_T`` (the implicit step). None if ``Mt_TT`` is singular."""
    mj_mulM(mp, dp, c.force.ctypes.data, c.qacc.ctypes.data)
    T = c.block_dofs
    implicit_block(c)
    r = np.empty(T.shape[0])
    for i in range(T.shape[0]):
        r[i] = c.force[T[i]]
    return solve_small(c.block, r)


@kernel
def forward_without_applied(mp, dp, c):
    """A forward solve (actuation, smooth dynamics, constraints) of the current controls with
    ``qfrc_applied`` (the disturbance channel) left out, restored afterwards (``c.work[2]`` keeps it)."""
    work = c.work
    copy_into(work[2], c.qfrc_applied)
    c.qfrc_applied[:] = 0.0
    mj_fwdActuation(mp, dp)
    mj_fwdAcceleration(mp, dp)
    mj_fwdConstraint(mp, dp)
    copy_into(c.qfrc_applied, work[2])


@kernel
def restart_tree(mp, dp, c):
    """``c.work[3]`` on C = the realised accelerations of the tree dofs after the forward solve that
    :func:`forward_without_applied` just ran (the current controls' own ``a_C``): where Newton's steps
    on the tree equations stall, they converge from there (needs ``c.mass``)."""
    a = realised_accel(mp, dp, c)
    if a is None:
        return
    n = c.dofs.shape[0]
    for i in range(c.tree.shape[0]):
        c.work[3, c.tree[i]] = a[n + i]


@kernel
def _realised(mp, dp, c, out):
    """Accelerations (``out``, ``(n,)``) the current controls give the controlled dofs this substep:
    :func:`forward_without_applied`, then the integrator's implicit step on the controlled trees
    (:func:`realised_accel`; needs ``c.mass`` of the substep). ``c``: a
    :class:`~safe_joints.engine.arrays.ControlArrays`."""
    forward_without_applied(mp, dp, c)
    a = realised_accel(mp, dp, c)
    for i in range(out.shape[0]):
        out[i] = c.qacc[c.dofs[i]] if a is None else a[i]


@kernel
def _excess(a, bounds, e):
    """``e = a - clip(a, lower, upper)``; returns ``sum |e|``."""
    total = 0.0
    for i in range(a.shape[0]):
        e[i] = a[i] - min(max(a[i], bounds[0, i]), bounds[1, i])
        total += abs(e[i])
    return total


@kernel
def _set_controls(ctrl, acts, c):
    for i in range(acts.shape[0]):
        ctrl[acts[i]] = c[i]


@kernel
def _accept_if_better(mp, dp, c, candidate, best, score, a, e, a_try, e_try):
    """Simulate the controls ``candidate``; if their excess beats ``score`` copy them into ``best``
    (and their accelerations/excess into ``a``/``e``). Returns ``(score, accepted)``."""
    _set_controls(c.ctrl, c.acts, candidate)
    _realised(mp, dp, c, a_try)
    trial_score = _excess(a_try, c.bounds, e_try)
    if trial_score < score:
        copy_into(best, candidate)
        copy_into(a, a_try)
        copy_into(e, e_try)
        return trial_score, True
    return score, False


@kernel
def keep_accelerations_in_bounds(mp, dp, c, first, second):
    """Controls within the control range whose accelerations leave ``c.bounds`` as little as possible.

    Used when the actuators cannot cancel a constraint force (an impact). Starts from the better
    of the candidate controls ``first`` and ``second`` (``(n,)``), then takes up to
    :data:`REFINE_STEPS` Gauss-Newton steps on ``a(c) = clip(a(c), bounds)`` with a
    finite-difference sensitivity ``da/dc`` from forward solves, keeping a step (or its half or
    quarter) only when it reduces the excess. Leaves the result in ``c.ctrl``.
    """
    n = c.dofs.shape[0]
    lo, hi = c.actuators.ctrl_low, c.actuators.ctrl_high
    a, e, a_try, e_try, u, trial = np.empty(n), np.empty(n), np.empty(n), np.empty(n), first.copy(), np.empty(n)
    score, _ = _accept_if_better(mp, dp, c, first, u, np.inf, a, e, a_try, e_try)
    score, _ = _accept_if_better(mp, dp, c, second, u, score, a, e, a_try, e_try)
    S = np.empty((n, n))
    for _ in range(REFINE_STEPS):
        if score == 0.0:
            break
        for j in range(n):
            width = hi[j] - lo[j]
            # a finite-difference step of 0.1 % of the control range (of the control if unlimited)
            step = 1e-3 * (width if np.isfinite(width) else max(1.0, abs(u[j])))
            copy_into(trial, u)
            trial[j] = u[j] + step if u[j] + step <= hi[j] else u[j] - step
            _set_controls(c.ctrl, c.acts, trial)
            _realised(mp, dp, c, a_try)
            for i in range(n):
                S[i, j] = (a_try[i] - a[i]) / (trial[j] - u[j])
        delta = solve_small(S, -e)
        if delta is None:
            break
        improved = False
        for scale in (1.0, 0.5, 0.25):
            for i in range(n):
                trial[i] = min(max(u[i] + scale * delta[i], lo[i]), hi[i])
            score, improved = _accept_if_better(mp, dp, c, trial, u, score, a, e, a_try, e_try)
            if improved:
                break
        if not improved:
            break
    _set_controls(c.ctrl, c.acts, u)
