"""Compiled substep work (private): the stage work, its context for MuJoCo's callback, the substep loop.

Two kinds of work run inside a physics substep (see :class:`~safe_joints.engine.substeps.SubstepHook`):

* *stage* work, at every stage (once under Euler/implicitfast, four times under RK4): an
  :class:`~safe_joints.engine.arrays.AccelForce` (a disturbance realised as a force) and the controller's
  :func:`~safe_joints.engine.inverse_dynamics.substep_controls`, in that order (:func:`stage_work`);
* *substep* work, once per substep: drawing a disturbance (a compiled ``sample`` kernel the hook
  provides, reading numbers it drew in Python before the step), logging joint states.

:func:`run_substeps` runs all ``frame_skip`` substeps of an env step without returning to Python.
Under Euler/implicitfast it calls ``mj_step1`` → stage work → ``mj_step2``. Under RK4 the stages
happen inside ``mj_step``, where only MuJoCo's control callback can reach them: the process-wide
dispatcher (:mod:`safe_joints.engine.dispatch`) finds the env's *context* (an int64 array of addresses
and sizes, layout below) and calls the compiled stage callback it names (:func:`fill_context`),
which rebuilds the typed arrays from it (:mod:`safe_joints.engine.flat`) and does the same work as
:func:`stage_work`: the force term (when set), then :func:`~safe_joints.engine.inverse_dynamics.substep_controls`.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
from numba import carray, types

from ..core.jit import c_callback, is_cached, kernel
from ..core.kernel_identity import identity
from ..core.linalg import copy_into
from ..core.status import NOT_COUNTED
from ..core.step_kernels import count_violations
from . import flat as _flat
from . import inverse_dynamics as _mjc
from .arrays import AccelForce, ControlArrays, CountLimits, ForwardSnapshot, StateLog
from .context import (
    APPLIES,
    CONTEXT_SIZE,
    CONTROLS,
    CONTROLS_AT,
    FLAGS,
    FORCE,
    NO_ISLAND,
    NV,
    OFFSETS,
    QFRC_APPLIED,
    SATURATED,
    STAGE_FUNCTION,
    STAGES,
    W_ACCEL,
    W_ADDED,
    W_DAMPING,
    W_FORCE,
)
from .mjlib import (
    call_control,
    control_callback,
    load_f64,
    mj_mulM,
    mj_rnePostConstraint,
    mj_sensorPos,
    mj_sensorVel,
    mj_step,
    mj_step1,
    mj_step2,
)
from .mjlib import f64_pointer as _f64
from .mjlib import i32_pointer as _i32
from .mjlib import i64_pointer as _i64

__all__ = ["LoopPlan", "fill_context", "no_draws", "run_substeps", "stage_work", "substeps_with"]

class LoopPlan(NamedTuple):
    """Everything :func:`run_substeps` does in one env step (arrays of a model with ``nv`` dofs, ``nu``
    actuators, ``n`` controlled joints)."""

    controls: ControlArrays  # the controller's arrays
    q_log: np.ndarray  # (K, n) controlled joints' positions after each substep
    dq_log: np.ndarray  # (K, n) and velocities
    step_ctrl: np.ndarray  # (nu,) the step's controls, copied into data.ctrl first; receives the step's mean
    #                        control on the controlled actuators at the end. Or (0,): data.ctrl is set by the caller
    force: AccelForce  # the disturbance force (unused unless has_force)
    damping: np.ndarray  # (nv,) h d the integrator treats implicitly (0 under RK4)
    has_force: bool
    draws: Any  # the argument of the sample kernel (the hook's NamedTuple), or a placeholder
    has_draws: bool
    log: StateLog  # another hook's state log (zero joints when none)
    no_island: np.ndarray  # (nv,) int32, all -1
    offsets: np.ndarray  # (4,) intp, safe_joints.engine.mjlib.OFFSETS
    rk4: bool  # True: mj_step with the stage work done by the dispatcher from the context
    stages: int  # dispatcher calls per RK4 mj_step: 4, or 0 when actuation is disabled (MuJoCo skips the callback)
    snapshot: ForwardSnapshot  # Euler/implicitfast: skip the first mj_step1's position/velocity stages when current
    count: CountLimits  # the controlled joints' logged states are counted against these (zero joints: not counted)


@kernel
def replace_accel_force(mp, dp, f, damping, qfrc_applied):
    """``qfrc_applied += g - f.added; f.added = g`` for ``g = M(q) f.accel + damping * f.accel``."""
    mj_mulM(mp, dp, f.force.ctypes.data, f.accel.ctypes.data)
    for i in range(f.force.shape[0]):
        f.force[i] += damping[i] * f.accel[i]
        qfrc_applied[i] += f.force[i] - f.added[i]
        f.added[i] = f.force[i]


@kernel(inline="always")  # inlined: a call from run_substeps passes all of `controls` (~0.06 µs a substep)
def stage_work(mp, dp, force, damping, has_force, controls, has_controls, island):
    """One stage: the force term, then the controls; returns whether a control saturated."""
    if has_force:
        replace_accel_force(mp, dp, force, damping, controls.qfrc_applied)
    if has_controls:
        return _mjc.substep_controls(mp, dp, controls, island)
    return False


def _stage(mp, dp, at):
    """The stage callback's body: ``build``, a global here, is bound per layout by :func:`_compile_stage`."""
    ctx = carray(_i64(at), (CONTEXT_SIZE,))
    flags, nv = ctx[FLAGS], ctx[NV]
    if flags & FORCE:
        force = AccelForce(carray(_f64(ctx[W_ACCEL]), (nv,)), carray(_f64(ctx[W_FORCE]), (nv,)),
                           carray(_f64(ctx[W_ADDED]), (nv,)))
        replace_accel_force(mp, dp, force, carray(_f64(ctx[W_DAMPING]), (nv,)),
                            carray(_f64(ctx[QFRC_APPLIED]), (nv,)))
    if flags & CONTROLS:
        offsets = carray(_i64(ctx[OFFSETS]), (4,))
        island = _mjc.island_of(dp, offsets, carray(_i32(ctx[NO_ISLAND]), (nv,)))
        if _mjc.substep_controls(mp, dp, build(ctx[CONTROLS_AT:]), island):  # noqa: F821 - bound per layout
            ctx[SATURATED] += 1
        ctx[APPLIES] += 1


def _compile_stage(shape: tuple) -> Any:
    """The compiled stage callback ``void(mp, dp, ctx_address)`` for ControlArrays of layout ``shape``
    (rebuilt from the context's flat copy, :mod:`safe_joints.engine.flat`): :func:`_stage`'s code with
    ``build`` bound to the layout's builder, named after the layout (its on-disk cache entry)."""
    build = _flat.builder(shape)
    stage, cached = _flat.rebound(_stage, "stage", _flat.digest(shape) if is_cached(build) else None, build=build)
    return c_callback(types.void(types.int64, types.int64, types.int64), cached=cached)(stage)


_STAGES_BY_LAYOUT: dict[tuple, Any] = {}


def fill_context(ctx: np.ndarray, arrays: ControlArrays | None, force: AccelForce | None, damping: np.ndarray,
                 qfrc_applied: np.ndarray, no_island: np.ndarray, offsets: np.ndarray) -> bool:
    """Fill the context ``ctx`` (``(CONTEXT_SIZE,)`` int64) with this step's arrays and the compiled
    stage callback for them (compiled on first use); False when that cannot be done (then the stages
    must run from Python). Without ``arrays`` only an already compiled callback can be used. The
    arrays must stay alive while the context is registered."""
    shape = None if arrays is None else _flat.layout(arrays)
    if arrays is not None and (shape is None or CONTROLS_AT + _flat.size(shape) > CONTEXT_SIZE):
        return False
    if shape is None:
        if not _STAGES_BY_LAYOUT:
            return False
        stage = next(iter(_STAGES_BY_LAYOUT.values()))
    else:
        stage = _STAGES_BY_LAYOUT.get(shape)
        if stage is None:
            stage = _STAGES_BY_LAYOUT[shape] = _compile_stage(shape)
    ctx[:] = 0
    ctx[STAGE_FUNCTION] = stage.address
    ctx[NV], ctx[QFRC_APPLIED] = qfrc_applied.shape[0], qfrc_applied.ctypes.data
    ctx[NO_ISLAND], ctx[OFFSETS] = no_island.ctypes.data, offsets.ctypes.data
    if force is not None:
        ctx[W_ACCEL], ctx[W_FORCE] = force.accel.ctypes.data, force.force.ctypes.data
        ctx[W_ADDED], ctx[W_DAMPING] = force.added.ctypes.data, damping.ctypes.data
        ctx[FLAGS] |= FORCE
    if arrays is not None:
        _flat.fill(ctx, arrays, CONTROLS_AT)
        ctx[FLAGS] |= CONTROLS
    return True


@kernel
def no_draws(draws, k, qpos, qvel, time, accel):
    """The sample kernel of a plan without a compiled disturbance: does nothing."""


@kernel
def _log(qadr, dofs, qpos, qvel, q, dq, row):
    for i in range(dofs.shape[0]):
        q[row, i] = qpos[qadr[i]]
        dq[row, i] = qvel[dofs[i]]


_sample = no_draws  # the sample kernel run_substeps calls; bound per disturbance by substeps_with


@kernel
def run_substeps(mp, dp, n_frames, plan, ctx, entry):
    """Run ``n_frames`` substeps of the env at ``mp``/``dp`` as :class:`LoopPlan` ``plan`` says, then
    ``mj_rnePostConstraint`` (as Gymnasium's loop does). First ``data.ctrl = plan.step_ctrl`` (when it has
    ``nu`` entries: the caller wrote the step's controls there).

    Per substep: ``sample(plan.draws, k, qpos, qvel, time, plan.force.accel)`` (when ``has_draws``;
    ``sample`` is the kernel :func:`substeps_with` bound, none here),
    the substep (stage work inline, or under RK4 by the dispatcher from the context ``ctx``, routed
    to it for the step by writing ``dp`` at address ``entry``, the env's row of the dispatcher's
    table), then the logs. Returns ``(saturated, missed, applies, violations)``: the number of
    substeps in which a control saturated, the number of RK4 substeps in which the dispatcher did not run
    ``plan.stages`` times
    (its callback was replaced during the step), how many times the controls were computed, and the
    (substep, joint) entries of the controlled joints' log outside ``plan.count`` (-1 when it has no
    joints).
    """
    c = plan.controls
    if plan.step_ctrl.shape[0] > 0:
        copy_into(c.ctrl, plan.step_ctrl)
    if plan.rk4:
        ctx[STAGES] = ctx[SATURATED] = ctx[APPLIES] = 0
        carray(_i64(entry), (1,))[0] = dp
    n = c.dofs.shape[0]
    log = plan.log
    time_at = dp + plan.offsets[3]
    saturated = 0  # substeps in which a control saturated
    missed = 0
    current = not plan.rk4 and _mjc.forward_is_current(plan.snapshot, c)
    plan.snapshot.fresh[0] = 0
    for k in range(n_frames):
        if plan.has_draws:
            _sample(plan.draws, k, c.qpos, c.qvel, load_f64(time_at), plan.force.accel)
        if plan.rk4:
            before, saturated_before = ctx[STAGES], ctx[SATURATED]
            mj_step(mp, dp)
            if ctx[STAGES] - before != plan.stages:
                missed += 1
            if ctx[SATURATED] != saturated_before:
                saturated += 1
        else:
            if k == 0 and current:  # the rest of mj_step1: sensors, then the control callback
                mj_sensorPos(mp, dp)
                mj_sensorVel(mp, dp)
                callback = control_callback()
                if callback != 0:
                    call_control(callback, mp, dp)
            else:
                mj_step1(mp, dp)
            if stage_work(mp, dp, plan.force, plan.damping, plan.has_force, c, True,
                          _mjc.island_of(dp, plan.offsets, plan.no_island)):
                saturated += 1
            mj_step2(mp, dp)
        _log(c.qadr, c.dofs, c.qpos, c.qvel, plan.q_log, plan.dq_log, k)
        if log.dofs.shape[0] > 0:
            _log(log.qadr, log.dofs, c.qpos, c.qvel, log.q, log.dq, log.row[0])
            log.row[0] += 1
    applies = n_frames
    if plan.rk4:
        carray(_i64(entry), (1,))[0] = 0
        applies = ctx[APPLIES]
    if plan.step_ctrl.shape[0] > 0:
        for i in range(n):  # controls are summed at every stage
            plan.step_ctrl[c.acts[i]] = c.ctrl_sum[i] / max(applies, 1)
    mj_rnePostConstraint(mp, dp)
    violations = NOT_COUNTED
    lim = plan.count
    if lim.limited.shape[0] > 0:
        violations = count_violations(plan.q_log, plan.dq_log, lim.q_min, lim.q_max, lim.dq_max, lim.limited, lim.tol)
    return saturated, missed, applies, violations


_VARIANTS: dict = {}


def substeps_with(sample: Any) -> Any:
    """:func:`run_substeps` calling the kernel ``sample`` (a disturbance's draws) at every substep: the
    same code with ``_sample`` bound, named after ``sample`` (its on-disk cache entry). A kernel passed
    as an argument instead would be a process address in the code, which numba does not cache."""
    variant = _VARIANTS.get(sample)
    if variant is None:
        if sample is no_draws:
            variant = run_substeps
        else:  # cached only when everything the sampler's code depends on is known (core.kernel_identity)
            described = identity(sample)
            code, cached = _flat.rebound(run_substeps.py_func, "run_substeps", described and described[:16],
                                         _sample=sample)
            variant = kernel(code, cached=cached)
        _VARIANTS[sample] = variant
    return variant
