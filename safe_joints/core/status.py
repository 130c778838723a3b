"""What a compiled kernel reports instead of raising: :class:`StepStatus`, and its one decoder.

numba kernels cannot raise typed errors with messages, so they return an int64 *status code*: 0 when
everything was valid, else one :class:`StepStatus` flag (bits 32 and up) with the index of the
offending entry in the low 32 bits (an action entry, a joint, or ``i * n + j`` for state ``i`` of a
batch). The Python caller decodes it with :func:`decode_status` and raises the typed error.
Kernels use the plain-int constants below (numba freezes module-level ints as constants).
"""

from __future__ import annotations

from enum import IntFlag
from typing import NamedTuple

__all__ = ["ACTION_NOT_FINITE", "DQ_NOT_FINITE", "INDEX_MASK", "MODEL_CHANGED", "NATIVE_SINGULAR", "NOT_COUNTED",
           "Q_NOT_FINITE",
           "WBAR_OUT_OF_RANGE", "DecodedStatus", "StepStatus", "decode_status"]


class StepStatus(IntFlag):
    """Why a compiled kernel wrote nothing (the kind; the index travels in the low 32 bits)."""

    OK = 0
    ACTION_NOT_FINITE = 1 << 32  # an action (or native control) entry is NaN or inf; index: the entry
    Q_NOT_FINITE = 1 << 33  # a joint position is not finite; index: the joint (or flat batch entry)
    DQ_NOT_FINITE = 1 << 34  # a joint velocity is not finite; index as for Q_NOT_FINITE
    WBAR_OUT_OF_RANGE = 1 << 35  # wbar outside [0, wbar_max]; index: the joint
    MODEL_CHANGED = 1 << 36  # a watched model field differs from the build's snapshot
    NATIVE_SINGULAR = 1 << 37  # the controlled joints' joint-space inertia is singular


INDEX_MASK = (1 << 32) - 1
ACTION_NOT_FINITE = int(StepStatus.ACTION_NOT_FINITE)
Q_NOT_FINITE = int(StepStatus.Q_NOT_FINITE)
DQ_NOT_FINITE = int(StepStatus.DQ_NOT_FINITE)
WBAR_OUT_OF_RANGE = int(StepStatus.WBAR_OUT_OF_RANGE)
MODEL_CHANGED = int(StepStatus.MODEL_CHANGED)
NATIVE_SINGULAR = int(StepStatus.NATIVE_SINGULAR)

# The violation count of a step that the compiled loop did not count (the wrapper counts it from the logs).
NOT_COUNTED = -1


class DecodedStatus(NamedTuple):
    """A status code split into its kind and the index of the entry it names."""

    kind: StepStatus
    index: int


def decode_status(code: int) -> DecodedStatus:
    """``(kind, index)`` of a kernel's status ``code`` (``(StepStatus.OK, 0)`` for 0)."""
    code = int(code)
    return DecodedStatus(StepStatus(code & ~INDEX_MASK), code & INDEX_MASK)
