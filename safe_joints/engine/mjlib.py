"""MuJoCo's C library for numba-compiled code (private): its functions by symbol, struct offsets, pointer loads.

Compiled kernels (:mod:`safe_joints.engine.inverse_dynamics`, :mod:`safe_joints.engine.impact_controls`,
:mod:`safe_joints.engine.stages`) call MuJoCo's C functions, declared by symbol, with the
``mjModel``/``mjData`` addresses, so a whole env step runs without returning to Python; the symbols
are resolved when the code is linked or loaded from the on-disk cache (:mod:`safe_joints.core.jit`).
Everything they need from the library itself is here.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import threading
from collections.abc import Iterator

import llvmlite.binding as llvm
import mujoco
import numpy as np
from llvmlite import ir
from numba import types
from numba.extending import intrinsic

from ..core.jit import mujoco_library_file
from .layout import mjdata_offsets


def _library_path() -> str:
    folder = os.path.dirname(mujoco.__file__)
    path = mujoco_library_file(folder)
    if path is None:  # pragma: no cover - depends on the platform's wheel layout
        raise ImportError(f"the MuJoCo shared library must be next to the mujoco package. Got: none in {folder}")
    return path


LIBRARY_PATH = _library_path()
_LIB = ctypes.CDLL(LIBRARY_PATH)  # the same library the bindings loaded (already mapped: a reference, no copy)
# Compiled code calls MuJoCo's functions by *symbol*, resolved when the code is linked or loaded from the
# cache: that needs the library's symbols visible to LLVM's JIT. Calls through ctypes function pointers
# would bake this process's addresses into the code, which numba then refuses to cache.
llvm.load_library_permanently(LIBRARY_PATH)

_POINTER = types.intp  # mjModel*, mjData*, mjtNum* passed as integers (same registers as pointers: x86-64, arm64)


def _function(name: str, nargs: int, *trailing: types.Type) -> types.ExternalFunction:
    """MuJoCo's ``void name(...)`` with ``nargs`` pointer arguments, then ``trailing`` ones, for compiled code."""
    return types.ExternalFunction(name, types.void(*([_POINTER] * nargs), *trailing))


mj_step1 = _function("mj_step1", 2)
mj_step2 = _function("mj_step2", 2)
mj_mulM = _function("mj_mulM", 4)
mj_fullM = _function("mj_fullM", 3)  # (m, d, dst): the dense inertia, MuJoCo 4 signature
mj_solveM = _function("mj_solveM", 4, types.intc)  # (m, d, x, y, int n)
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
# MuJoCo quirk: mjd_smooth_vel (d->qDeriv = d (qfrc_actuator + qfrc_passive [- qfrc_bias]) / d qvel, what
# mj_implicit factors) is exported by the library but not declared in its public header, nor bound in Python
mjd_smooth_vel = _function("mjd_smooth_vel", 2, types.intc)  # (m, d, int flg_bias)
_LIB.mjd_smooth_vel.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_int]
_LIB.mjd_smooth_vel.restype = None


def smooth_vel(model: mujoco.MjModel, data: mujoco.MjData, bias: bool) -> None:
    """``mjd_smooth_vel`` from Python: ``data.qDeriv`` at the state (and actuator forces) in ``data``;
    ``bias``: include the Coriolis/centrifugal term (``-d qfrc_bias / d qvel``), as ``implicit`` does."""
    _LIB.mjd_smooth_vel(model._address, data._address, int(bias))

# MuJoCo's process-wide control callback ``mjcb_control`` (a C function pointer, 0 when unset), for Python.
CONTROL_CALLBACK = ctypes.c_void_p.in_dll(_LIB, "mjcb_control")


@intrinsic
def control_callback(typingctx):
    """The current value of MuJoCo's ``mjcb_control`` (a function address, 0 when unset), read through
    the library's symbol like the functions above (an address read in Python would be baked in)."""
    def codegen(context, builder, signature, args):
        pointer = ir.IntType(8).as_pointer()
        module = builder.module
        try:
            slot = module.get_global("mjcb_control")
        except KeyError:
            slot = ir.GlobalVariable(module, pointer, "mjcb_control")  # a declaration: defined by libmujoco
            slot.linkage = "external"
        return builder.ptrtoint(builder.load(slot), ir.IntType(64))
    return types.int64(), codegen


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


# Probe model for the offsets: three boxes that can rest on the floor (one constraint island each when
# they do) and one that never touches anything, so that the number of islands differs from every
# other count in mjData's header (trees awake, bodies awake, contacts, constraints...).
_PROBE_XML = """<mujoco><option gravity="0 0 0"/><worldbody><geom type="plane" size="5 5 .1"/>
  <body pos="0 0 .09"><freejoint/><geom type="box" size=".1 .1 .1"/></body>
  <body pos="1 0 .09"><freejoint/><geom type="box" size=".1 .1 .1"/></body>
  <body pos="2 0 .09"><freejoint/><geom type="box" size=".1 .1 .1"/></body>
  <body pos="3 0 3"><freejoint/><geom type="box" size=".1 .1 .1"/></body></worldbody></mujoco>"""


def _bytes(data: mujoco.MjData, offset: int, size: int) -> bytes:
    return ctypes.string_at(data._address + offset, size)


def _probe_datas(model: mujoco.MjModel) -> list[mujoco.MjData]:
    """Forwarded MjData of the probe model with 1, 2 and 3 boxes on the floor (the others lifted)."""
    datas = []
    for on_floor in (1, 2, 3):
        data = mujoco.MjData(model)
        for box in range(on_floor, 3):
            data.qpos[7 * box + 2] = 1.0  # lifted: no contact, no island
        mujoco.mj_forward(model, data)
        datas.append(data)
    return datas


def _find_pointer(datas: list[mujoco.MjData], start: int, limit: int = 8192) -> int | None:
    """Offset of the ``dof_island`` pointer: the first 8-byte word from ``start`` that holds each data's own
    ``dof_island`` address. Read 512 bytes at a time, stopping at the first match (about 1 kB after
    ``time`` in MuJoCo 4.x), never more than ``limit`` bytes: reading far past the struct's end could
    leave its memory mapping, a crash no exception handler sees."""
    for base in range(start, start + limit, 512):
        words = np.frombuffer(_bytes(datas[0], base, 512), dtype=np.uint64)
        for k in np.flatnonzero(words == np.uint64(datas[0].dof_island.ctypes.data)):
            at = base + 8 * int(k)
            if all(np.frombuffer(_bytes(o, at, 8), np.uint64)[0] == np.uint64(o.dof_island.ctypes.data)
                   for o in datas[1:]):
                return at
    return None


def _find_offsets(datas: list[mujoco.MjData] | None = None) -> tuple[int, int, int, int] | None:
    """Byte offsets in ``mjData`` of ``nefc``, ``nisland``, the ``dof_island`` pointer and ``time``.

    The compiled loop reads them to see, inside a substep, whether a controlled dof is in a
    constraint island. The header's layout changes between MuJoCo releases (4.1 added
    ``nefmconK`` among the effective-metric sizes between ``nefc`` and ``nisland``, which moved
    ``nisland`` from ``nefc + 44`` to ``nefc + 48``), so nothing is assumed but the order
    ``ncon, ne, nf, nl, nefc`` and that the counts lie before ``time``: each field is found on probe
    data by searching the struct for its known values, and kept only where it is the single match
    on all probes (with different values); None (use the Python path) if anything does not match.
    """
    try:
        if datas is None:
            datas = _probe_datas(mujoco.MjModel.from_xml_string(_PROBE_XML))
        if [d.nisland for d in datas] != [1, 2, 3] or min(d.nefc for d in datas) < 1:
            return None
        data = datas[0]
        saved, sentinel = data.time, 123456.789012345
        data.time = sentinel
        pattern = np.float64(sentinel).tobytes()
        time_off, base = None, 0
        while time_off is None and base < (1 << 22):
            chunk = _bytes(data, base, 4096 + 8)
            i = chunk.find(pattern)
            while i != -1 and (base + i) % 8:
                i = chunk.find(pattern, i + 1)
            time_off = None if i == -1 else base + i
            base += 4096
        data.time = saved
        if time_off is None or any(_bytes(d, time_off, 8) != np.float64(d.time).tobytes() for d in datas[1:]):
            return None
        window = 512  # bytes before `time` searched: the 26 int fields from ncon on, and the solver statistics
        heads = [np.frombuffer(_bytes(d, time_off - window, window), dtype=np.int32) for d in datas]

        def single_match(values: list[np.ndarray]) -> int | None:
            width = len(values[0])
            hits = [k for k in range(window // 4 - width + 1)
                    if all((head[k:k + width] == v).all() for head, v in zip(heads, values))]
            return time_off - window + 4 * hits[0] if len(hits) == 1 else None

        counts = single_match([np.array([d.ncon, d.ne, d.nf, d.nl, d.nefc], np.int32) for d in datas])
        nisland_off = single_match([np.array([d.nisland], np.int32) for d in datas])
        if counts is None or nisland_off is None or not counts < nisland_off < time_off:
            return None
        nefc_off = counts + 16
        island_off = _find_pointer(datas, time_off)
        if island_off is None:
            return None
        return nefc_off, nisland_off, island_off, time_off
    except Exception:  # pragma: no cover - any surprise means: use the Python path
        return None


_SUSPEND_LOCK = threading.RLock()


@contextlib.contextmanager
def control_callback_suspended() -> Iterator[None]:
    """Run the block with no *Python* ``mjcb_control`` installed, and put it back afterwards.

    MuJoCo calls the process-wide control callback while it compiles a model (``MjModel.from_xml_*``
    runs forward dynamics to set constants): a Python callable installed with
    ``mujoco.set_mjcb_control`` is then called on a model the bindings have not wrapped yet, and the
    compile fails with ``ValueError: ... Python exception raised``. The envs of this project compile
    inside this block; wrap Gymnasium's own ``gym.make("Pusher-v5")`` and the like in it when such a
    callback is installed. A C callback (ctypes, the project's dispatcher) is left in place: it gets raw
    pointers and compiles fine. While the block runs, other threads' steps see no Python callback.
    """
    with _SUSPEND_LOCK:
        callback = mujoco.get_mjcb_control()
        python = callback is not None and not isinstance(callback, ctypes._CFuncPtr)
        if python:
            mujoco.set_mjcb_control(None)
        try:
            yield
        finally:
            if python and mujoco.get_mjcb_control() is None:  # (unless the block installed another one)
                mujoco.set_mjcb_control(callback)


def _verified(offsets: tuple[int, int, int, int] | None,
              datas: list[mujoco.MjData]) -> tuple[int, int, int, int] | None:
    """``offsets`` (nefc, nisland, dof_island, time) if they read those fields of every probe data."""
    if offsets is None:
        return None
    try:
        nefc_off, nisland_off, island_off, time_off = offsets
        for k, d in enumerate(datas):
            d.time = 0.5 + k
            if (np.frombuffer(_bytes(d, nefc_off, 4), np.int32)[0] != d.nefc
                    or np.frombuffer(_bytes(d, nisland_off, 4), np.int32)[0] != d.nisland
                    or np.frombuffer(_bytes(d, island_off, 8), np.uint64)[0] != np.uint64(d.dof_island.ctypes.data)
                    or np.frombuffer(_bytes(d, time_off, 8), np.float64)[0] != d.time):
                return None
        return offsets
    except Exception:  # pragma: no cover - any surprise means: not these offsets
        return None


def _offsets() -> tuple[tuple[int, int, int, int] | None, str]:
    """The mjData offsets and where they came from: MuJoCo's own field list (:mod:`.layout`), checked on
    probe data; else the search of :func:`_find_offsets`; else none (the Python path)."""
    try:
        datas = _probe_datas(mujoco.MjModel.from_xml_string(_PROBE_XML))  # one probe for both ways
    except Exception:  # pragma: no cover - any surprise means: use the Python path
        return None, "none"
    computed = mjdata_offsets()
    if _verified(computed, datas) is not None:
        return tuple(computed), "introspect"
    searched = _find_offsets(datas)
    return (searched, "probe") if searched is not None else (None, "none")


with control_callback_suspended():  # the probes compile and step their own models
    OFFSETS, OFFSETS_SOURCE = _offsets()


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


