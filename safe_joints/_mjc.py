"""Compiled inverse dynamics for the physics substeps (private).

MuJoCo's C functions are called through ctypes (:mod:`safe_joints._mjlib`) from numba-compiled
code, so that a whole env step of ``frame_skip`` substeps (``mj_step1`` → controls → ``mj_step2``)
runs without returning to Python. :func:`substep_controls` is the one implementation of "controls
that realise the commanded acceleration"; the Python hook path
(:meth:`AccelerationController.apply`), the compiled loop (:func:`controlled_substeps`) and the
compiled RK4 stages (:mod:`safe_joints._rk4`) all call it. Its arrays are a
:class:`~safe_joints._arrays.ControlArrays`.
"""

from __future__ import annotations

import numpy as np
from numba import carray, njit

from ._impact import keep_accelerations_in_bounds
from ._mjlib import (
    _JIT,
    OFFSETS,
    _int32_pointer,
    _load_i32,
    mj_fwdAcceleration,
    mj_fwdActuation,
    mj_fwdConstraint,
    mj_invConstraint,
    mj_mulM,
    mj_step1,
    mj_step2,
)
from ._step_kernels import solve_small
from ._trees import (
    _tree_block,
    continuous_qacc,
    controlled_torque,
    converge_tree,
    fill_mass,
    tree_accel,
)
from .actuators import control_for_torque, force_is_clamped, joint_torque

_INLINE = dict(_JIT, inline="always")

__all__ = ["OFFSETS", "controlled_substeps", "island_of", "native_accel", "substep_controls"]


@njit(**_INLINE)
def _write_controls(mp, dp, c, constrained):
    """``ctrl[acts]`` = the controls whose joint torque is :func:`~safe_joints._trees.controlled_torque`
    for ``a = c.work[3]`` (through :func:`~safe_joints.actuators.control_for_torque`, so servos get
    the target that gives that torque at the current state); whether any saturated."""
    n = c.dofs.shape[0]
    tau = c.work[1]  # scratch (no allocation in the per-substep path)
    controlled_torque(mp, dp, c, constrained, tau)
    am = c.actuators
    saturated = False
    for i in range(n):
        dof = c.dofs[i]
        u, clipped = control_for_torque(am, i, tau[i], c.qpos[c.qadr[i]], c.qvel[dof], c.qfrc_gravcomp[dof])
        c.ctrl[c.acts[i]] = u
        saturated |= clipped
    return saturated


@njit(**_JIT)
def _forward_without_applied(mp, dp, c):
    """A forward solve (actuation, smooth dynamics, constraints) of the current controls with
    ``qfrc_applied`` (the disturbance channel) left out, restored afterwards."""
    work = c.work
    work[2, :] = c.qfrc_applied
    c.qfrc_applied[:] = 0.0
    mj_fwdActuation(mp, dp)
    mj_fwdAcceleration(mp, dp)
    mj_fwdConstraint(mp, dp)
    c.qfrc_applied[:] = work[2, :]


@njit(**_INLINE)
def _in_island(island, dofs, isl):
    for d in dofs:
        if island[d] == isl:
            return True
    return False


@njit(**_JIT)
def _free_controls(mp, dp, c):
    """:func:`substep_controls` without tree dofs and constraints: ``tau = (M + diag(implicit)) a +
    bias - passive`` on G, inverted per actuator. It calls no compiled function with ``c`` (numba
    then takes a reference to every array of ``c`` on entry, ~0.5 µs: more than this whole path)."""
    mj_mulM(mp, dp, c.force.ctypes.data, c.accel.ctypes.data)
    am = c.actuators
    saturated = False
    for i in range(c.dofs.shape[0]):
        g = c.dofs[i]
        tau = c.force[g] + c.implicit[g] * c.accel[g] + c.bias[g] - c.passive[g]
        u, clipped = control_for_torque(am, i, tau, c.qpos[c.qadr[i]], c.qvel[g], c.qfrc_gravcomp[g])
        c.ctrl[c.acts[i]] = u
        c.ctrl_sum[i] += u
        saturated |= clipped
    return saturated


@njit(**_INLINE)
def substep_controls(mp, dp, c, island):
    """Write the controls that give the controlled dofs G the acceleration ``c.accel[G]`` into ``c.ctrl``
    (see :func:`_controls`); the common case, no tree dofs and no constraint on G, takes
    :func:`_free_controls`. Returns whether any control saturated."""
    if c.tree.shape[0] == 0:
        free = True
        for g in c.dofs:
            if island[g] >= 0:
                free = False
        if free:
            return _free_controls(mp, dp, c)
    return _controls(mp, dp, c, island)


@njit(**_JIT)
def _controls(mp, dp, c, island):
    """Write the controls that give the controlled dofs G the acceleration ``c.accel[G]`` into ``c.ctrl``.

    ``mp``/``dp``: addresses of mjModel/mjData after the position and velocity stages; ``c``: a
    :class:`~safe_joints._arrays.ControlArrays`; ``island``: ``(nv,)`` int32 constraint island of
    every dof (-1: none). Free space: the uncontrolled dofs C of the controlled trees move by their
    own forces (:func:`~safe_joints._trees.tree_accel`) and the controlled actuators produce
    ``tau_G = (Mt a)_G + bias_G - passive_G`` (``Mt = M + diag(c.implicit)``), inverted per
    actuator at the current state. When G or C is in a constraint island (contact, joint limit, dof
    friction, equality), ``tau_G`` also cancels the constraint force MuJoCo's soft constraints
    produce at the continuous-time acceleration ``M^-1 Mt a`` (``mj_invConstraint``). That force
    depends on the accelerations of C, which solve their own equations with it
    (:func:`~safe_joints._trees.converge_tree`, Newton steps on ``mj_invConstraint``), and of other
    trees in the island (an arm pushing an object), which keep their last acceleration; when such a
    tree is coupled, one forward solve with the controls found refines its acceleration and the
    controls are recomputed. When the controls saturate under a constraint (an
    impact the actuators cannot cancel), :func:`safe_joints._impact.keep_accelerations_in_bounds`
    searches the controls whose accelerations leave ``c.bounds`` least, starting from the clipped
    compensating and the plain free-space controls. The controls are added to ``c.ctrl_sum``;
    returns whether any saturated.
    """
    dofs, acts = c.dofs, c.acts
    n, nc = dofs.shape[0], c.tree.shape[0]
    constrained = False
    coupled = False
    for i in range(n + nc):
        isl = island[dofs[i]] if i < n else island[c.tree[i - n]]
        if isl >= 0:
            constrained = True
            if _in_island(island, c.others, isl):
                coupled = True
    if nc > 0 or constrained:
        fill_mass(mp, dp, c)
    if nc > 0:
        mj_fwdActuation(mp, dp)  # the pass-through actuators' forces on C (the controlled ones act on G only)
    if nc > 0 or constrained:
        tree_accel(c, False)
    saturated = _write_controls(mp, dp, c, False)
    if constrained:
        for r in range(2 if coupled else 1):
            if r == 1:  # coupled: a forward solve with the controls found gives the other trees' accelerations
                _forward_without_applied(mp, dp, c)
            if nc > 0:
                converge_tree(mp, dp, c)
            continuous_qacc(mp, dp, c)
            mj_invConstraint(mp, dp)
            saturated = _write_controls(mp, dp, c, True)
        if saturated:  # an impact the actuators cannot cancel: keep the accelerations inside the bounds
            compensating = np.empty(n)
            for i in range(n):
                compensating[i] = c.ctrl[acts[i]]
            tree_accel(c, False)
            _write_controls(mp, dp, c, False)
            free = np.empty(n)
            for i in range(n):
                free[i] = c.ctrl[acts[i]]
            keep_accelerations_in_bounds(mp, dp, c, compensating, free)
    for i in range(n):
        c.ctrl_sum[i] += c.ctrl[acts[i]]
    return saturated


@njit(**_JIT)
def native_accel(mp, dp, c, ctrl, ddq_max, out):
    """Accelerations, as fractions of ``ddq_max``, that the controls ``ctrl`` (``(nu,)``, already in
    ``data.ctrl``) give the controlled dofs this substep in free space: the actuators' joint
    torques through :func:`~safe_joints.actuators.joint_torque` at the current state, the trees'
    other forces, and ``Mt_TT a_T = f_T`` with the implicit term MuJoCo uses for these controls
    (a servo clamped by ``forcerange`` loses its ``kv`` share). ``out``: ``(n,)``. Needs the
    position and velocity stages of the substep. Returns False when ``Mt_TT`` is singular."""
    fill_mass(mp, dp, c)
    mj_fwdActuation(mp, dp)
    n = c.dofs.shape[0]
    T, S = _tree_block(c)
    f = np.empty(T.shape[0])
    for i in range(T.shape[0]):
        d = T[i]
        f[i] = c.passive[d] - c.bias[d]
        if i >= n:
            f[i] += c.qfrc_actuator[d]
    am = c.actuators
    for i in range(n):
        d = c.dofs[i]
        q, dq = c.qpos[c.qadr[i]], c.qvel[d]
        f[i] += joint_torque(am, i, ctrl[c.acts[i]], q, dq, c.qfrc_gravcomp[d])
        if force_is_clamped(am, i, ctrl[c.acts[i]], q, dq):
            S[i, i] -= am.implicit_kv[i]
    a = solve_small(S, f)
    if a is None:
        return False
    for i in range(n):
        out[i] = a[i] / ddq_max[i]
    return True


@njit(**_JIT)
def island_of(dp, offsets, no_island):
    """The ``(nv,)`` int32 ``dof_island`` array of ``mjData`` at ``dp``, or ``no_island`` when there is
    no island this substep. ``offsets``: :data:`OFFSETS` (where mjData keeps ``nisland`` and the
    ``dof_island`` pointer)."""
    if _load_i32(dp + offsets[1]) > 0:
        return carray(_int32_pointer(dp + offsets[2]), no_island.shape)
    return no_island


@njit(**_JIT)
def controlled_substeps(mp, dp, n_frames, c, offsets, q_log, dq_log, step_ctrl):
    """Run ``n_frames`` Euler/implicitfast substeps with :func:`substep_controls` inside each.

    Logs the selected joints' positions and velocities after every substep into ``q_log`` and
    ``dq_log`` (``(n_frames, n)``), writes the mean control of the step into
    ``step_ctrl[acts]`` (unless ``step_ctrl`` is empty); returns whether any control saturated.
    ``offsets``: :data:`OFFSETS`.
    """
    n = c.dofs.shape[0]
    no_island = np.full(c.qacc.shape[0], -1, dtype=np.int32)
    saturated = False
    for k in range(n_frames):
        mj_step1(mp, dp)
        if substep_controls(mp, dp, c, island_of(dp, offsets, no_island)):
            saturated = True
        mj_step2(mp, dp)
        for i in range(n):
            q_log[k, i] = c.qpos[c.qadr[i]]
            dq_log[k, i] = c.qvel[c.dofs[i]]
    if step_ctrl.shape[0] > 0:
        for i in range(n):
            step_ctrl[c.acts[i]] = c.ctrl_sum[i] / n_frames
    return saturated
