"""NamedTuples of arrays handed to compiled code as one int64 array of addresses (private).

Calling a numba function with a NamedTuple of many arrays costs tens of µs per call: numba types
every argument, then unboxes every array. The per-step kernels get their NamedTuples (e.g. a
:class:`~safe_joints.engine.stages.LoopPlan`, which nests a
:class:`~safe_joints.engine.arrays.ControlArrays`) as one *flat* int64 array instead: each array field as
``(address, rows, cols)``, each bool/int field as its value, each float field as the int64 with its
bits, nested NamedTuples in place.
:func:`layout` describes a live instance; :func:`builder` generates (once per layout) the numba
function that rebuilds the same NamedTuple from the flat array, views of the same memory, so
fields added to a NamedTuple need no edit here. The arrays must outlive every use of the flat array.
"""

from __future__ import annotations

import hashlib
import inspect
from types import FunctionType
from typing import Any

import numpy as np
from llvmlite import ir
from numba import carray, types
from numba.extending import intrinsic

from ..core.jit import is_cached
from ..core.jit import kernel as _kernel
from ..core.kernel_identity import class_identity, identity
from .mjlib import bool_pointer as _b8
from .mjlib import f64_pointer as _f64
from .mjlib import i32_pointer as _i32
from .mjlib import i64_pointer as _i64

__all__ = ["builder", "digest", "fill", "flat_call", "flatten", "layout", "rebound", "size"]

_POINTERS = {np.dtype(np.float64): "_f64", np.dtype(np.int64): "_i64", np.dtype(np.int32): "_i32",
             np.dtype(np.bool_): "_b8"}
_BUILDERS: dict[tuple, Any] = {}


@intrinsic
def _float_bits(typingctx, bits):
    """The float64 whose IEEE-754 bits are the int64 ``bits`` (how :func:`fill` stores a float)."""
    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], ir.DoubleType())
    return types.float64(types.int64), codegen


def layout(value: Any) -> tuple | None:
    """A hashable description of ``value``'s structure (NamedTuple types, array dtypes and ranks, scalar
    kinds); None when a field cannot be flattened (then call the kernel with the NamedTuple itself)."""
    if isinstance(value, np.ndarray):
        ok = value.dtype in _POINTERS and value.ndim in (1, 2) and value.flags.c_contiguous and value.flags.writeable
        return ("array", value.dtype.str, value.ndim) if ok else None
    if isinstance(value, (bool, np.bool_)):
        return ("bool",)
    if isinstance(value, (int, np.integer)):
        return ("int",)
    if isinstance(value, (float, np.floating)):
        return ("float",)
    if isinstance(value, tuple) and hasattr(value, "_fields"):
        fields = tuple(layout(v) for v in value)
        return None if None in fields else ("tuple", type(value), fields)
    return None


def size(shape: tuple) -> int:
    """Slots of the flat array of a value of layout ``shape``."""
    if shape[0] == "array":
        return 3
    if shape[0] == "tuple":
        return sum(size(f) for f in shape[2])
    return 1


def fill(flat: np.ndarray, value: Any, at: int = 0) -> int:
    """Write ``value`` into ``flat`` from slot ``at``; returns the next free slot."""
    if isinstance(value, np.ndarray):
        flat[at], flat[at + 1] = value.ctypes.data, value.shape[0]
        flat[at + 2] = value.shape[1] if value.ndim == 2 else 0
        return at + 3
    if isinstance(value, tuple):
        for v in value:
            at = fill(flat, v, at)
        return at
    flat[at] = np.float64(value).view(np.int64) if isinstance(value, (float, np.floating)) else int(value)
    return at + 1


def _source(shape: tuple, at: int, scope: dict) -> tuple[str, int]:
    kind = shape[0]
    if kind == "array":
        pointer = _POINTERS[np.dtype(shape[1])]
        dims = f"(flat[{at + 1}],)" if shape[2] == 1 else f"(flat[{at + 1}], flat[{at + 2}])"
        return f"carray({pointer}(flat[{at}]), {dims})", at + 3
    if kind == "bool":
        return f"flat[{at}] != 0", at + 1
    if kind == "int":
        return f"flat[{at}]", at + 1
    if kind == "float":
        return f"_float_bits(flat[{at}])", at + 1
    name = f"T{len(scope)}"
    scope[name] = shape[1]
    items = []
    for field in shape[2]:
        text, at = _source(field, at, scope)
        items.append(text)
    return f"{name}({', '.join(items)})", at


def _described(part: Any) -> Any:
    """``part`` (a layout, names) with each class replaced by its identity (NamedTuple fields included);
    raises LookupError when a class cannot be described."""
    if isinstance(part, type):
        described = class_identity(part)
        if described is None:
            raise LookupError(part)
        return described
    if isinstance(part, (tuple, list)):
        return tuple(_described(p) for p in part)
    return part


def digest(*parts: Any) -> str | None:
    """16 hex digits identifying ``parts`` (layouts, names, kernel identities) in every process: the name of
    code generated for them, hence of its on-disk cache entry (:mod:`safe_joints.core.jit`); None when a
    part cannot be described (a class whose source is unreadable): such code must not be cached."""
    try:
        return hashlib.sha256(repr(_described(parts)).encode()).hexdigest()[:16]
    except LookupError:
        return None


_UNNAMED = [0]


def _name(prefix: str, described: str | None) -> tuple[str, bool]:
    """A generated function's name and whether it may be cached (a digest, else a per-process number)."""
    if described is not None:
        return f"{prefix}_{described}", True
    _UNNAMED[0] += 1
    return f"{prefix}_local{_UNNAMED[0]}", False


def rebound(function: Any, prefix: str, described: str | None, **globals_: Any) -> tuple[Any, bool]:
    """``(copy, cached)``: a copy of the Python function ``function`` whose globals ``globals_`` are
    replaced (e.g. a kernel it calls), named ``<prefix>_<described>`` when ``described`` (a digest of
    what the replacements depend on) is given, else by a per-process number; ``cached``: whether code
    compiled from it may be cached on disk (only under a digest: the name is its cache entry)."""
    name, cached = _name(prefix, described)
    copy = FunctionType(function.__code__, dict(function.__globals__, **globals_), name)
    copy.__qualname__, copy.__doc__ = name, function.__doc__
    return copy, cached


def _generated(name: str, source: str, scope: dict) -> Any:
    """The function ``name`` defined by ``source`` in ``scope`` (as if in this module)."""
    scope["__name__"] = __name__  # its __module__: the cache's subfolder
    exec(compile(source, f"<{__name__}>", "exec"), scope)  # noqa: S102 - generated by this module
    return scope[name]


def builder(shape: tuple) -> Any:
    """The kernel ``build_<digest>(flat)`` returning the value of layout ``shape`` stored in ``flat``."""
    build = _BUILDERS.get(shape)
    if build is None:
        scope = {"carray": carray, "_float_bits": _float_bits, "_f64": _f64, "_i64": _i64, "_i32": _i32, "_b8": _b8}
        text, _ = _source(shape, 0, scope)
        name, cached = _name("build", digest(shape))
        # inlined into its callers: LLVM then drops the views a path does not use (the RK4 stage's free-space
        # controls read a third of the fields); called, the whole NamedTuple is built and returned (~0.2 µs)
        build = _BUILDERS[shape] = _kernel(inline="always", cached=cached)(
            _generated(name, f"def {name}(flat):\n    return {text}\n", scope))
    return build


_CALLS: dict[tuple, Any] = {}


def flat_call(kernel: Any, flat_argument: str, shape: tuple) -> Any:
    """A kernel with ``kernel``'s parameters calling ``kernel`` with its parameter named
    ``flat_argument`` rebuilt from a flat array (layout ``shape``) and the others passed through."""
    key = (kernel, flat_argument, shape)
    call = _CALLS.get(key)
    if call is None:
        names = list(inspect.signature(kernel.py_func).parameters)
        if flat_argument not in names:
            raise TypeError(f"flat_argument must be a parameter of {kernel.py_func.__name__}{tuple(names)}. "
                            f"Got: {flat_argument!r}")
        inner = [f"build({n})" if n == flat_argument else n for n in names]
        build = builder(shape)
        # cached only around a cached kernel whose dependencies are known (core.kernel_identity)
        known = is_cached(kernel) and is_cached(build) and (described := identity(kernel)) is not None
        name, cached = _name("call", digest(described, flat_argument, shape) if known else None)
        source = f"def {name}({', '.join(names)}):\n    return kernel({', '.join(inner)})\n"
        call = _CALLS[key] = _kernel(_generated(name, source, {"kernel": kernel, "build": build}), cached=cached)
    return call


def flatten(value: Any) -> tuple[tuple, np.ndarray] | None:
    """``(layout, flat array)`` of ``value``, or None when it cannot be flattened."""
    shape = layout(value)
    if shape is None:
        return None
    flat = np.zeros(size(shape), dtype=np.int64)
    fill(flat, value)
    return shape, flat
