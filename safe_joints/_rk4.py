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
from llvmlite import ir
from numba import carray, cfunc, njit, types
from numba.extending import intrinsic

from . import _mjc

(_DATA, _NV, _N, _NU, _FLAGS, _SATURATED, _APPLIES, _NO_ISLAND_AT, _N_OTHERS, _ACCEL, _DAMPED, _DAMPING, _DOFS,
 _OTHERS, _ACTS, _INV_GAIN, _LO, _HI, _BIAS, _PASSIVE, _CFORCE, _QACC, _QFRC_CONSTRAINT, _QFRC_APPLIED, _WORK, _BOUNDS,
 _CTRL, _CTRL_SUM, _W, _W_FORCE, _W_ADDED, _W_DAMPING) = range(32)
_CONTROLLER_SLOTS = (_ACCEL, _DAMPED, _DAMPING, _DOFS, _OTHERS, _ACTS, _INV_GAIN, _LO, _HI, _BIAS, _PASSIVE, _CFORCE,
                     _QACC, _QFRC_CONSTRAINT, _QFRC_APPLIED, _WORK, _BOUNDS)  # the order of controller._args
CONTEXT = np.zeros(32, dtype=np.int64)  # addresses and sizes; lives as long as the module
_CONTROLS, _FORCE = 1, 2
_GLOBAL = ctypes.c_void_p.in_dll(_mjc._LIB, "mjcb_control")
_CALLBACK: Any = None
_FAILED = False


@intrinsic
def _f64(typingctx, addr):
    def codegen(context, builder, signature, args):
        return builder.inttoptr(args[0], ir.DoubleType().as_pointer())
    return types.CPointer(types.float64)(types.int64), codegen


@intrinsic
def _i64(typingctx, addr):
    def codegen(context, builder, signature, args):
        return builder.inttoptr(args[0], ir.IntType(64).as_pointer())
    return types.CPointer(types.int64)(types.int64), codegen


@intrinsic
def _i32(typingctx, addr):
    def codegen(context, builder, signature, args):
        return builder.inttoptr(args[0], ir.IntType(32).as_pointer())
    return types.CPointer(types.int32)(types.int64), codegen


@njit(**_mjc._JIT)
def replace_accel_force(mp, dp, accel, damping, force, added, qfrc_applied):
    """``qfrc_applied += f - added; added = f`` for ``f = M(q) accel + damping * accel`` (``(nv,)``)."""
    _mjc.mj_mulM(mp, dp, force.ctypes.data, accel.ctypes.data)
    for i in range(force.shape[0]):
        force[i] += damping[i] * accel[i]
        qfrc_applied[i] += force[i] - added[i]
        added[i] = force[i]


def _compile() -> Any:
    ctx_addr = int(CONTEXT.ctypes.data)
    nisland_off, island_ptr_off = _mjc.OFFSETS[1], _mjc.OFFSETS[2]
    substep_controls = _mjc.substep_controls
    load_i32, int32_pointer = _mjc._load_i32, _mjc._int32_pointer

    @cfunc(types.void(types.int64, types.int64), error_model="numpy")
    def callback(mp, dp):
        ctx = carray(_i64(ctx_addr), (32,))
        if ctx[_DATA] != dp:  # another model stepping while the callback is installed
            return
        nv, n, nu, flags = ctx[_NV], ctx[_N], ctx[_NU], ctx[_FLAGS]
        if flags & _FORCE:
            replace_accel_force(mp, dp, carray(_f64(ctx[_W]), (nv,)), carray(_f64(ctx[_W_DAMPING]), (nv,)),
                                carray(_f64(ctx[_W_FORCE]), (nv,)), carray(_f64(ctx[_W_ADDED]), (nv,)),
                                carray(_f64(ctx[_QFRC_APPLIED]), (nv,)))
        if flags & _CONTROLS:
            island = carray(_i32(ctx[_NO_ISLAND_AT]), (nv,))
            if load_i32(dp + nisland_off) > 0:
                island = carray(int32_pointer(dp + island_ptr_off), (nv,))
            if substep_controls(mp, dp, carray(_f64(ctx[_ACCEL]), (nv,)), carray(_f64(ctx[_DAMPED]), (n,)),
                                carray(_f64(ctx[_DAMPING]), (n,)), carray(_i64(ctx[_DOFS]), (n,)),
                                carray(_i64(ctx[_OTHERS]), (ctx[_N_OTHERS],)), carray(_i64(ctx[_ACTS]), (n,)),
                                carray(_f64(ctx[_INV_GAIN]), (n,)), carray(_f64(ctx[_LO]), (n,)),
                                carray(_f64(ctx[_HI]), (n,)), carray(_f64(ctx[_BIAS]), (nv,)),
                                carray(_f64(ctx[_PASSIVE]), (nv,)), carray(_f64(ctx[_CFORCE]), (nv,)),
                                carray(_f64(ctx[_QACC]), (nv,)), carray(_f64(ctx[_QFRC_CONSTRAINT]), (nv,)),
                                carray(_f64(ctx[_QFRC_APPLIED]), (nv,)), carray(_f64(ctx[_WORK]), (4, nv)),
                                carray(_f64(ctx[_BOUNDS]), (2, n)), island, carray(_f64(ctx[_CTRL]), (nu,)),
                                carray(_f64(ctx[_CTRL_SUM]), (n,))):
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
    ctx[_DATA], ctx[_NV], ctx[_NU] = data._address, model.nv, model.nu
    no_island = np.full(model.nv, -1, dtype=np.int32)
    keep = [no_island]  # arrays whose addresses are in the context stay referenced until the step ends
    ctx[_NO_ISLAND_AT] = _address(no_island)
    ctx[_QFRC_APPLIED] = _address(data.qfrc_applied)
    if force is not None:  # (accel, force, added, damping), each (nv,)
        for slot, a in zip((_W, _W_FORCE, _W_ADDED, _W_DAMPING), force):
            ctx[slot] = _address(a)
        keep.append(force)
        ctx[_FLAGS] |= _FORCE
    if controller is not None:
        for slot, a in zip(_CONTROLLER_SLOTS, controller._args):
            ctx[slot] = _address(a)
        ctx[_CTRL], ctx[_CTRL_SUM] = _address(controller._tail[0]), _address(controller._tail[1])
        ctx[_N], ctx[_N_OTHERS] = controller.sel.n, controller._others.shape[0]
        ctx[_APPLIES] = controller._applies
        keep.append(controller._args)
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
