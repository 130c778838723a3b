"""The start of a wrapped env step in one compiled call (private): model check, action, projection.

``SafeJointsWrapper.step`` calls :func:`begin_step` once per env step, before the env's own
``step``. It replaces four calls from Python (the model watch's byte comparison, the action's
conversion, the pass-through controls, the projection), each of which paid numba's argument
unboxing; its only arguments are the action, one flat int64 array describing a :class:`StepSetup`
(:mod:`safe_joints.engine.flat`) and the output array, so a call costs about a microsecond.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np

from ..core.jit import entry_point, kernel
from ..core.status import ACTION_NOT_FINITE, MODEL_CHANGED
from ..core.step_kernels import count_violations, project_action
from ..engine import flat as _flat
from ..engine.arrays import ControlArrays, ForwardSnapshot, ProjectionSetup
from ..engine.inverse_dynamics import project_native
from ..engine.model_watch import WatchTable, first_changed

__all__ = ["ACTION_DTYPES", "StepKernels", "StepSetup", "begin_step", "step_kernels"]



class StepSetup(NamedTuple):
    """What :func:`begin_step` reads and writes for one wrapper build (``n`` controlled joints, ``p``
    pass-through actuators, ``nu`` actuators)."""

    watch: WatchTable  # the model fields the build read (safe_joints.engine.model_watch)
    projection: ProjectionSetup
    controls: ControlArrays  # the controller's arrays (the state is read from them, the command written)
    ctrl: np.ndarray  # (nu,) the controls handed to the env's step (written here)
    unit: np.ndarray  # (n,) scratch: the controlled joints' actions as fractions of ddq_max
    pass_through: np.ndarray  # (p,) intp, the pass-through actuators (acceleration mode)
    pass_low: np.ndarray  # (p,) their control range (non-finite: unlimited, the action is passed as is)
    pass_high: np.ndarray  # (p,)
    ddq_max: np.ndarray  # (n,) rad/s², the acceleration limits (native controls -> fractions)
    snapshot: ForwardSnapshot  # native mode: the forward stages the step's first substep may reuse
    native: bool  # True: the action is the env's controls; False: accelerations then pass-through entries
    mp: int  # mjModel address
    dp: int  # mjData address


def step_setup(watch: WatchTable, projection: ProjectionSetup, controls: ControlArrays, ctrl: np.ndarray,
               selection: Any, ddq_max: np.ndarray, snapshot: ForwardSnapshot, native: bool, mp: int,
               dp: int) -> StepSetup:
    """The :class:`StepSetup` of a wrapper build (``selection``: its :class:`~safe_joints.JointSelection`).
    Its arrays are writeable copies where the originals are frozen, so that :mod:`safe_joints.engine.flat` can
    flatten it (a frozen array would make every call unbox the whole NamedTuple, ~4 µs)."""
    return StepSetup(watch=watch, projection=projection, controls=controls, ctrl=ctrl,
                     unit=np.zeros(selection.n), pass_through=np.array(selection.pass_through, np.intp),
                     pass_low=np.array(selection.pass_low, np.float64),
                     pass_high=np.array(selection.pass_high, np.float64),
                     ddq_max=np.array(ddq_max, np.float64), snapshot=snapshot, native=native, mp=mp, dp=dp)


@kernel
def begin_step(act, s, out):
    """Check the model, turn the action ``act`` into the step's command, project it.

    In order, returning at the first failure with nothing written: the watched model fields equal
    their snapshot (else status ``MODEL_CHANGED``); every entry of ``act`` is finite (else
    ``ACTION_NOT_FINITE | i``; codes of :mod:`safe_joints.core.status`). Then, acceleration mode:
    ``s.ctrl`` = 0 but the pass-through actuators, whose entries (after the ``n`` joints') are clipped
    to [-1, 1] and mapped onto their control range, and the joints' entries are projected by
    :func:`~safe_joints.core.step_kernels.project_action`; native mode: ``s.ctrl = act``, then
    :func:`~safe_joints.engine.inverse_dynamics.project_native` (status ``NATIVE_SINGULAR`` for a
    singular inertia). ``out`` (``(3, n)``) receives the bounds (rows 0 and 1, rad/s²) and the
    projected acceleration (row 2). Returns ``(intervention, recovering, status)``, status 0 on
    success (``Q_NOT_FINITE | j`` / ``DQ_NOT_FINITE | j``: joint ``j``'s state is not finite).
    """
    if first_changed(s.watch.fields, s.watch.saved) >= 0:
        return 0.0, False, MODEL_CHANGED
    for i in range(act.shape[0]):
        if not math.isfinite(act[i]):
            return 0.0, False, ACTION_NOT_FINITE | i
    n = s.unit.shape[0]
    accel = out[2]
    if s.native:
        for i in range(act.shape[0]):
            s.ctrl[i] = act[i]
        intervention, recovering, status = project_native(s.mp, s.dp, s.ctrl, s.projection, s.controls, s.ddq_max,
                                                          s.unit, accel, s.snapshot)
    else:
        s.ctrl[:] = 0.0
        for k in range(s.pass_through.shape[0]):
            u = act[n + k]  # read once: checked again, in case another thread wrote the caller's array meanwhile
            if not math.isfinite(u):
                return 0.0, False, ACTION_NOT_FINITE | (n + k)
            low, high = s.pass_low[k], s.pass_high[k]
            if math.isfinite(low) and math.isfinite(high):
                u = low + 0.5 * (min(max(u, -1.0), 1.0) + 1.0) * (high - low)
            s.ctrl[s.pass_through[k]] = u
        for j in range(n):
            s.unit[j] = act[j]
        intervention, recovering, status = project_action(s.unit, s.projection, s.controls, accel)
    b = s.controls.bounds
    for j in range(n):
        out[0, j] = b[0, j]
        out[1, j] = b[1, j]
    return intervention, recovering, status


class StepKernels(NamedTuple):
    """The compiled calls of one wrapped step, bound to the arrays of one build.

    ``begin[action.dtype](action, argument, out)`` is :func:`begin_step`; ``count(q_log, dq_log,
    *count_limits)`` is :func:`~safe_joints.core.step_kernels.count_violations` (used when the compiled
    loop did not count the step's substeps).
    """

    begin: dict  # np.dtype(float32 / float64) -> begin_step's compiled entry point for such actions (compiled
    # on first use: each takes ~10 s of numba compilation per process, and most processes only see one dtype)
    argument: Any  # the StepSetup as one flat int64 array (safe_joints.engine.flat: no unboxing; it points into
    # the setup's arrays, so the caller keeps the setup referenced), or the setup itself
    count: Any  # count_violations' entry point for the controller's logs


ACTION_DTYPES = (np.dtype(np.float32), np.dtype(np.float64))  # the actions begin_step takes as they are


class _EntriesByDtype(dict):
    """``np.dtype -> entry point`` of :data:`ACTION_DTYPES`, each compiled at its first lookup with ``[]``
    (``get`` does not compile)."""

    def __init__(self, kernel: Any, argument: Any, action_shape: tuple, n: int) -> None:
        super().__init__()
        self._kernel, self._argument, self._shape, self._n = kernel, argument, action_shape, n

    def __missing__(self, dtype: np.dtype) -> Any:
        if dtype not in ACTION_DTYPES:
            raise KeyError(dtype)
        entry = entry_point(self._kernel, np.zeros(self._shape, dtype), self._argument, np.zeros((3, self._n)))
        self[dtype] = entry
        return entry


def step_kernels(setup: StepSetup, action_shape: tuple, controller: Any) -> StepKernels:
    """The entry points of :func:`begin_step` for ``setup`` and float32/float64 actions of ``action_shape``
    (compiled at their first use) and of ``count_violations`` for ``controller``'s logs
    (:func:`~safe_joints.core.jit.entry_point`: no per-call typing)."""
    flat = _flat.flatten(setup)
    if flat is None:
        kernel, argument = begin_step, setup
    else:
        kernel, argument = _flat.flat_call(begin_step, "s", flat[0]), flat[1]
    count = entry_point(count_violations, controller.q_log, controller.dq_log, *controller.count_limits)
    return StepKernels(_EntriesByDtype(kernel, argument, action_shape, setup.unit.shape[0]), argument, count)
