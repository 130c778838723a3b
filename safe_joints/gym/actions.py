"""What the wrapper's compiled step takes as an action, and the typed error for each status it reports.

:func:`entry_for` picks :func:`~safe_joints.gym.begin_step.begin_step`'s entry point for an action the
step's fast lookup did not take (another dtype, type or memory layout), converting it when needed;
:func:`status_error` turns a non-zero :mod:`~safe_joints.core.status` code into the error the wrapper
raises (the model-changed status is the wrapper's own: it needs the model watch's description).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..core.errors import ActionError, LimitsError, SafeJointsError
from ..core.status import StepStatus
from ..engine.bad_state import MAX_VALUE
from .begin_step import ACTION_DTYPES

__all__ = ["as_action", "entry_for", "status_error"]


def as_action(action: Any, shape: tuple[int, ...]) -> np.ndarray:
    """``action`` as a new float64 C-contiguous array of ``shape`` (finiteness is checked by the
    compiled step), else :class:`~safe_joints.ActionError` (also for strings, bools, complex numbers and
    object arrays)."""
    try:
        raw = np.asarray(action)
        if raw.dtype.kind not in "iuf":  # numpy would take "0.5", drop an imaginary part, unpack objects
            raise TypeError(f"dtype {raw.dtype}")
        act = np.array(raw, dtype=np.float64, order="C")  # a new array: the caller's is never written
    except (TypeError, ValueError) as exc:
        raise ActionError(f"action must be an array of numbers. Got: {action!r}") from exc
    if act.shape != shape:  # the shape the compiled step was built for
        raise ActionError(f"action must have shape {shape}. Got: shape {act.shape}")
    return act


def entry_for(action: Any, begin: dict, usable: bool, shape: tuple[int, ...]) -> tuple[np.ndarray, Any]:
    """``(action, begin_step entry)``: a ``usable`` array (C-contiguous, of ``shape``) of float32/float64
    as it is (its entry compiled at first use), any other action converted by :func:`as_action`."""
    if not (usable and action.dtype in ACTION_DTYPES):
        action = as_action(action, shape)
    return action, begin[action.dtype]


def status_error(kind: StepStatus, action: np.ndarray, q: np.ndarray, dq: np.ndarray) -> SafeJointsError:
    """The error for a step that ``begin_step`` refused with status ``kind`` (not ``MODEL_CHANGED``),
    with the action and the controlled joints' state ``q``, ``dq`` (``(n,)``) in its message."""
    if kind == StepStatus.NATIVE_SINGULAR:
        return LimitsError(f"the joint-space inertia of the controlled joints must be invertible. Got: a singular "
                           f"matrix at q = {q}")
    if kind == StepStatus.ACTION_NOT_FINITE:
        return ActionError(f"action must be finite. Got: {action}")
    return LimitsError(f"the simulator state must be finite (every qpos and qvel entry within |x| <= {MAX_VALUE:g}: "
                       f"MuJoCo resets mjData to qpos0 otherwise). Got: q = {q}, dq = {dq} (controlled joints)")
