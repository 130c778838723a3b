"""Compiled inverse dynamics for the physics substeps (private).

MuJoCo's C functions are called by symbol (:mod:`safe_joints.engine.mjlib`) from numba-compiled
code, so that a whole env step runs without returning to Python. :func:`substep_controls` is the
one implementation of "controls that realise the commanded acceleration"; the Python hook path
(:meth:`AccelerationController.apply`), the compiled substep loop and the compiled RK4 stages
(:mod:`safe_joints.engine.stages`) all call it. :func:`project_native` is the native-action setup. Its arrays are a
:class:`~safe_joints.engine.arrays.ControlArrays`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import carray

from ..core.jit import kernel
from ..core.linalg import copy_into, solve_in_place
from ..core.status import ACTION_NOT_FINITE, DQ_NOT_FINITE, NATIVE_SINGULAR, Q_NOT_FINITE
from ..core.step_kernels import project_action
from .actuators import control_for_torque, joint_torque
from .bad_state import MAX_VALUE
from .impact_controls import forward_without_applied, implicit_block, keep_accelerations_in_bounds, restart_tree
from .implicit import fill_velocity_terms, kv_dropped
from .mjlib import (
    OFFSETS,
    _int32_pointer,
    _load_i32,
    mj_checkPos,
    mj_checkVel,
    mj_fwdActuation,
    mj_fwdPosition,
    mj_fwdVelocity,
    mj_invConstraint,
    mj_mulM,
)
from .trees import (
    NEWTON_TOL,
    continuous_qacc,
    controlled_torque,
    converge_tree,
    fill_mass,
    tree_accel,
)

__all__ = ["OFFSETS", "forward_is_current", "island_of", "native_accel", "project_native",
           "substep_controls"]



# Called, not inlined: _controls (the constrained path) uses it three times, and numba's inlining retypes
# the body at each use (seconds of compilation per process); a call passing `c` costs ~0.2 µs, next to
# that path's constraint solves.
@kernel
def _write_controls(mp, dp, c, constrained):
    """``ctrl[acts]`` = the controls whose joint torque is :func:`~safe_joints.engine.trees.controlled_torque`
    for ``a = c.work[3]`` (through :func:`~safe_joints.engine.actuators.control_for_torque`, so servos get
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


@kernel(inline="always")
def _in_island(island, dofs, isl):
    for d in dofs:
        if island[d] == isl:
            return True
    return False


@kernel(inline="always")
def _free_controls(mp, dp, c):
    """:func:`substep_controls` without tree dofs and constraints: ``tau = (M + diag(implicit)) a +
    bias - passive`` on G, inverted per actuator. Inlined, and it calls no compiled function with
    ``c``: a call passing ``c`` costs more than this whole path (0.2 µs a stage on Reacher-v5)."""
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


@kernel(inline="always")
def substep_controls(mp, dp, c, island):
    """Write the controls that give the controlled dofs G the acceleration ``c.accel[G]`` into ``c.ctrl``
    (see :func:`_controls`); the common case, no tree dofs, no constraint on G and an implicit term
    that is the diagonal alone, takes :func:`_free_controls`. Returns whether any control saturated."""
    if c.tree.shape[0] == 0 and c.velocity.deriv.shape[0] == 0:
        free = True
        for g in c.dofs:
            if island[g] >= 0:
                free = False
        if free:
            return _free_controls(mp, dp, c)
    return _controls(mp, dp, c, island)


@kernel
def _controls(mp, dp, c, island):
    """Write the controls that give the controlled dofs G the acceleration ``c.accel[G]`` into ``c.ctrl``.

    ``mp``/``dp``: addresses of mjModel/mjData after the position and velocity stages; ``c``: a
    :class:`~safe_joints.engine.arrays.ControlArrays`; ``island``: ``(nv,)`` int32 constraint island of
    every dof (-1: none). Free space: the uncontrolled dofs C of the controlled trees move by their
    own forces (:func:`~safe_joints.engine.trees.tree_accel`) and the controlled actuators produce
    ``tau_G = (Mt a)_G + bias_G - passive_G`` (``Mt = M + diag(c.implicit) + deriv``, ``deriv`` the
    state-dependent rest of the integrator's implicit term, evaluated first where the model has one:
    :func:`~safe_joints.engine.implicit.fill_velocity_terms`), inverted per actuator at the current
    state. When G or C is in a constraint island (contact, joint limit, dof friction, equality),
    ``tau_G`` also cancels the constraint force MuJoCo's soft constraints produce at the
    continuous-time acceleration ``M^-1 Mt a`` (``mj_invConstraint``). That force depends on the
    accelerations of C, which solve their own equations with it
    (:func:`~safe_joints.engine.trees.converge_tree`, Newton steps on ``mj_invConstraint``), and of
    other trees in the island (an arm pushing an object), which keep their last acceleration; when
    such a tree is coupled, one forward solve with the controls found refines its acceleration and
    the controls are recomputed; so, too, when the Newton steps on C stall (a dof friction's kink
    against stiff equality constraints: a gripper's linkage), restarting them from the forward
    solve's ``a_C`` (:func:`~safe_joints.engine.impact_controls.restart_tree`). When the controls
    saturate under a constraint (an impact the actuators cannot cancel),
    :func:`safe_joints.engine.impact_controls.keep_accelerations_in_bounds` searches the controls
    whose accelerations leave ``c.bounds`` least, starting from the clipped compensating and the
    plain free-space controls. The controls are added to ``c.ctrl_sum``; returns whether any
    saturated.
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
    velocity = c.velocity.deriv.shape[0] > 0
    if nc > 0 or constrained:
        fill_mass(mp, dp, c)
    if nc > 0 or velocity:
        mj_fwdActuation(mp, dp)  # the pass-through actuators' forces on C (the controlled ones act on G only)
    if velocity:
        fill_velocity_terms(mp, dp, c)
    if nc > 0 or constrained:
        tree_accel(c, False)
    saturated = _write_controls(mp, dp, c, False)
    if constrained:
        rounds, restart = 2 if coupled else 1, False
        r = 0
        while r < rounds:
            if r == 1:  # a forward solve with the controls found gives the other trees' accelerations
                forward_without_applied(mp, dp, c)
                if restart:
                    restart_tree(mp, dp, c)
            if nc > 0 and converge_tree(mp, dp, c) > NEWTON_TOL and r == 0:
                rounds, restart = 2, True  # (Newton stalled at a kink: again from the forward solve's a_C)
            continuous_qacc(mp, dp, c)
            mj_invConstraint(mp, dp)
            saturated = _write_controls(mp, dp, c, True)
            r += 1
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


@kernel(inline="always")
def native_accel(mp, dp, c, ctrl, ddq_max, out):
    """Accelerations, as fractions of ``ddq_max``, that the controls ``ctrl`` (``(nu,)``, already in
    ``data.ctrl``) give the controlled dofs this substep in free space: the actuators' joint
    torques through :func:`~safe_joints.engine.actuators.joint_torque` at the current state, the trees'
    other forces, and ``Mt_TT a_T = f_T`` with the implicit term MuJoCo uses for these controls
    (a servo clamped by ``forcerange`` or its joint's ``actuatorfrcrange`` loses its ``kv`` share,
    :func:`~safe_joints.engine.implicit.kv_dropped`). ``out``: ``(n,)``. Needs the
    position and velocity stages of the substep, and ``ctrl`` in ``data.ctrl``. Returns False when
    ``Mt_TT`` is singular."""
    fill_mass(mp, dp, c)
    n = c.dofs.shape[0]
    coupled = c.velocity.deriv.shape[0] > 0
    if c.tree.shape[0] > 0 or coupled:
        mj_fwdActuation(mp, dp)  # the pass-through actuators' forces on C (G's torques come from joint_torque)
    if coupled:
        fill_velocity_terms(mp, dp, c)
    implicit_block(c)
    T, S, f = c.block_dofs, c.block, c.block_rhs  # scratch: no allocation per step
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
        if kv_dropped(am, c.velocity, i, ctrl[c.acts[i]], q, dq, c.qfrc_gravcomp[d]):
            S[i, i] -= am.implicit_kv[i]
    if not solve_in_place(S, f):
        return False
    for i in range(n):
        out[i] = f[i] / ddq_max[i]
    return True


@kernel
def island_of(dp, offsets, no_island):
    """The ``(nv,)`` int32 ``dof_island`` array of ``mjData`` at ``dp``, or ``no_island`` when there is
    no island this substep. ``offsets``: :data:`OFFSETS` (where mjData keeps ``nisland`` and the
    ``dof_island`` pointer)."""
    if _load_i32(dp + offsets[1]) > 0:
        return carray(_int32_pointer(dp + offsets[2]), no_island.shape)
    return no_island


@kernel(inline="always")
def project_native(mp, dp, ctrl, s, c, ddq_max, unit, accel, snapshot):
    """Native-action step setup in one call: the accelerations the controls ``ctrl`` (``(nu,)``) would
    give now (:func:`native_accel`, fractions of ``ddq_max`` into ``unit``), projected by
    :func:`~safe_joints.core.step_kernels.project_action` into ``accel``.

    The mass matrix, bias and passive forces of the current state come from ``mj_fwdPosition`` and
    ``mj_fwdVelocity`` (after ``mj_checkPos``/``mj_checkVel``, as in ``mj_step1``), not ``mj_step1``
    itself, which would also call a user's ``mjcb_control`` once more than the step does. ``ctrl``
    is written into ``data.ctrl`` (``c.ctrl``) first: the pass-through actuators' forces on the
    controlled trees come from it. The state is recorded in the
    :class:`~safe_joints.engine.arrays.ForwardSnapshot` ``snapshot`` (when usable) so that the step's first
    Euler/implicitfast substep can skip those stages. Returns project_action's
    ``(intervention, recovering, status)``, status ``ACTION_NOT_FINITE | i`` when ``ctrl[i]`` is not finite
    (checked first: nothing is computed or written then), ``Q_NOT_FINITE | i`` / ``DQ_NOT_FINITE | i`` when
    ``qpos[i]`` / ``qvel[i]`` is bad (next), ``NATIVE_SINGULAR`` when the controlled joints' inertia is singular."""
    for i in range(ctrl.shape[0]):
        if not math.isfinite(ctrl[i]):
            return 0.0, False, ACTION_NOT_FINITE | i
    # MuJoCo quirk: mj_checkPos/mj_checkVel reset mjData to qpos0 on a NaN, inf or |x| > mjMAXVAL entry, silently
    # but for a printed warning (safe_joints.engine.bad_state): refuse such a state before they see it
    for i in range(c.qpos.shape[0]):
        if not abs(c.qpos[i]) <= MAX_VALUE:
            return 0.0, False, Q_NOT_FINITE | i
    for i in range(c.qvel.shape[0]):
        if not abs(c.qvel[i]) <= MAX_VALUE:
            return 0.0, False, DQ_NOT_FINITE | i
    mj_checkPos(mp, dp)
    mj_checkVel(mp, dp)
    mj_fwdPosition(mp, dp)
    mj_fwdVelocity(mp, dp)
    if snapshot.usable:
        copy_into(snapshot.qpos, c.qpos)
        copy_into(snapshot.qvel, c.qvel)
        for b in range(snapshot.mocap_pos.shape[0]):
            copy_into(snapshot.mocap_pos[b], snapshot.data_mocap_pos[b])
            copy_into(snapshot.mocap_quat[b], snapshot.data_mocap_quat[b])
        snapshot.fresh[0] = 1
    copy_into(c.ctrl, ctrl)
    if not native_accel(mp, dp, c, ctrl, ddq_max, unit):
        return 0.0, False, NATIVE_SINGULAR
    return project_action(unit, s, c, accel)


@kernel(inline="always")  # inlined: a call would pass all of `c` (~0.2 µs per step, though it mostly returns at once)
def forward_is_current(snapshot, c):
    """Whether ``snapshot`` is fresh and the state (``c.qpos``, ``c.qvel``, mocap) still equals it."""
    if snapshot.fresh[0] == 0:
        return False
    for i in range(c.qpos.shape[0]):
        if c.qpos[i] != snapshot.qpos[i]:
            return False
    for i in range(c.qvel.shape[0]):
        if c.qvel[i] != snapshot.qvel[i]:
            return False
    for b in range(snapshot.mocap_pos.shape[0]):
        for j in range(3):
            if snapshot.data_mocap_pos[b, j] != snapshot.mocap_pos[b, j]:
                return False
        for j in range(4):
            if snapshot.data_mocap_quat[b, j] != snapshot.mocap_quat[b, j]:
                return False
    return True
