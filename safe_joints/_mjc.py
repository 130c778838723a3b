"""Compiled inverse dynamics for the physics substeps (private).

MuJoCo's C functions are called through ctypes (:mod:`safe_joints._mjlib`) from numba-compiled
code, so that a whole env step runs without returning to Python. :func:`substep_controls` is the
one implementation of "controls that realise the commanded acceleration"; the Python hook path
(:meth:`AccelerationController.apply`), the compiled substep loop and the compiled RK4 stages
(:mod:`safe_joints._stages`) all call it. :func:`project_native` is the native-action setup. Its arrays are a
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
    mj_checkPos,
    mj_checkVel,
    mj_fullM,
    mj_fwdAcceleration,
    mj_fwdActuation,
    mj_fwdConstraint,
    mj_fwdPosition,
    mj_fwdVelocity,
    mj_invConstraint,
    mj_mulM,
    mj_solveM,
)
from ._step_kernels import native_accel, project_action

__all__ = ["NATIVE_SINGULAR", "OFFSETS", "forward_is_current", "island_of", "project_native", "substep_controls"]

NATIVE_SINGULAR = 1 << 30  # status of project_native: the controlled joints' inertia is singular


@njit(**_JIT)
def _write_controls(c, constrained):
    """``ctrl[acts] = clip((force + h d a + bias - passive [- qfrc_constraint]) / gain)``; whether any clipped."""
    saturated = False
    for i in range(c.dofs.shape[0]):
        dof = c.dofs[i]
        tau = c.force[dof] + c.damped[i] + c.bias[dof] - c.passive[dof]
        if constrained:
            tau -= c.qfrc_constraint[dof]
        u = tau * c.inv_gain[i]
        if u < c.ctrl_low[i]:
            u = c.ctrl_low[i]
            saturated = True
        elif u > c.ctrl_high[i]:
            u = c.ctrl_high[i]
            saturated = True
        c.ctrl[c.acts[i]] = u
    return saturated


@njit(**_JIT)
def substep_controls(mp, dp, c, island):
    """Write the controls that give the selected dofs the acceleration ``c.accel[c.dofs]`` into ``c.ctrl``.

    ``mp``/``dp``: addresses of mjModel/mjData after the position and velocity stages; ``c``: a
    :class:`~safe_joints._arrays.ControlArrays`; ``island``: ``(nv,)`` int32 constraint island of
    every dof (-1: none). ``c.damping`` is the damping ``h d`` the integrator treats implicitly and
    ``c.damped = h d a``, on the selected dofs. The integrator realises ``a`` when
    ``tau = M a + h d a + bias - passive - qfrc_constraint``. Without a constraint on the selected
    dofs (their ``island`` is -1) ``qfrc_constraint = 0``. Otherwise it is the constraint force
    MuJoCo's soft constraints produce at the continuous-time acceleration ``a + M^-1 h d a``
    (``mj_invConstraint``); the other dofs keep their last acceleration in that query, and when a
    constraint couples them to the selected dofs (same island, e.g. an arm pushing an object) one
    forward solve with the controls found refines them first. Controls are clipped to
    ``[ctrl_low, ctrl_high]``. When they clip under a constraint (an impact the actuators cannot
    cancel), :func:`safe_joints._impact.keep_accelerations_in_bounds` searches the controls whose
    accelerations leave ``c.bounds`` least, starting from the clipped compensating and the plain
    free-space controls. The controls are added to ``c.ctrl_sum``; returns whether any clipped.
    """
    dofs, acts = c.dofs, c.acts
    n = dofs.shape[0]
    constrained = False
    coupled = False
    for i in range(n):
        isl = island[dofs[i]]
        if isl >= 0:
            constrained = True
            for o in c.others:
                if island[o] == isl:
                    coupled = True
    mj_mulM(mp, dp, c.force.ctypes.data, c.accel.ctypes.data)
    saturated = _write_controls(c, False)
    if constrained:
        work = c.work
        for r in range(2 if coupled else 1):
            if r == 1:  # coupled: a forward solve with the controls found gives the other dofs' accelerations
                mj_fwdActuation(mp, dp)
                mj_fwdAcceleration(mp, dp)
                mj_fwdConstraint(mp, dp)
            # the continuous-time acceleration the constraint solver sees: a + M^-1 (h d a)
            work[0, :] = 0.0
            for i in range(n):
                work[0, dofs[i]] = c.damped[i]
            mj_solveM(mp, dp, work[1].ctypes.data, work[0].ctypes.data, 1)
            for i in range(n):
                c.qacc[dofs[i]] = c.accel[dofs[i]] + work[1, dofs[i]]
            mj_invConstraint(mp, dp)
            saturated = _write_controls(c, True)
        if saturated:  # an impact the actuators cannot cancel: keep the accelerations inside the bounds
            compensating = np.empty(n)
            for i in range(n):
                compensating[i] = c.ctrl[acts[i]]
            _write_controls(c, False)
            free = np.empty(n)
            for i in range(n):
                free[i] = c.ctrl[acts[i]]
            keep_accelerations_in_bounds(mp, dp, c, compensating, free)
    for i in range(n):
        c.ctrl_sum[i] += c.ctrl[acts[i]]
    return saturated


@njit(**_JIT)
def island_of(dp, offsets, no_island):
    """The ``(nv,)`` int32 ``dof_island`` array of ``mjData`` at ``dp``, or ``no_island`` when there is
    no island this substep. ``offsets``: :data:`OFFSETS` (where mjData keeps ``nisland`` and the
    ``dof_island`` pointer)."""
    if _load_i32(dp + offsets[1]) > 0:
        return carray(_int32_pointer(dp + offsets[2]), no_island.shape)
    return no_island


@njit(**_JIT)
def project_native(mp, dp, ctrl, s, c, gain, ddq_max, mass, unit, accel, snapshot):
    """Native-action step setup in one call: the accelerations the controls ``ctrl`` (``(nu,)``) would
    give now (:func:`~safe_joints._step_kernels.native_accel`, fractions of ``ddq_max`` into
    ``unit``), projected by :func:`~safe_joints._step_kernels.project_action` into ``accel``.

    The mass matrix, bias and passive forces of the current state come from ``mj_fwdPosition`` and
    ``mj_fwdVelocity`` (after ``mj_checkPos``/``mj_checkVel``, as in ``mj_step1``), not ``mj_step1``
    itself, which would also call a user's ``mjcb_control`` once more than the step does. The state
    is recorded in the :class:`~safe_joints._arrays.ForwardSnapshot` ``snapshot`` (when usable) so
    that the step's first Euler/implicitfast substep can skip those stages. ``mass``: ``(nv, nv)``
    scratch. Returns project_action's ``(intervention, recovering, status)``, status
    :data:`NATIVE_SINGULAR` when the controlled joints' inertia is singular."""
    mj_checkPos(mp, dp)
    mj_checkVel(mp, dp)
    mj_fwdPosition(mp, dp)
    mj_fwdVelocity(mp, dp)
    if snapshot.usable:
        snapshot.qpos[:] = c.qpos
        snapshot.qvel[:] = c.qvel
        snapshot.mocap_pos[:] = snapshot.data_mocap_pos
        snapshot.mocap_quat[:] = snapshot.data_mocap_quat
        snapshot.fresh[0] = 1
    mj_fullM(mp, dp, mass.ctypes.data)
    if not native_accel(mass, c, gain, ctrl, ddq_max, unit):
        return 0.0, False, NATIVE_SINGULAR
    return project_action(unit, s, c, accel)


@njit(**_JIT)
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
