"""Which way a :class:`~safe_joints.engine.substeps.SubstepLoop` step runs, from its hooks' work (private).

:func:`compiled_step` builds the wholly compiled step (:func:`safe_joints.engine.stages.run_substeps`)
when every hook's :class:`~safe_joints.engine.hooks.CompiledWork` allows it; :func:`stage_plan` the
compiled RK4 stages with Python substep hooks; otherwise the hooks run from Python.
"""

from __future__ import annotations

import ctypes
import warnings
from typing import Any, NamedTuple

import mujoco
import numpy as np

from ..core.errors import SlowPathWarning
from ..core.jit import entry_point
from . import context
from . import flat as _flat
from . import mjlib as _mjlib
from . import stages as _stages
from .arrays import AccelForce, CountLimits, StateLog
from .hooks import SubstepHook, is_empty

__all__ = ["CompiledStep", "StepOutcome", "compiled_step", "python_callback", "stage_plan", "warn_if_slow"]

NO_CONTEXT = np.zeros(context.CONTEXT_SIZE, dtype=np.int64)
_SLOW_PATH_WARNED = [False]  # SlowPathWarning is issued once per process
_NO_COUNT = CountLimits(np.zeros(0), np.zeros(0), np.zeros(0), np.zeros(0, bool), 0.0)  # zero joints: not counted


class StepOutcome(NamedTuple):
    """What a wholly compiled step reports."""

    saturated: int  # substeps in which a control saturated (at some stage)
    missed: int  # substeps that ran without the env's stage work (mjcb_control replaced meanwhile)
    applies: int  # stage controls applied (summed into the step's mean controls)
    violations: int  # (substep, joint) entries outside the count limits, or NOT_COUNTED


class CompiledStep(NamedTuple):
    """How :class:`SubstepLoop` runs a wholly compiled step (cached while the hooks' work is the same);
    call it with the step's ``n_frames``."""

    plan: Any  # the safe_joints.engine.stages.LoopPlan (its arrays stay referenced here)
    argument: Any  # what the kernel gets for it: the plan's flat array (safe_joints.engine.flat) or the plan
    run: Any  # entry point of run_substeps (the sampler bound: stages.substeps_with), or its flat-argument caller
    context: np.ndarray  # the RK4 stage context
    entry: int  # address of this env's row of the dispatcher's table (0 under Euler/implicitfast)
    controller: Any  # the AccelerationController
    described: tuple  # the other hooks with compiled work (begin_compiled / end_compiled)
    model_address: int  # the env's mjModel / mjData (fixed for the life of the structs)
    data_address: int

    def __call__(self, n_frames: int) -> StepOutcome:
        """Run ``n_frames`` substeps without returning to Python (``mj_rnePostConstraint`` included)."""
        return StepOutcome(*self.run(self.model_address, self.data_address, n_frames, self.argument, self.context,
                                     self.entry))


def warn_if_slow(stacklevel: int) -> None:
    """Issue :class:`~safe_joints.SlowPathWarning` (once per process) when the compiled loop is unavailable
    (:data:`safe_joints.engine.mjlib.OFFSETS` not found); ``stacklevel`` as for :func:`warnings.warn`, counted from
    the caller of this function."""
    if _mjlib.OFFSETS is None and not _SLOW_PATH_WARNED[0]:
        _SLOW_PATH_WARNED[0] = True
        warnings.warn(SlowPathWarning(
            "the compiled substep loop needs the byte offsets of nefc, nisland, dof_island and time in mjData (from "
            "mujoco.introspect's field list, checked on probe data, else a search of probe data). Got: "
            f"none found on MuJoCo {mujoco.__version__} (an unknown struct layout); every step runs the Python path "
            "(correct, slower)"),
            stacklevel=stacklevel + 1)


def compiled_step(loop: Any, hooks: tuple, works: tuple, n_frames: int) -> CompiledStep | None:
    """The compiled step of ``loop`` (a SubstepLoop) for ``hooks`` and their ``works``, or None when the
    whole step cannot run compiled: every hook's work must be described (a controller, at most one
    force term before it with at most one sampler, at most one other state log)."""
    if _mjlib.OFFSETS is None:
        return None
    controller = force = sample = draws = log = None
    for hook, work in zip(hooks, works):
        if work is None:
            return None
        if work.controller is not None:
            if controller is not None:
                return None
            controller = work.controller
            continue
        cls = type(hook)
        if is_empty(work):
            continue
        if (cls.apply is not SubstepHook.apply and work.force is None) or (
                cls.begin_substep is not SubstepHook.begin_substep and work.sample is None) or (
                cls.end_substep is not SubstepHook.end_substep and work.log is None):
            return None
        if work.force is not None:
            if force is not None or controller is not None:  # one force term, before the controls (hook order)
                return None
            force = work.force
        if work.sample is not None:
            if work.force is None or sample is not None:
                return None
            sample, draws = work.sample, work.draws
        if work.log is not None:
            if log is not None:
                return None
            log = work.log
    if controller is None or controller.q_log.shape[0] != n_frames:
        return None
    nv = loop.model.nv
    registration = None if loop.semi_implicit else loop.registration()
    if registration is not None and not _stages.fill_context(
            registration.context, controller.arrays, force, loop.implicit_diagonal,
            loop.data.qfrc_applied, controller.no_island, controller.offsets):
        return None
    no_log = StateLog(np.zeros(0, np.intp), np.zeros(0, np.intp), np.zeros((0, 0)), np.zeros((0, 0)),
                      np.zeros(1, np.int64))
    plan = _stages.LoopPlan(
        controls=controller.arrays, q_log=controller.q_log, dq_log=controller.dq_log,
        step_ctrl=controller.step_ctrl_array(), has_force=force is not None, damping=loop.implicit_diagonal,
        force=force if force is not None else AccelForce(np.zeros(nv), np.zeros(nv), np.zeros(nv)),
        draws=draws if sample is not None else np.zeros(0), has_draws=sample is not None,
        log=log if log is not None else no_log, no_island=controller.no_island, offsets=controller.offsets,
        rk4=not loop.semi_implicit, stages=context.stages_per_step(loop.model), snapshot=controller.snapshot,
        count=controller.count_limits if controller.count_limits is not None else _NO_COUNT)
    sample = sample if sample is not None else _stages.no_draws
    ctx = registration.context if registration is not None else NO_CONTEXT
    flat = _flat.flatten(plan)  # the plan as one array of addresses: no per-step unboxing of its arrays
    entry = registration.entry if registration is not None else 0
    substeps = _stages.substeps_with(sample)
    if flat is None:
        kernel, argument = substeps, plan
    else:
        kernel, argument = _flat.flat_call(substeps, "plan", flat[0]), flat[1]
    run = entry_point(kernel, loop.model._address, loop.data._address, n_frames, argument, ctx, entry)
    return CompiledStep(
        plan=plan, argument=argument, run=run, context=ctx, entry=entry, controller=controller,
        described=tuple(h for h, w in zip(hooks, works) if w.controller is None and not is_empty(w)),
        model_address=loop.model._address, data_address=loop.data._address)



def stage_plan(loop: Any, hooks: tuple, works: tuple) -> tuple | None:
    """``(controller or None, (force, damping, qfrc_applied, no_island, offsets))`` for compiled
    RK4 stages with Python begin/end, or None (Python stages)."""
    if _mjlib.OFFSETS is None:
        return None
    force = controller = None
    for hook, work in zip(hooks, works):
        cls = type(hook)
        if cls.begin_substep is not SubstepHook.begin_substep and not hook.begin_reads_state_only:
            return None
        if cls.apply is SubstepHook.apply or (work is not None and is_empty(work)):
            continue
        if work is None:
            return None
        if work.force is not None and force is None and controller is None:  # the Python order: force first
            force = work.force
        elif work.controller is not None and controller is None:
            controller = work.controller
        else:
            return None
    if controller is None and force is None:
        return None
    offsets = np.array(_mjlib.OFFSETS, dtype=np.intp)
    no_island = np.full(loop.model.nv, -1, np.int32)
    return controller, (force, loop.implicit_diagonal, loop.data.qfrc_applied, no_island, offsets)



def python_callback() -> bool:
    """Whether ``mujoco.set_mjcb_control`` installed a Python callable (not a ctypes function). MuJoCo
    reports an exception raised in it through its error handler, which the Python bindings turn into
    a Python exception only inside a call made from Python (``mujoco.mj_step``); from a compiled loop
    it would end the process. Such steps therefore call MuJoCo from Python (stages still compiled)."""
    callback = mujoco.get_mjcb_control()
    return callback is not None and not isinstance(callback, ctypes._CFuncPtr)
