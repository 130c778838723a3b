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

# Slots of CONTEXT: a header of sizes and flags, the disturbance force's arrays, then the address of
# every ControlArrays field in field order.
(_DATA, _NV, _N, _NU, _NQ, _FLAGS, _SATURATED, _APPLIES, _NO_ISLAND_AT, _N_OTHERS, _W, _W_FORCE, _W_ADDED,
 _W_DAMPING) = range(14)
_ARRAYS = 14
_QFRC_APPLIED = _ARRAYS + ControlArrays._fields.index("qfrc_applied")
CONTEXT = np.zeros(_ARRAYS + len(ControlArrays._fields), dtype=np.int64)  # lives as long as the module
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
def _control_arrays(ctx, nv, n, nq, nu):
    """The :class:`ControlArrays` whose field addresses are in ``ctx[_ARRAYS:]``."""
    at = _ARRAYS
    return ControlArrays(
        carray(_f64(ctx[at + 0]), (nv,)), carray(_f64(ctx[at + 1]), (n,)), carray(_f64(ctx[at + 2]), (n,)),
        carray(_i64(ctx[at + 3]), (n,)), carray(_i64(ctx[at + 4]), (ctx[_N_OTHERS],)),
        carray(_i64(ctx[at + 5]), (n,)), carray(_i64(ctx[at + 6]), (n,)), carray(_f64(ctx[at + 7]), (n,)),
        carray(_f64(ctx[at + 8]), (n,)), carray(_f64(ctx[at + 9]), (n,)), carray(_f64(ctx[at + 10]), (2, n)),
        carray(_f64(ctx[at + 11]), (nv,)), carray(_f64(ctx[at + 12]), (4, nv)), carray(_f64(ctx[at + 13]), (n,)),
        carray(_f64(ctx[at + 14]), (nq,)), carray(_f64(ctx[at + 15]), (nv,)), carray(_f64(ctx[at + 16]), (nv,)),
        carray(_f64(ctx[at + 17]), (nv,)), carray(_f64(ctx[at + 18]), (nv,)), carray(_f64(ctx[at + 19]), (nv,)),
        carray(_f64(ctx[at + 20]), (nv,)), carray(_f64(ctx[at + 21]), (nu,)))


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
        for k, a in enumerate(arrays):
            ctx[_ARRAYS + k] = _address(a)
        ctx[_N], ctx[_N_OTHERS] = arrays.dofs.shape[0], arrays.others.shape[0]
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
