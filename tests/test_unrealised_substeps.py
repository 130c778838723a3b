"""``info["unrealised_substeps"]``: the substeps in which some controlled joint's realised acceleration left
``[a - wbar, a + wbar]``. Zero whenever the premise holds (no contact, a disturbance within ``wbar``) under
Euler, implicitfast and RK4; counted when it does not (a larger disturbance, a non-robust method under any
disturbance, a model error, an impact), the same on the compiled and the Python path."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest

import envs
from safe_joints import DisturbanceBoundWarning, SafeJointsWrapper

# id -> wrapper settings (the envs without joint limits of their own need dq_max): Euler, implicitfast, RK4
SETTINGS = {"SafeJoints/ArmReach-v0": {}, "SafeJoints/PandaReach-v0": {}, "Reacher-v5": {"dq_max": 5.0}}


def _counts(env, steps=60, seed=0, native=False):
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    counts = []
    for _ in range(steps):
        action = env.action_space.sample() if native else rng.uniform(-1, 1, env.action_space.shape)
        *_, info = env.step(np.asarray(action, np.float32))
        counts.append(info["unrealised_substeps"])
        assert 0 <= info["unrealised_substeps"] <= env.unwrapped.frame_skip
    return np.array(counts)


def _disturbed(env_id, size, wrapper_fraction=0.3, method="robust"):
    """``env_id`` with a uniform disturbance ``|w| <= size x ddq_max`` under a wrapper assuming
    ``wrapper_fraction x ddq_max``."""
    probe = SafeJointsWrapper(gym.make(env_id), **SETTINGS[env_id])
    ddq_max = probe.joint_limits.ddq_max
    inner = envs.DisturbanceWrapper(gym.make(env_id), envs.make_disturbance("uniform", wbar=size * ddq_max))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DisturbanceBoundWarning)  # (larger than wbar on purpose, below)
        return SafeJointsWrapper(inner, wbar=wrapper_fraction * ddq_max, method=method, **SETTINGS[env_id])


@pytest.mark.parametrize("env_id", SETTINGS)
def test_zero_while_the_command_is_realised(env_id):
    assert not _counts(SafeJointsWrapper(gym.make(env_id), **SETTINGS[env_id])).any()
    assert not _counts(_disturbed(env_id, 0.3)).any()  # |w| <= wbar: the premise holds


@pytest.mark.parametrize("env_id", SETTINGS)
def test_counted_when_the_disturbance_exceeds_wbar_or_the_method_assumes_none(env_id):
    larger = _counts(_disturbed(env_id, 0.3, wrapper_fraction=0.1))
    assert larger.sum() > 0
    assert _counts(_disturbed(env_id, 0.3, method="viability")).sum() > 0  # viability's premise: w = 0


def test_counted_under_a_model_error():
    env = envs.ModelMismatchWrapper(SafeJointsWrapper(gym.make("SafeJoints/ArmReach-v0")), mass_scale=2.0)
    counts = _counts(env, steps=20)
    assert (counts == env.unwrapped.frame_skip).all()  # the heavier arm never gets the command


def test_the_compiled_and_the_python_path_count_the_same_impacts():
    def run(compiled):
        env = SafeJointsWrapper(gym.make("Pusher-v5"), dq_max=1.0, ddq_max=19.0)  # more than the motors give
        env.loop.compiled = compiled
        return _counts(env, steps=80, seed=3)

    fast = run(True)
    assert fast.sum() > 0 and np.array_equal(fast, run(False))
