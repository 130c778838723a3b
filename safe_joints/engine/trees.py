"""Dynamics of the controlled joints' kinematic trees for the compiled kernels (private).

The controlled dofs G share their trees with uncontrolled dofs C (passive joints, fingers driven by
pass-through actuators). With ``Mt = M + diag(implicit) + deriv`` (the matrix the integrator solves
with: :func:`safe_joints.engine.actuators.implicit_diagonal`, and ``deriv`` the state-dependent rest
of ``-h qDeriv`` where the model has one, :mod:`safe_joints.engine.implicit`; zero-sized otherwise)
and ``r = qfrc_actuator + passive - bias (+ qfrc_constraint)`` the forces other than the controlled
actuators', a substep realises ``Mt a = r + tau`` on the trees, ``tau`` nonzero on G only. Given the commanded ``a_G``:

* ``Mt_CC a_C = r_C - Mt_CG a_G`` (:func:`tree_accel`), and then
* ``tau_G = Mt_GG a_G + Mt_GC a_C - r_G`` (:func:`controlled_torque`).

``c`` is always a :class:`~safe_joints.engine.arrays.ControlArrays`; ``c.mass`` must hold the dense
inertia of the substep (:func:`fill_mass`) wherever C is not empty or a realised acceleration is
asked for. Without C the torque uses ``mj_mulM`` and needs no dense inertia.
"""

from __future__ import annotations

import numpy as np

from ..core.jit import kernel
from ..core.linalg import copy_into, solve_small
from .mjlib import mj_fullM, mj_invConstraint, mj_mulM, mj_solveM


@kernel(inline="always")
def fill_mass(mp, dp, c):
    """``c.mass`` = the dense ``(nv, nv)`` inertia of the current substep."""
    mj_fullM(mp, dp, c.mass.ctypes.data)


@kernel(inline="always")
def deriv_dot(c, row, a):
    """``sum_j deriv[row, j] a[j]`` over the trees' dofs G and C: the force of the state-dependent
    implicit term (:class:`~safe_joints.engine.arrays.VelocityTerms`) at dof ``row``; 0 without one."""
    D = c.velocity.deriv
    s = 0.0
    if D.shape[0] > 0:
        for j in c.block_dofs:
            s += D[row, j] * a[j]
    return s


@kernel
def tree_accel(c, constrained):
    """``c.work[3]``: ``a_G = c.accel[G]`` and the ``a_C`` the trees' own forces give with it (zero
    elsewhere); ``constrained``: include ``qfrc_constraint`` in ``r_C``. Needs ``c.mass`` and
    ``qfrc_actuator`` of the substep when C is not empty. Returns False if ``Mt_CC`` is singular."""
    w = c.work
    for v in range(w.shape[1]):
        w[3, v] = 0.0
    for g in c.dofs:
        w[3, g] = c.accel[g]
    nc = c.tree.shape[0]
    if nc == 0:
        return True
    S = np.empty((nc, nc))
    r = np.empty(nc)
    for i in range(nc):
        ci = c.tree[i]
        r[i] = c.qfrc_actuator[ci] + c.passive[ci] - c.bias[ci]
        if constrained:
            r[i] += c.qfrc_constraint[ci]
        for g in c.dofs:
            r[i] -= c.mass[ci, g] * w[3, g]
        r[i] -= deriv_dot(c, ci, w[3])  # (w[3] is a_G here: zero on C)
        for j in range(nc):
            S[i, j] = c.mass[ci, c.tree[j]]
            if c.velocity.deriv.shape[0] > 0:
                S[i, j] += c.velocity.deriv[ci, c.tree[j]]
        S[i, i] += c.implicit[ci]
    x = solve_small(S, r)
    if x is None:
        return False
    for i in range(nc):
        w[3, c.tree[i]] = x[i]
    return True


@kernel
def _tree_force(c):
    """``c.force[G] = ((M + deriv) a)_G`` for ``a = c.work[3]`` on G and C (dense, from ``c.mass``)."""
    w = c.work
    for g in c.dofs:
        s = deriv_dot(c, g, w[3])
        for h in c.dofs:
            s += c.mass[g, h] * w[3, h]
        for h in c.tree:
            s += c.mass[g, h] * w[3, h]
        c.force[g] = s


@kernel(inline="always")
def controlled_torque(mp, dp, c, constrained, tau):
    """``tau[:n]`` = ``(Mt a)_G + bias_G - passive_G [- qfrc_constraint_G]``: the joint torque the
    controlled actuators must produce, for ``a = c.work[3]`` (from :func:`tree_accel`), or, with no
    tree dofs, ``a = c.accel`` (``c.work[3]`` unused). ``tau``: a scratch row (``c.work[1]``): an
    allocation here would cost more than the arithmetic."""
    if c.tree.shape[0] == 0:
        mj_mulM(mp, dp, c.force.ctypes.data, c.accel.ctypes.data)
        for i in range(c.dofs.shape[0]):
            g = c.dofs[i]
            tau[i] = c.force[g] + c.implicit[g] * c.accel[g] + deriv_dot(c, g, c.accel) + c.bias[g] - c.passive[g]
    else:
        _tree_force(c)
        for i in range(c.dofs.shape[0]):
            g = c.dofs[i]
            tau[i] = c.force[g] + c.implicit[g] * c.work[3, g] + c.bias[g] - c.passive[g]
    if constrained:
        for i in range(c.dofs.shape[0]):
            tau[i] -= c.qfrc_constraint[c.dofs[i]]


@kernel
def continuous_qacc(mp, dp, c):
    """``c.qacc`` on G and C = the continuous-time acceleration the constraint solver sees for the
    realised ``a = c.work[3]``: ``M qacc = Mt a``, i.e. ``qacc = a + M^-1 ((Mt - M) a)`` (the
    other trees keep their ``qacc``)."""
    work = c.work
    work[0, :] = 0.0
    for g in c.dofs:
        work[0, g] = c.implicit[g] * work[3, g] + deriv_dot(c, g, work[3])
    for h in c.tree:
        work[0, h] = c.implicit[h] * work[3, h] + deriv_dot(c, h, work[3])
    mj_solveM(mp, dp, work[1].ctypes.data, work[0].ctypes.data, 1)
    for g in c.dofs:
        c.qacc[g] = work[3, g] + work[1, g]
    for h in c.tree:
        c.qacc[h] = work[3, h] + work[1, h]


NEWTON_STEPS = 8  # Newton steps of converge_tree
NEWTON_TOL = 1e-11  # N·m: residual of the tree dofs' equations (relative to 1 + the largest force) that stops it


@kernel
def _tree_residual(mp, dp, c, g):
    """``g`` (``(nc,)``) = ``(Mt a)_C - r_C - qfrc_constraint_C(a)`` for ``a = c.work[3]``, the
    constraint force from ``mj_invConstraint`` at the continuous-time acceleration of ``a``;
    returns ``max |g|`` relative to ``1 + max |r_C|``."""
    continuous_qacc(mp, dp, c)
    mj_invConstraint(mp, dp)
    a = c.work[3]
    worst, size = 0.0, 1.0
    for i in range(c.tree.shape[0]):
        ci = c.tree[i]
        r = c.qfrc_actuator[ci] + c.passive[ci] - c.bias[ci]
        s = c.implicit[ci] * a[ci] + deriv_dot(c, ci, a) - r - c.qfrc_constraint[ci]
        for g_dof in c.dofs:
            s += c.mass[ci, g_dof] * a[g_dof]
        for h in c.tree:
            s += c.mass[ci, h] * a[h]
        g[i] = s
        worst = max(worst, abs(s))
        size = max(size, abs(r), abs(c.qfrc_constraint[ci]))
    return worst / size


@kernel
def converge_tree(mp, dp, c):
    """Solve the tree dofs' equations under constraints for ``a_C`` (``c.work[3]``, starting from
    its value), ``a_G`` fixed at the command: ``Mt_CC a_C + Mt_CG a_G = r_C + qfrc_constraint_C``.

    MuJoCo's soft-constraint force is the gradient of a convex function of the acceleration, so
    these equations are the optimality conditions of a strictly convex problem in ``a_C``: Newton
    steps with a finite-difference Jacobian (``nc + 1`` calls of ``mj_invConstraint``, no forward
    solve) and step halving converge where the plain substitution oscillates (stiff contacts and
    limits on the tree dofs). At most :data:`NEWTON_STEPS`; leaves ``qfrc_constraint`` at the final
    ``a``. Returns the final relative residual."""
    nc = c.tree.shape[0]
    a = c.work[3]
    g = np.empty(nc)
    g_try = np.empty(nc)
    J = np.empty((nc, nc))
    start = np.empty(nc)
    score = _tree_residual(mp, dp, c, g)
    for _ in range(NEWTON_STEPS):
        if score <= NEWTON_TOL:
            break
        for j in range(nc):
            start[j] = a[c.tree[j]]
        for j in range(nc):
            step = 1e-6 * (1.0 + abs(start[j]))  # finite-difference step, rad/s²
            a[c.tree[j]] = start[j] + step
            _tree_residual(mp, dp, c, g_try)
            for i in range(nc):
                J[i, j] = (g_try[i] - g[i]) / step
            a[c.tree[j]] = start[j]
        delta = solve_small(J, -g)
        if delta is None:
            break
        improved = False
        scale = 1.0
        for _halving in range(6):
            for j in range(nc):
                a[c.tree[j]] = start[j] + scale * delta[j]
            trial = _tree_residual(mp, dp, c, g_try)
            if trial < score:
                score = trial
                copy_into(g, g_try)
                improved = True
                break
            scale *= 0.5
        if not improved:
            for j in range(nc):
                a[c.tree[j]] = start[j]
            score = _tree_residual(mp, dp, c, g)
            break
    return score
