"""Residual actions (envs.ResidualAction, envs.ReachPD): the env receives the PD law plus the policy's action."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import envs
from safe_joints import ParameterError, SafeJointsWrapper, UnsupportedEnvError
from train.config import load_config
from train.make import make_env, prepare

ENV = "SafeJoints/ArmReach-v0"


class _Recorder(gym.ActionWrapper):
    """Keeps every action that reaches the safety wrapper."""

    def __init__(self, env):
        super().__init__(env)
        self.actions = []

    def action(self, action):
        self.actions.append(np.array(action, dtype=np.float64))
        return action


def _pd(base, kp):
    """The PD law on the clipped target written out here, apart from envs.ReachPD."""
    lim = base.joint_limits
    goal = np.minimum(np.maximum(base.target, lim.q_min), lim.q_max)
    accel = kp * (goal - base.joint_positions) - 2.0 * np.sqrt(kp) * base.joint_velocities
    return np.minimum(np.maximum(accel / lim.ddq_max, -1.0), 1.0)


@pytest.mark.parametrize(("scale", "residual_scale"), [(0.0, 1.0), (0.3, 1.0), (3.0, 1.0), (1.0, 0.25)])
def test_the_env_receives_the_pd_law_plus_the_residual_clipped(scale, residual_scale):
    recorder = _Recorder(SafeJointsWrapper(gym.make(ENV)))
    env = envs.ResidualAction(recorder, envs.ReachPD(kp=16.0), scale=residual_scale)
    env.reset(seed=3)
    rng = np.random.default_rng(0)
    for _ in range(40):
        expected_base = _pd(env.unwrapped, 16.0)
        residual = (scale * rng.uniform(-1, 1, 7)).astype(np.float32)
        env.step(residual)
        expected = np.clip(expected_base + residual_scale * residual, -1.0, 1.0).astype(np.float32)
        np.testing.assert_allclose(recorder.actions[-1], expected, rtol=0, atol=1e-6)
    if scale == 3.0:  # large residuals reach the action space's bounds
        assert np.abs(np.concatenate(recorder.actions)).max() == 1.0
    env.close()


def test_a_zero_residual_is_the_pd_controller_through_the_training_stack():
    cfg = prepare(load_config(ENV, {"residual": {"kp": 16}, "disturbance": "none", "timesteps": 1000}))
    env = make_env(cfg, sb3_monitor=False)
    assert any(isinstance(w, envs.ResidualAction) for w in _wrappers(env))
    env.reset(seed=5)
    base = env.unwrapped
    q_before = []
    for _ in range(30):
        q_before.append((base.joint_positions.copy(), base.joint_velocities.copy(), _pd(base, 16.0)))
        _, _, _, _, info = env.step(np.zeros(7, np.float32))
    assert info["monitor"]["violations"] == 0
    # the same trajectory driven by the law itself, without the residual wrapper
    reference = SafeJointsWrapper(gym.make(ENV), wbar=np.asarray(cfg.limits["wbar"]))  # the bound it trains with
    reference.reset(seed=5)
    for q, dq, action in q_before:
        np.testing.assert_array_equal(reference.unwrapped.joint_positions, q)
        np.testing.assert_array_equal(reference.unwrapped.joint_velocities, dq)
        reference.step(action.astype(np.float32))
    env.close()
    reference.close()


def _wrappers(env):
    while isinstance(env, gym.Wrapper):
        yield env
        env = env.env


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"kp": -1.0}, r"kp must be a finite number > 0\. Got: -1\.0"),
    ({"kp": float("nan")}, r"kp must be a finite number > 0\. Got: nan"),
    ({"kp": 16.0, "kd": 0}, r"kd must be a finite number > 0\. Got: 0"),
    ({"kp": "16"}, r"kp must be a finite number > 0\. Got: '16'"),
])
def test_bad_gains_raise_naming_the_gain(kwargs, message):
    with pytest.raises(ParameterError, match=message):
        envs.ResidualAction(SafeJointsWrapper(gym.make(ENV)), envs.ReachPD(**kwargs))


def test_bad_actions_and_bases_raise():
    env = envs.ResidualAction(SafeJointsWrapper(gym.make(ENV)), envs.ReachPD(kp=16.0))
    env.reset(seed=0)
    with pytest.raises(ParameterError, match=r"action must be a finite real array of shape \(7,\)\. Got: <U1 array"):
        env.step(np.array(["a"] * 7))
    with pytest.raises(ParameterError, match=r"action must be a finite real array of shape \(7,\)\. Got: float64 "
                                             r"array of shape \(3,\)"):
        env.step(np.zeros(3))
    for bad_value in (np.inf, np.nan):  # (clipping would turn +inf into 1: refused instead)
        with pytest.raises(ParameterError, match=r"action must be a finite real array of shape \(7,\)\. Got: "
                                                 r"array\(\["):
            env.step(np.full(7, bad_value, np.float32))
    with pytest.raises(ParameterError, match=r"scale must be a finite number > 0\. Got: 0"):
        envs.ResidualAction(SafeJointsWrapper(gym.make(ENV)), envs.ReachPD(kp=16.0), scale=0)
    with pytest.raises(ParameterError, match=r"base must be a callable base\(env\) -> action\. Got: 3"):
        envs.ResidualAction(SafeJointsWrapper(gym.make(ENV)), 3)
    bad = envs.ResidualAction(SafeJointsWrapper(gym.make(ENV)), lambda env: np.full(7, np.nan))
    with pytest.raises(ParameterError, match=r"base must return a finite action of shape \(7,\)\. Got: array\(\[nan"):
        bad.reset(seed=0)  # checked at reset, before any step
    short = envs.ResidualAction(SafeJointsWrapper(gym.make(ENV)), envs.ReachPD(kp=16.0, ddq_max=np.ones(2)))
    with pytest.raises(ParameterError, match=r"ddq_max must have one entry per joint of the env's joint_limits "
                                             r"\(7,\)\. Got: shape \(2,\)"):
        short.reset(seed=0)


def test_an_env_without_a_target_is_refused():
    env = envs.ResidualAction(SafeJointsWrapper(gym.make("Reacher-v5"), dq_max=1.0), envs.ReachPD(kp=16.0))
    with pytest.raises(UnsupportedEnvError, match=r"env must be a reaching env with target, joint_positions, "
                                                  r"joint_velocities and joint_limits .*Got: ReacherEnv without"):
        env.reset(seed=0)


def test_a_residual_run_trains_saves_its_gains_and_evaluates_with_them(tmp_path):
    from train import evaluate
    from train.config import TrainConfig
    from train.run import main as run_main

    fast = ["--n-envs", "1", "--checkpoint-every", "128", "--no-progress", "--quiet", "--ppo", "n_steps=64",
            "--ppo", "batch_size=64", "--ppo", "n_epochs=1", "--ppo", "policy_kwargs={net_arch: [8]}"]
    result = run_main(["--env", ENV, "--timesteps", "128", "--residual", "kp=16", "--out", str(tmp_path), *fast])
    run_dir = result["run_dir"]
    cfg = TrainConfig.from_run(run_dir)
    assert cfg.residual == {"kp": 16} and cfg.name.endswith("_robust_residual-kp16_wbarfrac0.33_uniform_s0")
    assert result["cumulative_violations"] == result["violating_substeps"] == 0
    rebuilt = [w for w in _wrappers(make_env(cfg, sb3_monitor=False)) if isinstance(w, envs.ResidualAction)]
    assert len(rebuilt) == 1 and rebuilt[0].base.kp == 16 and rebuilt[0].scale == 1.0
    summary = evaluate.evaluate(run_dir, episodes=1, disturbance="uniform", deterministic=True, seed=3,
                                write=False, verbose=False)
    assert summary["violations"] == 0 and np.isfinite(summary["return_mean"])


def test_residual_settings_name_their_runs_and_old_run_configs_load_without_them(tmp_path):
    from train.config import TrainConfig

    shipped = load_config("SafeJoints/PandaReach-v0", config_file="train/configs/residual/PandaReach-v0.yaml")
    assert shipped.residual == {"kp": 16, "scale": 0.25}
    assert shipped.name == "PandaReach-v0_ppo_robust_residual-kp16-scale0.25_wbarfrac0.33_uniform_s0"
    other = load_config("SafeJoints/PandaReach-v0", {"residual": {"kp": 4, "kd": 3, "scale": 1}})
    assert other.name == "PandaReach-v0_ppo_robust_residual-kp4-kd3-scale1_wbarfrac0.33_uniform_s0"
    old = load_config(ENV).to_dict()
    del old["residual"]  # a config.json written before the setting existed
    (tmp_path / "config.json").write_text(__import__("json").dumps(old))
    loaded = TrainConfig.from_run(tmp_path)
    assert loaded.residual == {} and loaded.name == "ArmReach-v0_ppo_robust_wbarfrac0.33_uniform_s0"
