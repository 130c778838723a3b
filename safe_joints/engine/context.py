"""The RK4 stage context: the int64 array through which MuJoCo's control callback reaches an env's work.

Under RK4 the stages run inside ``mj_step``, where only the process-wide control callback
(:mod:`safe_joints.engine.dispatch`) can reach them. Each registered env has one *context*: flags and
counters, then addresses/sizes of the force's arrays, then ``(address, rows, cols)`` of every
:class:`~safe_joints.engine.arrays.ControlArrays` field in field order (:mod:`safe_joints.engine.flat`).
This module is the one place that knows the layout; :mod:`safe_joints.engine.stages` fills it.
"""

from __future__ import annotations

import mujoco
import numpy as np

from .actuators import ActuatorModel
from .arrays import ControlArrays, VelocityTerms

__all__ = ["CONTEXT_SIZE", "CONTROLS", "FORCE", "STAGES", "STAGE_FUNCTION", "applies", "python_context",
           "reset_counters", "stages_per_step"]

# Slots (indices into the context), in order.
(STAGES,  # stage callbacks run since the counters were reset (the dispatcher counts them)
 STAGE_FUNCTION,  # address of the C-callable void(mp, dp, ctx_address) the dispatcher calls
 FLAGS,  # FORCE | CONTROLS: which work the stage does
 SATURATED,  # stages in which a control saturated
 APPLIES,  # compiled stage controls applied
 NV, NO_ISLAND, OFFSETS, QFRC_APPLIED, W_ACCEL, W_FORCE, W_ADDED, W_DAMPING) = range(13)  # sizes and addresses
CONTROLS_AT = 13  # first slot of the ControlArrays' (address, rows, cols) triples
# 3 slots per array field, 1 per scalar; the nested ActuatorModel's and VelocityTerms' fields in place of their own
_VELOCITY_SLOTS = 3 * (len(VelocityTerms._fields) - 2) + 2  # (its timestep and bias flag are scalars)
CONTEXT_SIZE = CONTROLS_AT + 3 * (len(ControlArrays._fields) - 2 + len(ActuatorModel._fields)) + _VELOCITY_SLOTS
FORCE, CONTROLS = 1, 2  # FLAGS bits


def stages_per_step(model: mujoco.MjModel) -> int:
    """Control callbacks per RK4 ``mj_step``: 4, none when actuation is disabled (MuJoCo skips it)."""
    return 0 if model.opt.disableflags & int(mujoco.mjtDisableBit.mjDSBL_ACTUATION) else 4


def python_context(ctx: np.ndarray, function_address: int) -> None:
    """Fill ``ctx`` so that the dispatcher calls the C-callable ``void(mp, dp, ctx)`` at ``function_address``
    (a ctypes callback running Python stage hooks)."""
    ctx[:] = 0
    ctx[STAGE_FUNCTION] = function_address


def reset_counters(ctx: np.ndarray) -> None:
    """Zero the stage, saturation and applied-controls counters of ``ctx``."""
    ctx[STAGES] = ctx[SATURATED] = ctx[APPLIES] = 0


def applies(ctx: np.ndarray) -> int:
    """Compiled stage controls applied since the counters were reset."""
    return int(ctx[APPLIES])
