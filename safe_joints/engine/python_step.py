"""The Python path of a :class:`~safe_joints.engine.substeps.SubstepLoop` step (private).

The reference the compiled paths are tested against, and the path any hook without compiled work
takes: under Euler/implicitfast each substep is ``mj_step1`` → hooks → ``mj_step2``; under RK4 the
hooks' stage work runs from MuJoCo's control callback (the dispatcher of :mod:`safe_joints.engine.dispatch`
calls the env's context: compiled stage work when the hooks allow it, else :class:`PythonStages`).
"""

from __future__ import annotations

import ctypes
from typing import Any

import mujoco

from ..core.errors import ConcurrentStepError
from . import context
from .stages import fill_context

__all__ = ["PythonStages", "bypassed_error", "rk4_step", "semi_implicit_step"]

# What the dispatcher calls for Python stage work: (mjModel*, mjData*, context*) -> void.
_STAGE_FUNCTION = ctypes.CFUNCTYPE(None, ctypes.c_int64, ctypes.c_int64, ctypes.c_int64)


def bypassed_error(missed: int, n_frames: int) -> ConcurrentStepError:
    """The error for ``missed`` of ``n_frames`` substeps that ran without the hooks' stage work."""
    return ConcurrentStepError(
        f"mjcb_control must not be replaced while a step runs (mujoco.set_mjcb_control from another thread). "
        f"Got: {missed} of {n_frames} substeps ran without the substep hooks")


class PythonStages:
    """The stage callback of one loop's RK4 step when its hooks run from Python: at every stage it
    calls the hooks' ``begin_substep`` (first stage) and ``apply``. An exception cannot cross MuJoCo's
    C frames: it is kept in :attr:`error` and raised by :func:`rk4_step` after ``mj_step`` returns."""

    def __init__(self, loop: Any) -> None:
        self.loop = loop
        self.substep = 0
        self.stage = 0
        self.error: BaseException | None = None
        self._function = _STAGE_FUNCTION(self._call)  # kept referenced: MuJoCo calls it
        self.address = ctypes.cast(self._function, ctypes.c_void_p).value

    def _call(self, mp: int, dp: int, context: int) -> None:
        if self.error is not None:
            return
        try:
            loop = self.loop
            m, d = loop.model, loop.data
            if self.stage == 0:
                for hook in loop.hooks:
                    hook.begin_substep(m, d, self.substep)
            self.stage += 1
            for hook in loop.hooks:
                hook.apply(m, d)
        except BaseException as exc:
            self.error = exc


def semi_implicit_step(model: mujoco.MjModel, data: mujoco.MjData, hooks: tuple, n_frames: int) -> None:
    """``n_frames`` Euler/implicitfast substeps, the hooks between ``mj_step1`` and ``mj_step2``."""
    for k in range(n_frames):
        mujoco.mj_step1(model, data)
        for hook in hooks:
            hook.begin_substep(model, data, k)
        for hook in hooks:
            hook.apply(model, data)
        mujoco.mj_step2(model, data)
        for hook in hooks:
            hook.end_substep(model, data, k)


def rk4_step(model: mujoco.MjModel, data: mujoco.MjData, registration: Any, stages: PythonStages, hooks: tuple,
             plan: tuple | None, n_frames: int) -> None:
    """``n_frames`` RK4 substeps with the hooks' stage work compiled when ``plan`` (from
    :func:`safe_joints.engine.plans.stage_plan`) is given, else run by ``stages`` (:class:`PythonStages`).
    ``registration``: the loop's :class:`~safe_joints.engine.dispatch.Registration` (its context is
    refilled here, so the caller drops any cached compiled step first)."""
    m, d = model, data
    ctx = registration.context
    if plan is None:
        context.python_context(ctx, stages.address)
        begin = ()
    else:
        controller, keep = plan
        if not fill_context(ctx, None if controller is None else controller.arrays, *keep):
            context.python_context(ctx, stages.address)
            plan, begin = None, ()
        else:
            begin = hooks
    stages.error = None
    expected = context.stages_per_step(m)
    registration.enter(d._address)
    try:
        for k in range(n_frames):
            stages.substep, stages.stage = k, 0
            for hook in begin:
                hook.begin_substep(m, d, k)
            before, saturated_before = int(ctx[context.STAGES]), int(ctx[context.SATURATED])
            mujoco.mj_step(m, d)
            if stages.error is not None:
                raise stages.error
            if int(ctx[context.STAGES]) - before != expected:
                raise bypassed_error(1, n_frames)
            if plan is not None and plan[0] is not None:
                plan[0].finish_compiled(context.applies(ctx), int(ctx[context.SATURATED]) != saturated_before)
            for hook in hooks:
                hook.end_substep(m, d, k)
    finally:
        registration.leave()
        stages.error = None
