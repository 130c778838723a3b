"""Compiled stage callback for RK4 substeps (private).

Under RK4, MuJoCo calls its control callback at each of the four stages of a step, and the
substep hooks' :meth:`~safe_joints.SubstepHook.apply` must run there, at the stage state. From
Python that costs a round trip per stage. When the hooks' stage work is of the kinds this module
knows (see :meth:`~safe_joints.SubstepHook.compiled_stage`):

* ``("force", accel, force, added)``: add the generalised force ``(M(q) + diag(damping)) accel``
  to ``qfrc_applied``, replacing the previous stage's contribution (``added``);
* ``("controls", controller)``: the :class:`~safe_joints.controller.AccelerationController`'s
  :func:`~safe_joints._mjc.substep_controls`;

:func:`simulate` installs one compiled function as MuJoCo's control callback instead. It reads the
arrays from :data:`CONTEXT`, a fixed buffer of addresses filled before the step, and does the same
arithmetic as the Python hooks (``tests/test_rk4_compiled.py`` checks the trajectories agree).
"""

from __future__ import annotations

import ctypes
import warnings
from typing import Any

import mujoco
import numpy as np
from numba import carray, cfunc, njit, types

from . import _mjc, _mjlib
from ._arrays import ControlArrays
from ._mjlib import f64_pointer as _f64
from ._mjlib import i32_pointer as _i32
from ._mjlib import i64_pointer as _i64
from .actuators import ActuatorModel

# Slots of CONTEXT: a header of sizes and flags, the disturbance force's arrays, then the address of
# every ControlArrays field in field order (the nested ActuatorModel's fields after them).
(_DATA, _NV, _N, _NU, _NQ, _FLAGS, _SATURATED, _APPLIES, _NO_ISLAND_AT, _N_OTHERS, _W, _W_FORCE, _W_ADDED,
 _W_DAMPING, _N_TREE) = range(15)
_ARRAYS = 15
_QFRC_APPLIED = _ARRAYS + ControlArrays._fields.index("qfrc_applied")
_ACTUATORS = _ARRAYS + len(ControlArrays._fields)
CONTEXT = np.zeros(_ACTUATORS + len(ActuatorModel._fields), dtype=np.int64)  # lives as long as the module
_CONTROLS, _FORCE = 1, 2
_GLOBAL = ctypes.c_void_p.in_dll(_mjlib._LIB, "mjcb_control")
_CALLBACK: Any = None
_FAILED = False


@njit(**_mjlib._JIT)
def replace_accel_force(mp, dp, accel, damping, force, added, qfrc_applied):
    """``qfrc_applied += f - added; added = f`` for ``f = M(q) accel + damping * accel`` (``(nv,)``)."""
    _mjlib.mj_mulM(mp, dp, force.ctypes.data, accel.ctypes.data)
    for i in range(force.shape[0]):
        force[i] += damping[i] * accel[i]
        qfrc_applied[i] += force[i] - added[i]
        added[i] = force[i]


@njit(**_mjlib._JIT)
def _actuator_model(ctx, n):
    """The :class:`~safe_joints.actuators.ActuatorModel` whose field addresses are in ``ctx[_ACTUATORS:]``
    (two intp arrays, then float64 arrays, all ``(n,)``)."""
    at = _ACTUATORS
    return ActuatorModel(
        carray(_i64(ctx[at + 0]), (n,)), carray(_i64(ctx[at + 1]), (n,)), carray(_f64(ctx[at + 2]), (n,)),
        carray(_f64(ctx[at + 3]), (n,)), carray(_f64(ctx[at + 4]), (n,)), carray(_f64(ctx[at + 5]), (n,)),
        carray(_f64(ctx[at + 6]), (n,)), carray(_f64(ctx[at + 7]), (n,)), carray(_f64(ctx[at + 8]), (n,)),
        carray(_f64(ctx[at + 9]), (n,)), carray(_f64(ctx[at + 10]), (n,)), carray(_f64(ctx[at + 11]), (n,)),
        carray(_f64(ctx[at + 12]), (n,)), carray(_f64(ctx[at + 13]), (n,)), carray(_f64(ctx[at + 14]), (n,)))


@njit(**_mjlib._JIT)
def _control_arrays(ctx, nv, n, nq, nu):
    """The :class:`ControlArrays` whose field addresses are in ``ctx[_ARRAYS:]``."""
    at = _ARRAYS
    return ControlArrays(
        carray(_f64(ctx[at + 0]), (nv,)), carray(_f64(ctx[at + 1]), (nv,)), carray(_i64(ctx[at + 2]), (n,)),
        carray(_i64(ctx[at + 3]), (ctx[_N_TREE],)), carray(_i64(ctx[at + 4]), (ctx[_N_OTHERS],)),
        carray(_i64(ctx[at + 5]), (n,)), carray(_i64(ctx[at + 6]), (n,)), _actuator_model(ctx, n),
        carray(_f64(ctx[at + 8]), (2, n)), carray(_f64(ctx[at + 9]), (nv,)), carray(_f64(ctx[at + 10]), (4, nv)),
        carray(_f64(ctx[at + 11]), (nv, nv)), carray(_f64(ctx[at + 12]), (n,)), carray(_f64(ctx[at + 13]), (nq,)),
        carray(_f64(ctx[at + 14]), (nv,)), carray(_f64(ctx[at + 15]), (nv,)), carray(_f64(ctx[at + 16]), (nv,)),
        carray(_f64(ctx[at + 17]), (nv,)), carray(_f64(ctx[at + 18]), (nv,)), carray(_f64(ctx[at + 19]), (nv,)),
        carray(_f64(ctx[at + 20]), (nv,)), carray(_f64(ctx[at + 21]), (nv,)), carray(_f64(ctx[at + 22]), (nu,)))


def _compile() -> Any:
    ctx_addr = int(CONTEXT.ctypes.data)
    size = CONTEXT.shape[0]
    offsets = np.array(_mjc.OFFSETS, dtype=np.intp)
    substep_controls, island_of = _mjc.substep_controls, _mjc.island_of

    @cfunc(types.void(types.int64, types.int64), error_model="numpy")
    def callback(mp, dp):
        ctx = carray(_i64(ctx_addr), (size,))
        if ctx[_DATA] != dp:  # another model stepping while the callback is installed
            return
        nv, n, nu, nq, flags = ctx[_NV], ctx[_N], ctx[_NU], ctx[_NQ], ctx[_FLAGS]
        if flags & _FORCE:
            replace_accel_force(mp, dp, carray(_f64(ctx[_W]), (nv,)), carray(_f64(ctx[_W_DAMPING]), (nv,)),
                                carray(_f64(ctx[_W_FORCE]), (nv,)), carray(_f64(ctx[_W_ADDED]), (nv,)),
                                carray(_f64(ctx[_QFRC_APPLIED]), (nv,)))
        if flags & _CONTROLS:
            island = island_of(dp, offsets, carray(_i32(ctx[_NO_ISLAND_AT]), (nv,)))
            if substep_controls(mp, dp, _control_arrays(ctx, nv, n, nq, nu), island):
                ctx[_SATURATED] = 1
            ctx[_APPLIES] += 1

    return callback


def _callback() -> Any:
    """The compiled callback, compiled on first use; None if that failed (then Python stages run)."""
    global _CALLBACK, _FAILED
    if _CALLBACK is None and not _FAILED and _mjc.OFFSETS is not None:
        try:
            _CALLBACK = _compile()
        except Exception as exc:  # pragma: no cover - depends on the numba/llvm build
            _FAILED = True
            warnings.warn(f"compiled RK4 stages unavailable, the hooks run from Python: {exc}", stacklevel=2)
    return _CALLBACK


def available() -> bool:
    """Whether the compiled callback can run here (it needs :data:`safe_joints._mjc.OFFSETS`)."""
    return _callback() is not None


def _address(a: np.ndarray) -> int:
    return int(a.ctypes.data)


def _array_addresses(arrays: ControlArrays) -> np.ndarray:
    """The addresses of every ``ControlArrays`` field and of its ``ActuatorModel``'s fields, in
    ``CONTEXT`` order from ``_ARRAYS`` on."""
    slots = np.zeros(CONTEXT.shape[0] - _ARRAYS, dtype=np.int64)
    for k, a in enumerate(arrays):
        if isinstance(a, np.ndarray):
            slots[k] = _address(a)
    for k, a in enumerate(arrays.actuators):
        slots[_ACTUATORS - _ARRAYS + k] = _address(a)
    return slots


def simulate(model: mujoco.MjModel, data: mujoco.MjData, hooks: tuple, force: tuple | None, controller: Any,
             n_frames: int) -> None:
    """``n_frames`` RK4 substeps with the compiled stage callback doing ``force`` / ``controller``'s work;
    the hooks' :meth:`begin_substep` (before the step, on its start state) and :meth:`end_substep`
    run from Python."""
    callback = _callback()
    ctx = CONTEXT
    ctx[:] = 0
    ctx[_DATA], ctx[_NV], ctx[_NU], ctx[_NQ] = data._address, model.nv, model.nu, model.nq
    no_island = np.full(model.nv, -1, dtype=np.int32)
    keep: list = [no_island]  # arrays whose addresses are in the context stay referenced until the step ends
    ctx[_NO_ISLAND_AT] = _address(no_island)
    ctx[_QFRC_APPLIED] = _address(data.qfrc_applied)
    if force is not None:  # (accel, force, added, damping), each (nv,)
        for slot, a in zip((_W, _W_FORCE, _W_ADDED, _W_DAMPING), force):
            ctx[slot] = _address(a)
        keep.append(force)
        ctx[_FLAGS] |= _FORCE
    if controller is not None:
        arrays = controller.arrays
        # the controller's arrays do not move: their addresses are computed once (ctypes.data costs
        # ~1 µs per array) and checked on the first one (a copied controller has new arrays)
        slots = controller.__dict__.get("_rk4_addresses")
        if slots is None or slots[0] != _address(arrays.accel):
            slots = controller._rk4_addresses = (_address(arrays.accel), _array_addresses(arrays))
        ctx[_ARRAYS:] = slots[1]
        ctx[_N], ctx[_N_OTHERS], ctx[_N_TREE] = arrays.dofs.shape[0], arrays.others.shape[0], arrays.tree.shape[0]
        ctx[_APPLIES] = controller._applies
        keep.append(arrays)
        ctx[_FLAGS] |= _CONTROLS
    previous = _GLOBAL.value
    _GLOBAL.value = callback.address
    try:
        for k in range(n_frames):
            for hook in hooks:
                hook.begin_substep(model, data, k)
            mujoco.mj_step(model, data)
            if controller is not None:
                controller._applies = int(ctx[_APPLIES])
                controller.saturated |= bool(ctx[_SATURATED])
            for hook in hooks:
                hook.end_substep(model, data, k)
    finally:
        _GLOBAL.value = previous
        ctx[_DATA] = 0
        del keep
