"""MuJoCo's C library for numba-compiled code (private): function pointers, struct offsets, pointer loads.

Compiled kernels (:mod:`safe_joints._mjc`, :mod:`safe_joints._impact`, :mod:`safe_joints._stages`) call
MuJoCo's C functions through ctypes with the ``mjModel``/``mjData`` addresses, so a whole env step
runs without returning to Python. Everything they need from the library itself is here.
"""

from __future__ import annotations

import ctypes
import glob
import os

import mujoco
import numpy as np
from llvmlite import ir
from numba import types
from numba.extending import intrinsic


def _library() -> ctypes.CDLL:
    folder = os.path.dirname(mujoco.__file__)
    patterns = ("libmujoco.so*", "libmujoco*.dylib", "mujoco.dll")
    candidates = sorted(path for pattern in patterns for path in glob.glob(os.path.join(folder, pattern)))
    if not candidates:  # pragma: no cover - depends on the platform's wheel layout
        raise ImportError(f"the MuJoCo shared library must be next to the mujoco package. Got: none in {folder}")
    return ctypes.CDLL(candidates[0])


_LIB = _library()


def _function(name: str, nargs: int):
    f = getattr(_LIB, name)
    f.argtypes = [ctypes.c_size_t] * nargs  # pointers passed as integers (x86-64/arm64 ABI)
    f.restype = None
    return f


mj_step1 = _function("mj_step1", 2)
mj_step2 = _function("mj_step2", 2)
mj_mulM = _function("mj_mulM", 4)
mj_fullM = _function("mj_fullM", 3)  # (m, d, dst): the dense inertia, MuJoCo 4 signature
mj_solveM = _function("mj_solveM", 5)
mj_invConstraint = _function("mj_invConstraint", 2)
mj_fwdActuation = _function("mj_fwdActuation", 2)
mj_fwdAcceleration = _function("mj_fwdAcceleration", 2)
mj_fwdConstraint = _function("mj_fwdConstraint", 2)
mj_step = _function("mj_step", 2)
mj_fwdPosition = _function("mj_fwdPosition", 2)
mj_fwdVelocity = _function("mj_fwdVelocity", 2)
mj_rnePostConstraint = _function("mj_rnePostConstraint", 2)
mj_sensorPos = _function("mj_sensorPos", 2)
mj_sensorVel = _function("mj_sensorVel", 2)
mj_checkPos = _function("mj_checkPos", 2)
mj_checkVel = _function("mj_checkVel", 2)

# MuJoCo's process-wide control callback ``mjcb_control`` (a C function pointer, 0 when unset).
CONTROL_CALLBACK = ctypes.c_void_p.in_dll(_LIB, "mjcb_control")
CONTROL_CALLBACK_AT = ctypes.addressof(CONTROL_CALLBACK)  # compiled code reads the pointer there

# No on-disk cache: functions that call MuJoCo through ctypes cannot be cached by numba.
_JIT = dict(cache=False, nogil=True, error_model="numpy")


@intrinsic
def _load_i32(typingctx, addr):
    """The int32 stored at address ``addr``."""
    def codegen(context, builder, signature, args):
        return builder.load(builder.inttoptr(args[0], ir.IntType(32).as_pointer()))
    return types.int32(types.intp), codegen


@intrinsic
def _int32_pointer(typingctx, addr):
    """The int32* stored at address ``addr``."""
    def codegen(context, builder, signature, args):
        slot = builder.inttoptr(args[0], ir.IntType(32).as_pointer().as_pointer())
        return builder.load(slot)
    return types.CPointer(types.int32)(types.intp), codegen


def _find_offsets() -> tuple[int, int, int, int] | None:
    """Byte offsets in ``mjData`` of ``nefc``, ``nisland``, the ``dof_island`` pointer and ``time``.

    The compiled loop reads them to see, inside a substep, whether a controlled dof is in a
    constraint island. They are found on a probe model with a contact by searching the struct for
    known values, and verified; None (use the Python path) if anything does not match.
    """
    xml = """<mujoco><worldbody><geom type="plane" size="1 1 .1"/>
             <body pos="0 0 .09"><freejoint/><geom type="box" size=".1 .1 .1"/></body></worldbody></mujoco>"""
    try:
        model = mujoco.MjModel.from_xml_string(xml)
        data = mujoco.MjData(model)
        mujoco.mj_forward(model, data)
        if data.nisland < 1 or data.nefc < 1:
            return None
        saved, sentinel = data.time, 123456.789012345
        data.time = sentinel
        pattern = np.float64(sentinel).tobytes()
        time_off, base = None, 0
        while time_off is None and base < (1 << 22):
            chunk = ctypes.string_at(data._address + base, 4096 + 8)
            i = chunk.find(pattern)
            while i != -1 and (base + i) % 8:
                i = chunk.find(pattern, i + 1)
            time_off = None if i == -1 else base + i
            base += 4096
        data.time = saved
        if time_off is None:
            return None
        head = np.frombuffer(ctypes.string_at(data._address + time_off - 256, 256), dtype=np.int32)
        signature = np.array([data.ncon, data.ne, data.nf, data.nl, data.nefc], dtype=np.int32)
        hits = [k for k in range(len(head) - 5) if (head[k:k + 5] == signature).all()]
        if len(hits) != 1:
            return None
        nefc_off = time_off - 256 + 4 * (hits[0] + 4)
        nisland_off = nefc_off + 44
        if int(np.frombuffer(ctypes.string_at(data._address + nisland_off, 4), np.int32)[0]) != data.nisland:
            return None
        tail = np.frombuffer(ctypes.string_at(data._address + time_off, 1 << 16), dtype=np.uint64)
        ptr_hits = np.flatnonzero(tail == np.uint64(data.dof_island.ctypes.data))
        # The window can reach past the struct into heap memory that happens to hold the same address
        # (a numpy view of dof_island): keep the hits where two other MjData hold their own pointer too.
        others = [mujoco.MjData(model) for _ in range(2)]
        for other in others:
            mujoco.mj_forward(model, other)  # (the island arrays are laid out in the arena by the forward pass)
        verified = [time_off + 8 * int(k) for k in ptr_hits
                    if all(np.frombuffer(ctypes.string_at(o._address + time_off + 8 * int(k), 8), np.uint64)[0]
                           == np.uint64(o.dof_island.ctypes.data) for o in others)]
        if not verified:
            return None
        return nefc_off, nisland_off, verified[0], time_off
    except Exception:  # pragma: no cover - any surprise means: use the Python path
        return None


OFFSETS = _find_offsets()


def _typed_pointer(element: ir.Type, numba_type: types.Type, what: str):
    """An intrinsic that turns an address (an int64) into a ``numba_type*`` (LLVM ``element*``)."""
    def pointer(typingctx, addr):
        def codegen(context, builder, signature, args):
            return builder.inttoptr(args[0], element.as_pointer())
        return types.CPointer(numba_type)(types.int64), codegen
    pointer.__name__ = pointer.__qualname__ = f"{what}_pointer"
    pointer.__doc__ = f"``addr`` (an int64) as a pointer to {what} values."
    return intrinsic(pointer)


f64_pointer = _typed_pointer(ir.DoubleType(), types.float64, "f64")
i64_pointer = _typed_pointer(ir.IntType(64), types.int64, "i64")
i32_pointer = _typed_pointer(ir.IntType(32), types.int32, "i32")
u8_pointer = _typed_pointer(ir.IntType(8), types.uint8, "u8")  # raw bytes
bool_pointer = _typed_pointer(ir.IntType(8), types.boolean, "bool")  # numpy bools, one byte each


@intrinsic
def call_control(typingctx, fn, mp, dp):
    """Call the C function ``void fn(const mjModel*, mjData*)`` at address ``fn`` (an mjcb_control)."""
    def codegen(context, builder, signature, args):
        ptr = ir.IntType(8).as_pointer()
        fnty = ir.FunctionType(ir.VoidType(), [ptr, ptr])
        target = builder.inttoptr(args[0], fnty.as_pointer())
        builder.call(target, [builder.inttoptr(args[1], ptr), builder.inttoptr(args[2], ptr)])
        return context.get_dummy_value()
    return types.void(types.int64, types.int64, types.int64), codegen


@intrinsic
def load_f64(typingctx, addr):
    """The float64 stored at address ``addr`` (an int64)."""
    def codegen(context, builder, signature, args):
        return builder.load(builder.inttoptr(args[0], ir.DoubleType().as_pointer()))
    return types.float64(types.int64), codegen


