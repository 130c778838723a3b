"""MuJoCo's control callback, shared by the whole process (private).

MuJoCo has one process-wide control callback, the C function pointer ``mjcb_control``. It is
called at the end of ``mj_step1`` (once per Euler/implicitfast substep, after the position and
velocity stages) and inside ``mj_forward`` (at each of the four stages of an RK4 ``mj_step``),
before the actuation is computed. Under RK4 it is the only way into the stages, so the substep
hooks' stage work must run from it. Swapping that pointer around every step loses a callback the
user installed (``mujoco.set_mjcb_control``) and races between threads.

Instead one compiled *dispatcher* is installed and stays installed. At every call it

1. calls the *foreign* callback it found in ``mjcb_control`` when it was installed (none, a C
   function, or the Python bindings' trampoline, which calls the Python object that
   ``mujoco.set_mjcb_control`` stored: ``mujoco.get_mjcb_control()`` still returns that object,
   since only the C pointer is replaced), before anything else;
2. looks the calling ``mjData`` address up in :data:`TABLE`, where an env registers its stage
   context (:mod:`safe_joints.engine.stages`) for the duration of a step, and calls that context's stage
   function (compiled stage work, or a ctypes callback running Python hooks).

:func:`install` runs at the start of every step of a hooked env: a pointer compare; when
``mjcb_control`` no longer points at the dispatcher (the user called ``set_mjcb_control`` after
it was installed) the new pointer becomes the foreign callback and the dispatcher is installed
again. Envs of several threads step concurrently: each thread's MuJoCo calls carry its own
``mjData`` address, so each finds its own context.
"""

from __future__ import annotations

import threading
import weakref
from typing import Any

import numpy as np
from numba import carray, cfunc, types
from numba.extending import intrinsic

from . import context as _context
from . import mjlib as _mjlib

__all__ = ["Registration", "install"]

MAX_ENVS = 4096  # registered contexts of one process (a slot is freed when its SubstepLoop is collected)
_FOREIGN, _COUNT = 0, 1
HEADER = np.zeros(2, dtype=np.int64)  # foreign callback address, slots in use (high-water mark)
TABLE = np.zeros((MAX_ENVS, 2), dtype=np.int64)  # (mjData address or 0, context address) per slot
_LOCK = threading.Lock()
_FREE: list[int] = []
_DISPATCHER: Any = None
_ADDRESS = [0]  # the dispatcher's address once compiled (read at every step by install)


@intrinsic
def _call_stage(typingctx, fn, mp, dp, at):
    """Call the C function ``void fn(int64 mp, int64 dp, int64 context)`` at address ``fn``."""
    from llvmlite import ir

    def codegen(context, builder, signature, args):
        i64 = ir.IntType(64)
        target = builder.inttoptr(args[0], ir.FunctionType(ir.VoidType(), [i64, i64, i64]).as_pointer())
        builder.call(target, list(args[1:]))
        return context.get_dummy_value()
    return types.void(types.int64, types.int64, types.int64, types.int64), codegen


def _compile() -> Any:
    header_at, table_at = HEADER.ctypes.data, TABLE.ctypes.data
    stages_slot, function_slot, size = _context.STAGES, _context.STAGE_FUNCTION, _context.CONTEXT_SIZE
    call_control = _mjlib.call_control
    i64 = _mjlib.i64_pointer

    # not cached (safe_joints.core.jit): the table addresses are this process's, baked into the code (~0.3 s)
    @cfunc(types.void(types.int64, types.int64), error_model="numpy")
    def dispatcher(mp, dp):
        header = carray(i64(header_at), (2,))
        foreign = header[_FOREIGN]
        if foreign != 0:
            call_control(foreign, mp, dp)
        table = carray(i64(table_at), (MAX_ENVS, 2))
        for i in range(header[_COUNT]):
            if table[i, 0] == dp:
                at = table[i, 1]
                ctx = carray(i64(at), (size,))
                ctx[stages_slot] += 1
                if ctx[function_slot] != 0:
                    _call_stage(ctx[function_slot], mp, dp, at)
                return

    return dispatcher


def dispatcher_address() -> int:
    """Address of the compiled dispatcher (compiled on first call): what ``mjcb_control`` points at."""
    global _DISPATCHER
    if _DISPATCHER is None:
        with _LOCK:
            if _DISPATCHER is None:
                _DISPATCHER = _compile()
                _ADDRESS[0] = _DISPATCHER.address
    return _DISPATCHER.address


def install() -> None:
    """Make the dispatcher MuJoCo's control callback, adopting whatever was there as the foreign one."""
    address = _ADDRESS[0] or dispatcher_address()
    pointer = _mjlib.CONTROL_CALLBACK
    if pointer.value != address:
        with _LOCK:
            current = pointer.value
            if current != address:
                HEADER[_FOREIGN] = current or 0
                pointer.value = address


def foreign() -> int:
    """Address of the foreign callback the dispatcher calls first (0: none)."""
    return int(HEADER[_FOREIGN])


def _free(slot: int) -> None:
    with _LOCK:
        TABLE[slot] = 0
        _FREE.append(slot)


class Registration:
    """One env's slot in :data:`TABLE` with its context (``(CONTEXT_SIZE,)`` int64), for the life of ``owner``."""

    def __init__(self, owner: object) -> None:
        from ..core.errors import UnsupportedEnvError

        self.context = np.zeros(_context.CONTEXT_SIZE, dtype=np.int64)
        with _LOCK:
            if _FREE:
                slot = _FREE.pop()
            elif HEADER[_COUNT] < MAX_ENVS:
                slot = int(HEADER[_COUNT])
                HEADER[_COUNT] += 1
            else:
                raise UnsupportedEnvError(f"the number of live RK4 envs with substep hooks in one process must be at "
                                          f"most {MAX_ENVS}. Got: one more")
        self.slot = slot
        TABLE[slot, 1] = self.context.ctypes.data
        context = self.context  # kept alive by the finalizer until the slot is freed
        weakref.finalize(owner, _free_with, slot, context)

    def enter(self, data_address: int) -> None:
        """Route the dispatcher's calls for ``data_address`` to this context (until :meth:`leave`)."""
        TABLE[self.slot, 0] = data_address

    def leave(self) -> None:
        """Stop routing the dispatcher's calls to this context."""
        TABLE[self.slot, 0] = 0

    @property
    def entry(self) -> int:
        """Address of this slot's mjData field in the table (compiled loops write it themselves)."""
        return TABLE.ctypes.data + TABLE.strides[0] * self.slot


def _free_with(slot: int, context: np.ndarray) -> None:
    del context
    _free(slot)
