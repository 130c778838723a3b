"""How the library compiles its kernels: numba's options, the on-disk cache, entry points.

Every kernel is declared with :func:`kernel` (an ``@njit``) or :func:`c_callback` (a ``@cfunc``), which
compile with the library's options and are cached on disk (below), so that a new process or a
vector env's worker loads them instead of compiling for most of a minute. The kernels that call
MuJoCo declare its C functions and its ``mjcb_control`` pointer by symbol
(:mod:`safe_joints.engine.mjlib`), which keeps them cacheable. Code that holds an address of this process
(MuJoCo's callback dispatcher, :mod:`safe_joints.engine.dispatch`, reads two table addresses baked into
it) is compiled with plain numba in every process. ``error_model="numpy"``: a division by zero gives inf/NaN as
in numpy instead of
raising (the callers check finiteness); ``nogil``: envs in threads step in parallel.

numba's own ``cache=True`` keys a kernel on *its* source file only: a kernel whose callee (in
another file) changed would load stale code, and a kernel generated at run time (no source file,
:mod:`safe_joints.engine.flat`) cannot be cached at all. The library's kernels are therefore cached
by :class:`KernelCache`, under one directory per *key*: a hash of everything that changes the
code they compile to,

* every source file of the ``safe_joints`` package (contents, not times),
* the project's, numba's, llvmlite's, numpy's and Python's versions,
* the installed MuJoCo's version and shared library (name, size, modification time): the engine's
  kernels call MuJoCo's C functions by symbol and read ``mjData`` fields at offsets of that
  version (found without importing MuJoCo, so that this module stays importable without it).

A changed key is a new directory, so no kernel ever loads code compiled for other sources or
libraries; a cache that cannot be written or read compiles instead (:class:`KernelCacheWarning`
once, never an error). The root is ``$SAFE_JOINTS_CACHE_DIR``, else the user cache folder
(``$XDG_CACHE_HOME/safe_joints``, ``~/.cache/safe_joints``; ``~/Library/Caches/safe_joints`` on macOS,
``%LOCALAPPDATA%\\safe_joints\\Cache`` on Windows); ``SAFE_JOINTS_CACHE_DIR=off`` disables caching.
"""

from __future__ import annotations

import contextlib
import functools
import glob
import hashlib
import importlib.metadata
import importlib.util
import json
import os
import platform
import shutil
import sys
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numba
from numba.core import sigutils
from numba.core.caching import CompileResultCacheImpl, FunctionCache, IndexDataCacheFile, _CacheLocator
from numba.core.ccallback import CFunc

__all__ = ["ENV_VAR", "OPTIONS", "KernelCache", "KernelCacheWarning", "c_callback", "cache_key",
           "clear_kernel_cache", "entry_point", "is_cached", "kernel", "kernel_cache_dir", "mujoco_library_file",
           "with_cache"]

ENV_VAR = "SAFE_JOINTS_CACHE_DIR"
_DISABLED = ("off", "0", "none", "false")
_PACKAGE = Path(__file__).resolve().parents[1]  # the safe_joints package folder
_WARNED: set[str] = set()


class KernelCacheWarning(UserWarning):
    """The on-disk kernel cache could not be read or written: the kernels compile in this process
    instead, correct but slower to start."""


def _warn_once(what: str, error: BaseException) -> None:
    if what not in _WARNED:
        _WARNED.add(what)
        warnings.warn(f"safe_joints' kernel cache: {what} ({type(error).__name__}: {error}); compiling instead",
                      KernelCacheWarning, stacklevel=3)


def _version(distribution: str) -> str:
    try:
        return importlib.metadata.version(distribution)
    except importlib.metadata.PackageNotFoundError:
        return "none"


def mujoco_library_file(folder: str) -> str | None:
    """The MuJoCo shared library in the ``mujoco`` package's ``folder`` (the wheels ship it there: Linux,
    macOS, Windows names), or None. The engine loads it (:mod:`safe_joints.engine.mjlib`); the cache key
    names it."""
    found = sorted(p for pattern in ("libmujoco.so*", "libmujoco*.dylib", "mujoco.dll")
                   for p in glob.glob(os.path.join(folder, pattern)))
    return found[0] if found else None


def _mujoco_library() -> list:
    """(name, size, mtime) of the installed MuJoCo shared library, without importing MuJoCo."""
    try:
        spec = importlib.util.find_spec("mujoco")
    except (ImportError, ValueError):  # (an import hook that refuses it: a machine without MuJoCo)
        spec = None
    if spec is None or not spec.submodule_search_locations:
        return ["none"]
    found = mujoco_library_file(list(spec.submodule_search_locations)[0])
    if found is None:
        return ["none"]
    st = os.stat(found)
    return [os.path.basename(found), st.st_size, st.st_mtime_ns]


def key_parts(package: Path = _PACKAGE) -> dict:
    """What the cache key hashes (see the module docstring), as a JSON-able dict; ``sources`` is None when
    the package has no ``.py`` sources to hash (an install of bytecode only, a frozen app): no cache then."""
    sources, count = hashlib.sha256(), 0
    for path in sorted(package.rglob("*.py")):
        sources.update(str(path.relative_to(package)).encode() + b"\0" + path.read_bytes() + b"\0")
        count += 1
    # numba settings that change the generated code (bounds checks, optimisation level, debug info)
    settings = {name: repr(getattr(numba.config, name, None)) for name in ("OPT", "BOUNDSCHECK", "DEBUGINFO_DEFAULT",
                                                                         "FASTMATH", "CPU_NAME", "CPU_FEATURES")}
    return {"sources": sources.hexdigest() if count else None, "safe_joints": _version("safe_joints"),
            "numba": _version("numba"), "numba_settings": settings, "llvmlite": _version("llvmlite"),
            "numpy": _version("numpy"), "mujoco": _version("mujoco"), "mujoco_library": _mujoco_library(),
            "python": sys.version, "machine": platform.machine()}


def cache_key(parts: dict | None = None) -> str:
    """The key (16 hex digits) of ``parts`` (default: this installation's :func:`key_parts`)."""
    text = json.dumps(key_parts() if parts is None else parts, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _root() -> Path | None:
    configured = os.environ.get(ENV_VAR, "").strip()
    if configured:  # (an empty value is unset, not the current folder)
        return None if configured.lower() in _DISABLED else Path(configured).expanduser().resolve()
    if sys.platform == "darwin":
        return Path.home() / "Library" / "Caches" / "safe_joints"
    if os.name == "nt":
        return Path(os.environ.get("LOCALAPPDATA", Path.home())) / "safe_joints" / "Cache"
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "safe_joints"


@functools.cache
def _directory(root: Path, key: str) -> Path:
    folder = root / key
    folder.mkdir(parents=True, exist_ok=True)
    described = folder / "key.json"
    if not described.exists():  # for a person looking at the folder: what it was compiled against
        described.write_text(json.dumps(_key_parts(), indent=1, sort_keys=True, default=str))
    return folder


@functools.cache
def _key_parts() -> dict:
    return key_parts()


@functools.cache
def _key() -> str:
    return cache_key(_key_parts())


def _sourceless() -> bool:
    return _key_parts()["sources"] is None


def kernel_cache_dir() -> Path | None:
    """The folder this installation's kernels are cached in (created), or None when caching is off
    (``SAFE_JOINTS_CACHE_DIR=off``), the package has no sources to key it on, or the folder cannot be
    created."""
    root = _root()
    if root is None:
        return None
    if _sourceless():
        _warn_once("the package has no .py sources to key the cache on", FileNotFoundError(str(_PACKAGE)))
        return None
    try:
        return _directory(root, _key())
    except OSError as error:
        _warn_once(f"cannot create {root}", error)
        return None


def clear_kernel_cache() -> int:
    """Delete every cached kernel under the cache root (all keys); returns the folders removed."""
    root = _root()
    if root is None or not root.is_dir():
        return 0
    removed = 0
    for folder in root.iterdir():
        if folder.is_dir() and (folder / "key.json").exists():
            shutil.rmtree(folder, ignore_errors=True)
            removed += 1
    _directory.cache_clear()
    return removed


class _Locator(_CacheLocator):
    """numba cache locator: the key's folder, one subfolder per Python module."""

    def __init__(self, py_func: Any, py_file: str, folder: Path) -> None:
        self._py_file = py_file  # (numba names it in its warnings)
        self._path = str(folder / py_func.__module__)
        self._lineno = py_func.__code__.co_firstlineno

    def get_cache_path(self) -> str:
        return self._path

    def get_source_stamp(self) -> str:
        return _key()  # the folder is the key's: every file in it is current

    def get_disambiguator(self) -> str:
        return str(self._lineno)

    @classmethod
    def from_function(cls, py_func: Any, py_file: str) -> _Locator | None:
        folder = kernel_cache_dir()
        if folder is None:
            return None
        locator = cls(py_func, py_file, folder)
        try:
            locator.ensure_cache_path()
        except OSError as error:
            _warn_once(f"cannot write {locator.get_cache_path()}", error)
            return None
        return locator


class _Impl(CompileResultCacheImpl):
    _locator_classes = [_Locator]


class _KeyedFiles(IndexDataCacheFile):
    """numba's index and data files, each data file named after its index key and written before the index
    names it: numba numbers data files by the first free number of the index it read, so two processes
    saving two signatures at once could leave one signature's entry naming the other's code."""

    def save(self, key: Any, data: Any) -> None:
        name = f"{self._index_name[:-len('.nbi')]}.{hashlib.sha256(repr(key).encode()).hexdigest()[:16]}.nbc"
        self._save_data(name, data)
        overloads = self._load_index()
        overloads[key] = name
        self._save_index(overloads)


class KernelCache(FunctionCache):
    """numba's per-function cache in the key's folder (:class:`_Locator`); a loaded entry must be of the
    signature asked for; reading or writing errors compile instead."""

    _impl_class = _Impl

    def __init__(self, py_func: Any) -> None:
        super().__init__(py_func)
        if not isinstance(self._impl.locator, _Locator):  # NUMBA_CACHE_LOCATOR_CLASSES replaced ours: its
            raise RuntimeError(f"the cache locator must be {_Locator.__name__}. Got: "  # per-file key would
                               f"{type(self._impl.locator).__name__} (NUMBA_CACHE_LOCATOR_CLASSES)")  # be stale
        self._cache_file = _KeyedFiles(cache_path=self._cache_path, filename_base=self._impl.filename_base,
                                       source_stamp=self._impl.locator.get_source_stamp())

    def load_overload(self, sig: Any, target_context: Any) -> Any:
        try:
            loaded = super().load_overload(sig, target_context)
        except Exception as error:  # a corrupt or foreign file: forget this kernel's index, compile, save anew
            with contextlib.suppress(OSError):
                os.unlink(self._cache_file._index_path)
            _warn_once(f"cannot read {self.cache_path} (clear_kernel_cache() empties the cache)", error)
            return None
        if loaded is not None and tuple(loaded.signature.args) != tuple(sigutils.normalize_signature(sig)[0]):
            return None  # (an entry of another signature: compile)
        return loaded

    def save_overload(self, sig: Any, data: Any) -> None:
        try:
            super().save_overload(sig, data)
        except Exception as error:
            _warn_once(f"cannot write {self.cache_path}", error)


def with_cache(compiled: Any) -> Any:
    """``compiled`` (a numba dispatcher or an uncompiled ``CFunc``) with its cache set to a
    :class:`KernelCache`; unchanged (compiling in every process) when caching is off or impossible."""
    py_func = getattr(compiled, "py_func", None) or getattr(compiled, "_pyfunc", None)
    if py_func is None or kernel_cache_dir() is None:  # (NUMBA_DISABLE_JIT=1: a plain function)
        return compiled
    try:
        compiled._cache = KernelCache(py_func)
    except Exception as error:  # numba's "no locator available" (the folder became unwritable), or its internals
        _warn_once("not usable", error)  # changed in a numba release: compile, as without a cache
    return compiled


OPTIONS = dict(nogil=True, error_model="numpy")  # every kernel's numba options


def kernel(function: Callable | None = None, /, *, cached: bool = True, **options: Any) -> Any:
    """``numba.njit`` with :data:`OPTIONS` (plus ``options``, e.g. ``inline="always"``) and the on-disk
    cache (``cached=False``: compiled in every process); use as ``@kernel`` or ``@kernel(inline="always")``."""
    def decorate(f: Callable) -> Any:
        compiled = numba.njit(**OPTIONS, **options)(f)
        return with_cache(compiled) if cached else compiled
    return decorate if function is None else decorate(function)


def is_cached(compiled: Any) -> bool:
    """Whether ``compiled`` (a dispatcher or CFunc) is cached by :class:`KernelCache`: code generated
    around it may be cached only then."""
    return isinstance(getattr(compiled, "_cache", None), KernelCache)


def c_callback(signature: Any, *, cached: bool = True) -> Callable[[Callable], CFunc]:
    """``numba.cfunc(signature)`` with :data:`OPTIONS` less ``nogil`` (not a cfunc option) and the
    on-disk cache (unless ``cached=False``): the callback is loaded or compiled when decorated; its C
    address is ``.address``."""
    def decorate(f: Callable) -> CFunc:
        compiled = CFunc(f, sigutils.normalize_signature(signature), locals={},
                         options={"error_model": OPTIONS["error_model"]})
        if cached:
            compiled = with_cache(compiled)
        compiled.compile()
        return compiled
    return decorate


def entry_point(function: Any, *args: Any) -> Any:
    """``function``'s compiled overload for arguments like ``args`` (loaded from the cache or compiled now
    if needed), to be called with arguments of the same types directly: that skips numba's per-call
    typing of the arguments, which costs tens of µs for NamedTuples of many arrays (the unboxing remains)."""
    return function.compile(tuple(numba.typeof(a) for a in args))
