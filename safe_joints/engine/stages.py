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

import mujoco
import numpy as np
from numba import carray, cfunc, njit, types

from ..core.step_kernels import (
    copy_into,
    count_violations,
    entry_point,  # noqa: F401 - re-exported for the substep loop
)
from . import flat as _flat
from . import inverse_dynamics as _mjc
from .actuators import ActuatorModel
from .arrays import AccelForce, ControlArrays, CountLimits, ForwardSnapshot, StateLog
from .mjlib import (
    _JIT,
    CONTROL_CALLBACK_AT,
    call_control,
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

__all__ = ["CONTEXT_SIZE", "STAGES_SLOT", "STAGE_FUNCTION_SLOT", "LoopPlan", "fill_context", "python_context",
           "run_substeps", "stage_work", "stages_per_step"]

# Context slots: flags and counters, then addresses/sizes of the force's arrays, then
# (address, rows, cols) of every ControlArrays field in field order.
(_STAGES, _STAGE_FUNCTION, _FLAGS, _SATURATED, _APPLIES, _NV, _NO_ISLAND, _OFFSETS, _QFRC_APPLIED, _W_ACCEL,
 _W_FORCE, _W_ADDED, _W_DAMPING) = range(13)
_CONTROLS_AT = 13
# 3 slots per array field (safe_joints.engine.flat), the nested ActuatorModel's fields in place of its own
CONTEXT_SIZE = _CONTROLS_AT + 3 * (len(ControlArrays._fields) - 1 + len(ActuatorModel._fields))
FORCE, CONTROLS = 1, 2  # _FLAGS bits
STAGES_SLOT, STAGE_FUNCTION_SLOT = _STAGES, _STAGE_FUNCTION  # read and written by the dispatcher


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


@njit(**_JIT)
def replace_accel_force(mp, dp, f, damping, qfrc_applied):
    """``qfrc_applied += g - f.added; f.added = g`` for ``g = M(q) f.accel + damping * f.accel``."""
    mj_mulM(mp, dp, f.force.ctypes.data, f.accel.ctypes.data)
    for i in range(f.force.shape[0]):
        f.force[i] += damping[i] * f.accel[i]
        qfrc_applied[i] += f.force[i] - f.added[i]
        f.added[i] = f.force[i]


@njit(**_JIT, inline="always")  # inlined: a call from run_substeps passes all of `controls` (~0.06 µs a substep)
def stage_work(mp, dp, force, damping, has_force, controls, has_controls, island):
    """One stage: the force term, then the controls; returns whether a control saturated."""
    if has_force:
        replace_accel_force(mp, dp, force, damping, controls.qfrc_applied)
    if has_controls:
        return _mjc.substep_controls(mp, dp, controls, island)
    return False


def _compile_stage(shape: tuple) -> Any:
    """The compiled stage callback ``void(mp, dp, ctx_address)`` for ControlArrays of layout ``shape``
    (rebuilt from the context's flat copy, :mod:`safe_joints.engine.flat`)."""
    build = _flat.builder(shape)

    @cfunc(types.void(types.int64, types.int64, types.int64), error_model="numpy")
    def stage(mp, dp, at):
        ctx = carray(_i64(at), (CONTEXT_SIZE,))
        flags, nv = ctx[_FLAGS], ctx[_NV]
        if flags & FORCE:
            force = AccelForce(carray(_f64(ctx[_W_ACCEL]), (nv,)), carray(_f64(ctx[_W_FORCE]), (nv,)),
                               carray(_f64(ctx[_W_ADDED]), (nv,)))
            replace_accel_force(mp, dp, force, carray(_f64(ctx[_W_DAMPING]), (nv,)),
                                carray(_f64(ctx[_QFRC_APPLIED]), (nv,)))
        if flags & CONTROLS:
            offsets = carray(_i64(ctx[_OFFSETS]), (4,))
            island = _mjc.island_of(dp, offsets, carray(_i32(ctx[_NO_ISLAND]), (nv,)))
            if _mjc.substep_controls(mp, dp, build(ctx[_CONTROLS_AT:]), island):
                ctx[_SATURATED] = 1
            ctx[_APPLIES] += 1

    return stage


_STAGES_BY_LAYOUT: dict[tuple, Any] = {}


def fill_context(ctx: np.ndarray, arrays: ControlArrays | None, force: AccelForce | None, damping: np.ndarray,
                 qfrc_applied: np.ndarray, no_island: np.ndarray, offsets: np.ndarray) -> bool:
    """Fill the context ``ctx`` (``(CONTEXT_SIZE,)`` int64) with this step's arrays and the compiled
    stage callback for them (compiled on first use); False when that cannot be done (then the stages
    must run from Python). Without ``arrays`` only an already compiled callback can be used. The
    arrays must stay alive while the context is registered."""
    shape = None if arrays is None else _flat.layout(arrays)
    if arrays is not None and (shape is None or _CONTROLS_AT + _flat.size(shape) > CONTEXT_SIZE):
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
    ctx[_STAGE_FUNCTION] = stage.address
    ctx[_NV], ctx[_QFRC_APPLIED] = qfrc_applied.shape[0], qfrc_applied.ctypes.data
    ctx[_NO_ISLAND], ctx[_OFFSETS] = no_island.ctypes.data, offsets.ctypes.data
    if force is not None:
        ctx[_W_ACCEL], ctx[_W_FORCE] = force.accel.ctypes.data, force.force.ctypes.data
        ctx[_W_ADDED], ctx[_W_DAMPING] = force.added.ctypes.data, damping.ctypes.data
        ctx[_FLAGS] |= FORCE
    if arrays is not None:
        _flat.fill(ctx, arrays, _CONTROLS_AT)
        ctx[_FLAGS] |= CONTROLS
    return True


def stages_per_step(model: mujoco.MjModel) -> int:
    """Control callbacks per RK4 ``mj_step``: 4, none when actuation is disabled (MuJoCo skips it)."""
    return 0 if model.opt.disableflags & int(mujoco.mjtDisableBit.mjDSBL_ACTUATION) else 4


def python_context(ctx: np.ndarray, function_address: int) -> None:
    """Fill ``ctx`` so that the dispatcher calls the C-callable ``void(mp, dp, ctx)`` at ``function_address``
    (a ctypes callback running Python stage hooks)."""
    ctx[:] = 0
    ctx[_STAGE_FUNCTION] = function_address


def reset_counters(ctx: np.ndarray) -> None:
    ctx[_STAGES] = ctx[_SATURATED] = ctx[_APPLIES] = 0


def saturated(ctx: np.ndarray) -> bool:
    """Whether a control saturated in the stages since the counters were reset."""
    return bool(ctx[_SATURATED])


def applies(ctx: np.ndarray) -> int:
    """Compiled stage controls applied since the counters were reset."""
    return int(ctx[_APPLIES])


@njit(**_JIT)
def no_draws(draws, k, qpos, qvel, time, accel):
    """The sample kernel of a plan without a compiled disturbance: does nothing."""


@njit(**_JIT)
def _log(qadr, dofs, qpos, qvel, q, dq, row):
    for i in range(dofs.shape[0]):
        q[row, i] = qpos[qadr[i]]
        dq[row, i] = qvel[dofs[i]]


@njit(**_JIT)
def run_substeps(mp, dp, n_frames, plan, sample, ctx, entry):
    """Run ``n_frames`` substeps of the env at ``mp``/``dp`` as :class:`LoopPlan` ``plan`` says, then
    ``mj_rnePostConstraint`` (as Gymnasium's loop does). First ``data.ctrl = plan.step_ctrl`` (when it has
    ``nu`` entries: the caller wrote the step's controls there).

    Per substep: ``sample(plan.draws, k, qpos, qvel, time, plan.force.accel)`` (when ``has_draws``),
    the substep (stage work inline, or under RK4 by the dispatcher from the context ``ctx``, routed
    to it for the step by writing ``dp`` at address ``entry``, the env's row of the dispatcher's
    table), then the logs. Returns ``(saturated, missed, applies, violations)``: whether a control
    saturated, the number of RK4 substeps in which the dispatcher did not run ``plan.stages`` times
    (its callback was replaced during the step), how many times the controls were computed, and the
    (substep, joint) entries of the controlled joints' log outside ``plan.count`` (-1 when it has no
    joints).
    """
    c = plan.controls
    if plan.step_ctrl.shape[0] > 0:
        copy_into(c.ctrl, plan.step_ctrl)
    if plan.rk4:
        ctx[_STAGES] = ctx[_SATURATED] = ctx[_APPLIES] = 0
        carray(_i64(entry), (1,))[0] = dp
    n = c.dofs.shape[0]
    log = plan.log
    time_at = dp + plan.offsets[3]
    saturated = False
    missed = 0
    current = not plan.rk4 and _mjc.forward_is_current(plan.snapshot, c)
    plan.snapshot.fresh[0] = 0
    for k in range(n_frames):
        if plan.has_draws:
            sample(plan.draws, k, c.qpos, c.qvel, load_f64(time_at), plan.force.accel)
        if plan.rk4:
            before = ctx[_STAGES]
            mj_step(mp, dp)
            if ctx[_STAGES] - before != plan.stages:
                missed += 1
        else:
            if k == 0 and current:  # the rest of mj_step1: sensors, then the control callback
                mj_sensorPos(mp, dp)
                mj_sensorVel(mp, dp)
                callback = carray(_i64(CONTROL_CALLBACK_AT), (1,))[0]
                if callback != 0:
                    call_control(callback, mp, dp)
            else:
                mj_step1(mp, dp)
            if stage_work(mp, dp, plan.force, plan.damping, plan.has_force, c, True,
                          _mjc.island_of(dp, plan.offsets, plan.no_island)):
                saturated = True
            mj_step2(mp, dp)
        _log(c.qadr, c.dofs, c.qpos, c.qvel, plan.q_log, plan.dq_log, k)
        if log.dofs.shape[0] > 0:
            _log(log.qadr, log.dofs, c.qpos, c.qvel, log.q, log.dq, log.row[0])
            log.row[0] += 1
    applies = n_frames
    if plan.rk4:
        carray(_i64(entry), (1,))[0] = 0
        saturated |= ctx[_SATURATED] != 0
        applies = ctx[_APPLIES]
    if plan.step_ctrl.shape[0] > 0:
        for i in range(n):  # controls are summed at every stage
            plan.step_ctrl[c.acts[i]] = c.ctrl_sum[i] / max(applies, 1)
    mj_rnePostConstraint(mp, dp)
    violations = -1
    lim = plan.count
    if lim.limited.shape[0] > 0:
        violations = count_violations(plan.q_log, plan.dq_log, lim.q_min, lim.q_max, lim.dq_max, lim.limited, lim.tol)
    return saturated, missed, applies, violations
