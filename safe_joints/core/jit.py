"""numba's options for every compiled kernel of the library, and the entry-point helper.

Two option sets, because numba can cache a kernel on disk only when its code holds no process-specific
constant: kernels that call MuJoCo's C functions through ctypes function pointers (whose addresses
are baked into the code as constants) compile in every process (:data:`UNCACHED`); the rest are
cached (:data:`CACHED`). ``error_model="numpy"``: a division by zero gives inf/NaN as in numpy instead
of raising (the callers check finiteness); ``nogil``: envs in threads step in parallel.
"""

from __future__ import annotations

from typing import Any

import numba

__all__ = ["CACHED", "UNCACHED", "entry_point"]

CACHED = dict(cache=True, nogil=True, error_model="numpy")
UNCACHED = dict(cache=False, nogil=True, error_model="numpy")


def entry_point(function: Any, *args: Any) -> Any:
    """``function``'s compiled overload for arguments like ``args`` (compiled now if needed), to be called
    with arguments of the same types directly: that skips numba's per-call typing of the arguments,
    which costs tens of µs for NamedTuples of many arrays (the unboxing remains)."""
    return function.compile(tuple(numba.typeof(a) for a in args))
