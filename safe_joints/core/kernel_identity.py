"""What a kernel's compiled code depends on, as one digest: the name of code generated for it (private).

Code generated around a kernel from outside the package (a disturbance's ``sample`` kernel bound into
the substep loop, :mod:`safe_joints.engine.stages`; a user's kernel behind a flat call) is cached on
disk under a name made from the kernel's *identity* (:mod:`safe_joints.core.jit`: the cache key covers
the package's own sources, not the kernel's). The identity hashes every source file the compiled code
can come from: the kernel's module, and transitively the modules of the kernels, intrinsics and
classes it reads as globals (the NamedTuple classes with their field names), with the values of the
plain constants it reads. A kernel that reads anything else (closure variables, objects of other
types, modules outside numpy/math/numba) has no identity: code generated for it compiles in every
process. An edit to any of those files is a new name, hence a new cache entry, in the next process.
"""

from __future__ import annotations

import hashlib
import sys
import types
from typing import Any

import numpy as np

__all__ = ["class_identity", "identity"]

_PACKAGE = __name__.split(".")[0]  # "safe_joints": its sources are in the cache key already
_STABLE_MODULES = ("numpy", "math", "cmath", "numba", "llvmlite")  # versions in the cache key
_MAX_DEPTH = 32


def _module_file(module_name: str) -> bytes | None:
    module = sys.modules.get(module_name)
    path = getattr(module, "__file__", None)
    if not path:
        return None
    try:
        with open(path, "rb") as f:
            return f.read()
    except OSError:
        return None


def _stable(module_name: str) -> bool:
    return module_name.split(".")[0] in (_PACKAGE, *_STABLE_MODULES)


def class_identity(cls: type) -> tuple | None:
    """A class's module, qualified name and fields (a NamedTuple's ``_fields``), with its module's source
    when it is not the package's; None when that source cannot be read."""
    parts: tuple = (cls.__module__, cls.__qualname__, getattr(cls, "_fields", None))
    if _stable(cls.__module__):
        return parts
    source = _module_file(cls.__module__)
    return None if source is None else (*parts, hashlib.sha256(source).hexdigest())


def _value(value: Any) -> Any:
    """What a constant global contributes (None: not a constant this digest can describe)."""
    if value is None or isinstance(value, (bool, int, float, complex, str, bytes)):
        return repr(value)
    if isinstance(value, np.ndarray):
        return (value.dtype.str, value.shape, hashlib.sha256(np.ascontiguousarray(value).tobytes()).hexdigest())
    if isinstance(value, tuple):
        items = [_value(v) for v in value]
        return None if None in items else tuple(items)
    return None


def _function_of(value: Any) -> Any:
    """The Python function behind a numba dispatcher or intrinsic, or ``value`` if it is one; else None."""
    for attribute in ("py_func", "_defn"):
        inner = getattr(value, attribute, None)
        if isinstance(inner, types.FunctionType):
            return inner
    return value if isinstance(value, types.FunctionType) else None


def _walk(function: types.FunctionType, seen: set, out: list, depth: int) -> bool:
    if function in seen:
        return True
    if depth > _MAX_DEPTH or function.__closure__:
        return False
    seen.add(function)
    module = function.__module__ or ""
    if module.split(".")[0] == _PACKAGE:  # the package's own code: the cache key covers it
        out.append((module, function.__qualname__))
        return True
    if not _stable(module):
        source = _module_file(module)
        if source is None:
            return False
        out.append((module, hashlib.sha256(source).hexdigest()))
    out.append((module, function.__qualname__))
    names = set(function.__code__.co_names)
    for const in function.__code__.co_consts:  # nested code objects (comprehensions)
        if isinstance(const, types.CodeType):
            names |= set(const.co_names)
    for name in sorted(names & set(function.__globals__)):
        value = function.__globals__[name]
        if isinstance(value, types.ModuleType):
            if not _stable(value.__name__):
                return False
            continue
        inner = _function_of(value)
        if inner is not None:
            if not _walk(inner, seen, out, depth + 1):
                return False
            continue
        if isinstance(value, type):
            described = class_identity(value)
            if described is None:
                return False
            out.append((name, described))
            continue
        if type(value).__module__.startswith("numba.core.types"):  # e.g. an ExternalFunction: its repr names it
            out.append((name, repr(value)))
            continue
        constant = _value(value)
        if constant is None:
            return False
        out.append((name, constant))
    return True


def identity(kernel: Any) -> str | None:
    """The digest (64 hex digits) of everything ``kernel``'s compiled code depends on (module docstring),
    or None when that cannot be known: then code generated for it must not be cached."""
    function = _function_of(kernel)
    if function is None:
        return None
    parts: list = []
    if not _walk(function, set(), parts, 0):
        return None
    code = function.__code__  # the function itself (its file may hold several versions' worth of edits)
    parts.append(repr(code.co_code) + repr(code.co_consts) + repr(code.co_names))
    return hashlib.sha256(repr(parts).encode()).hexdigest()
