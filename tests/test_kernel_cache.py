"""The on-disk kernel cache (safe_joints.core.jit): a warm process loads every kernel and steps exactly as
the process that compiled them; the key follows every source; a broken cache compiles instead."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

from safe_joints.core import jit

REPO = Path(__file__).resolve().parents[1]

# A child process: Reacher-v5 (RK4: compiled stage callbacks) under a uniform disturbance (a sample kernel)
# and Pusher-v5 (Euler), both wrapped, 30 seeded steps each; prints the observations' bytes and what the
# library's kernels loaded from the cache or compiled.
CHILD = r"""
import gc, hashlib, json, warnings
warnings.filterwarnings("ignore")
import gymnasium as gym, numpy as np
from numba.core.ccallback import CFunc
from numba.core.registry import CPUDispatcher
import envs
from safe_joints import SafeJointsWrapper
digest = hashlib.sha256()
for env_id, disturbed in (("Reacher-v5", True), ("Pusher-v5", False)):
    env = gym.make(env_id)
    if disturbed:
        env = envs.DisturbanceWrapper(env, disturbance={"type": "uniform", "wbar": 0.5})
    env = SafeJointsWrapper(env, dq_max=1.0, wbar=0.5 if disturbed else 0.0)
    obs, _ = env.reset(seed=3)
    rng = np.random.default_rng(0)
    for _ in range(30):
        obs, *_ = env.step(rng.uniform(-1, 1, env.action_space.shape).astype(np.float32))
        digest.update(obs.tobytes())
hits = misses = stage_hits = 0
for obj in gc.get_objects():
    if isinstance(obj, CPUDispatcher) and (obj.py_func.__module__ or "").startswith("safe_joints"):
        hits += sum(obj.stats.cache_hits.values())
        misses += sum(obj.stats.cache_misses.values())
    elif isinstance(obj, CFunc) and (obj._pyfunc.__module__ or "").startswith("safe_joints"):
        stage_hits += obj._cache_hits
print(json.dumps({"obs": digest.hexdigest(), "hits": hits, "misses": misses, "stage_hits": stage_hits}))
"""


def _child(cache: Path) -> dict:
    env = dict(os.environ, **{jit.ENV_VAR: str(cache), "PYTHONPATH": str(REPO)})
    out = subprocess.run([sys.executable, "-c", CHILD], env=env, cwd=REPO, capture_output=True, text=True,
                         timeout=600, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_a_warm_process_loads_every_kernel_and_steps_like_the_one_that_compiled_them(tmp_path):
    cold = _child(tmp_path)
    assert cold["misses"] > 0 and cold["hits"] == 0  # an empty cache: everything compiled (and saved)
    (folder,) = [p for p in tmp_path.iterdir() if p.is_dir()]
    assert json.loads((folder / "key.json").read_text())["numba"]
    warm = _child(tmp_path)
    assert warm["misses"] == 0, warm  # nothing compiled: every kernel came from the cache
    assert warm["hits"] > 0 and warm["stage_hits"] > 0  # the RK4 stage callback too
    assert warm["obs"] == cold["obs"]  # bit for bit the same steps


def _fresh(monkeypatch: pytest.MonkeyPatch, value: str) -> None:
    monkeypatch.setenv(jit.ENV_VAR, value)
    jit._directory.cache_clear()
    jit._WARNED.clear()


def test_the_key_changes_with_any_source_file_and_with_the_libraries(tmp_path):
    package = tmp_path / "pkg"
    shutil.copytree(Path(jit.__file__).parents[1], package, ignore=shutil.ignore_patterns("__pycache__"))
    parts = jit.key_parts(package)
    assert jit.cache_key(parts) == jit.cache_key(jit.key_parts(package))  # deterministic
    deep = package / "engine" / "stages.py"
    deep.write_text(deep.read_text() + "\n# an edit in a callee's file\n")
    edited = jit.key_parts(package)
    assert edited["sources"] != parts["sources"] and jit.cache_key(edited) != jit.cache_key(parts)
    for name, value in (("numba", "0.0"), ("mujoco", "9.9.9"), ("mujoco_library", ["libmujoco.so.9", 1, 2])):
        assert jit.cache_key({**parts, name: value}) != jit.cache_key(parts), name


def test_caching_off_and_an_unusable_folder_compile_in_the_process(tmp_path, monkeypatch):
    _fresh(monkeypatch, "off")
    assert jit.kernel_cache_dir() is None
    blocker = tmp_path / "a_file"
    blocker.write_text("not a folder")
    _fresh(monkeypatch, str(blocker / "cache"))  # its parent is a file: the folder cannot be made
    with pytest.warns(jit.KernelCacheWarning, match="kernel cache: cannot create"):
        assert jit.kernel_cache_dir() is None

    @jit.kernel
    def twice(x):
        return 2.0 * x

    assert twice(1.5) == 3.0 and twice.stats.cache_path is None  # no cache at all: plain numba


def test_a_corrupt_cache_file_compiles_instead_of_failing(tmp_path, monkeypatch):
    _fresh(monkeypatch, str(tmp_path))

    def thrice(x):
        return 3.0 * x

    compiled = jit.kernel(thrice)
    assert compiled(2.0) == 6.0
    index = list(tmp_path.rglob("*thrice*.nbi"))
    assert len(index) == 1  # saved under the key's folder, in the test module's subfolder
    for data in tmp_path.rglob("*thrice*.nbc"):
        data.write_bytes(b"garbage")
    again = jit.kernel(thrice)  # a new dispatcher of the same function reads the broken file
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert again(np.float64(2.5)) == 7.5
    assert any(issubclass(w.category, jit.KernelCacheWarning) and "cannot read" in str(w.message) for w in caught)


def test_an_entry_of_another_signature_is_not_loaded(tmp_path, monkeypatch):
    _fresh(monkeypatch, str(tmp_path))

    def first(a):
        return a[1]

    compiled = jit.kernel(first)
    assert compiled(np.array([1.0, 2.0])) == 2.0 and compiled(np.array([1, 7])) == 7  # two signatures, two files
    data = sorted(tmp_path.rglob("*first*.nbc"))
    assert len(data) == 2 and all(".1.nbc" not in p.name for p in data)  # named after their keys, not numbered
    a, b = (p.read_bytes() for p in data)
    data[0].write_bytes(b)  # the files swapped, as two processes saving at once could leave them with numbers
    data[1].write_bytes(a)
    again = jit.kernel(first)
    assert again(np.array([1.0, 2.5])) == 2.5 and again(np.array([3, 9])) == 9  # compiled, not the other's code
    assert sum(again.stats.cache_hits.values()) == 0


def test_a_corrupt_index_is_forgotten_and_rebuilt(tmp_path, monkeypatch):
    _fresh(monkeypatch, str(tmp_path))

    def fourfold(x):
        return 4.0 * x

    assert jit.kernel(fourfold)(1.0) == 4.0
    (index,) = tmp_path.rglob("*fourfold*.nbi")
    index.write_bytes(b"\x80\x04garbage")
    with pytest.warns(jit.KernelCacheWarning, match="cannot read .*clear_kernel_cache"):
        assert jit.kernel(fourfold)(2.0) == 8.0  # compiled, and saved into a new index
    third = jit.kernel(fourfold)
    assert third(3.0) == 12.0 and sum(third.stats.cache_hits.values()) == 1


def test_a_replaced_numba_locator_turns_the_cache_off(tmp_path, monkeypatch):
    import numba

    _fresh(monkeypatch, str(tmp_path))
    monkeypatch.setattr(numba.config, "CACHE_LOCATOR_CLASSES", "UserWideCacheLocator")

    def fivefold(x):
        return 5.0 * x

    with pytest.warns(jit.KernelCacheWarning, match="cache locator must be _Locator. Got: UserWideCacheLocator"):
        compiled = jit.kernel(fivefold)
    assert compiled(1.0) == 5.0 and not jit.is_cached(compiled)


def test_a_package_without_sources_and_an_empty_setting(tmp_path, monkeypatch):
    (tmp_path / "pkg").mkdir()
    (tmp_path / "pkg" / "module.pyc").write_bytes(b"bytecode only")
    assert jit.key_parts(tmp_path / "pkg")["sources"] is None  # then kernel_cache_dir() is None: no cache
    _fresh(monkeypatch, "")
    assert jit._root() is not None and jit._root().is_absolute()  # empty: the default, not the current folder
    monkeypatch.chdir(tmp_path)
    _fresh(monkeypatch, "relative")
    assert jit._root() == tmp_path / "relative"


_CALLEE = "def gain():\n    return {value}\n"
_SAMPLER = """
from numba import njit
import callee_mod
from callee_mod import gain
SCALE = {scale}

@njit
def sample(x):
    return gain() * SCALE * x
"""


def test_a_samplers_identity_follows_its_callees_its_constants_and_refuses_closures(tmp_path, monkeypatch):
    import importlib

    from numba import njit

    from safe_joints.core.kernel_identity import identity

    monkeypatch.syspath_prepend(str(tmp_path))

    def load(value, scale):
        (tmp_path / "callee_mod.py").write_text(_CALLEE.format(value=value))
        (tmp_path / "sampler_mod.py").write_text(_SAMPLER.format(scale=scale))
        for name in ("callee_mod", "sampler_mod"):
            sys.modules.pop(name, None)
        importlib.invalidate_caches()
        callee = importlib.import_module("callee_mod")
        callee.gain = njit(callee.gain)
        module = importlib.import_module("sampler_mod")
        module.gain = callee.gain
        return identity(module.sample)

    base = load(2.0, 1.0)
    assert base is not None and base == load(2.0, 1.0)
    assert load(3.0, 1.0) != base  # an edited callee in another file
    assert load(2.0, 1.5) != base  # an edited constant

    def closure(scale):
        @njit
        def sample(x):
            return scale * x
        return sample

    assert identity(closure(1.0)) is None  # a closure's values are not known: never cached
