"""The wrapper in Gymnasium's and SB3's vector envs and specs: gym.make(additional_wrappers=...), the
WrapperSpec round trip, make_vec (sync, async), SubprocVecEnv / DummyVecEnv / VecNormalize, the
accounting of every worker, and train's ``--n-envs N --vec subproc``."""

from __future__ import annotations

import dataclasses
import json

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.envs.registration import WrapperSpec

import envs  # noqa: F401 - registers SafeJoints/*
from safe_joints import SafeJointsWrapper
from train.make import worker_start_method

ENV_ID = "SafeJoints/ArmReach-v0"
ENTRY = "safe_joints.gym.wrapper:SafeJointsWrapper"


def _rollout(env: gym.Env, steps: int = 15) -> np.ndarray:
    obs, _ = env.reset(seed=4)
    rng = np.random.default_rng(1)
    seen = [obs]
    for _ in range(steps):
        obs, *_ = env.step(rng.uniform(-1, 1, env.action_space.shape).astype(np.float32))
        seen.append(obs)
    return np.array(seen)


def test_a_spec_with_additional_wrappers_builds_the_wrapper_and_its_spec_round_trips():
    # Gymnasium 1.x takes additional wrappers on the EnvSpec (gym.make(id, additional_wrappers=...) would pass
    # them to the env's constructor)
    disturbance = {"type": "uniform", "wbar": 0.5}
    wrappers = (WrapperSpec("DisturbanceWrapper", "envs.disturbance_wrapper:DisturbanceWrapper",
                            {"disturbance": disturbance, "joints": None}),
                WrapperSpec("SafeJointsWrapper", ENTRY, {"wbar": 0.5, "method": "robust", "position_margin": 0.01}))
    env = gym.make(dataclasses.replace(gym.spec(ENV_ID), additional_wrappers=wrappers))
    assert isinstance(env, SafeJointsWrapper) and env.method == "robust"
    assert np.all(env.wbar == 0.5) and np.all(env.position_margin == 0.01)
    spec = env.spec
    (theirs, ours) = spec.additional_wrappers[-2:]
    assert (theirs.name, ours.name, ours.entry_point) == ("DisturbanceWrapper", "SafeJointsWrapper", ENTRY)
    assert ours.kwargs["wbar"] == 0.5 and ours.kwargs["method"] == "robust"
    again = gym.make(spec)  # the spec alone rebuilds the same stack
    assert isinstance(again, SafeJointsWrapper) and again.spec.additional_wrappers[-2:] == (theirs, ours)
    assert np.array_equal(_rollout(env), _rollout(again))
    assert json.loads(spec.to_json())["additional_wrappers"][-1]["kwargs"]["wbar"] == 0.5  # JSON-able


@pytest.mark.parametrize("mode", ["sync", "async"])
def test_make_vec_steps_wrapped_workers_and_reports_each_ones_accounting(mode):
    kwargs = {"context": worker_start_method()} if mode == "async" else {}
    vec = gym.make_vec(ENV_ID, num_envs=2, vectorization_mode=mode,
                       wrappers=[lambda e: SafeJointsWrapper(e, method="robust")], vector_kwargs=kwargs)
    try:
        vec.reset(seed=0)
        rng = np.random.default_rng(0)
        for _ in range(10):
            *_, info = vec.step(rng.uniform(-1, 1, vec.action_space.shape).astype(np.float32))
            assert info["_violations"].all() and np.array_equal(info["violations"], [0, 0])  # from each worker
            assert info["acc_bounds"].shape == (2, 2, vec.single_action_space.shape[0])
    finally:
        vec.close()


def test_sb3_subproc_dummy_and_vecnormalize_carry_every_workers_info():
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecNormalize

    def factory():
        import envs  # noqa: F401, F811, PLC0415 - registers the envs in the worker

        return SafeJointsWrapper(gym.make(ENV_ID), method="robust")

    for vec in (SubprocVecEnv([factory, factory], start_method=worker_start_method()), DummyVecEnv([factory])):
        vec = VecNormalize(vec)
        try:
            vec.seed(0)
            vec.reset()
            for _ in range(5):
                _, _, _, infos = vec.step(np.zeros((vec.num_envs, *vec.action_space.shape), np.float32))
                assert len(infos) == vec.num_envs and all(i["violations"] == 0 and "saturated" in i for i in infos)
            assert vec.env_method("current_bounds")[0].shape == (2, *vec.action_space.shape)
        finally:
            vec.close()


def test_worker_start_method_is_a_forkserver_with_the_libraries_preloaded():
    import multiprocessing

    method = worker_start_method()
    assert method in (None, "forkserver")
    if method == "forkserver":
        from multiprocessing import forkserver

        assert "safe_joints.gym.wrapper" in forkserver._forkserver._preload_modules
        assert method in multiprocessing.get_all_start_methods()
