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


def test_generated_calls_are_named_after_their_kernels_source(tmp_path):
    from numba import njit

    from safe_joints.engine import flat

    namespace: dict = {}
    exec("def k(a):\n    return a + 1\n", namespace)  # noqa: S102 - two versions of one kernel
    first = flat.identity(njit(namespace["k"]))
    exec("def k(a):\n    return a + 2\n", namespace)  # noqa: S102
    second = flat.identity(njit(namespace["k"]))
    assert first[:2] == second[:2] and first[2] != second[2]
