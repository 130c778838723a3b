"""The training scripts end to end: train -> resume -> evaluate -> compare, with exact violation counts.

Every training here is tiny (a few hundred env steps of SafeJoints/SingleJoint-v0, 2 envs, 64-step
rollouts), so the file stays well under two minutes on a loaded 2-core machine.
"""

from __future__ import annotations

import csv
import json
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import train.ppo
import train.run
from safe_joints import DisturbanceTooLargeError, ParameterError, SafeJointsWrapper
from train import compare, evaluate
from train.config import TrainConfig, load_config
from train.make import make_env, make_vec, prepare, resolve_limits

ENV = "SafeJoints/SingleJoint-v0"
FAST = ["--n-envs", "2", "--checkpoint-every", "256", "--no-progress", "--quiet", "--ppo", "n_steps=64",
        "--ppo", "batch_size=64", "--ppo", "n_epochs=2", "--ppo", "policy_kwargs={net_arch: [16]}"]
RECOUNT: dict[str, int] = {}


class Recount(gym.Wrapper):
    """Sums what the monitor reports to the agent, step by step and reset by reset (test-side recount)."""

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        if "monitor" in info:
            RECOUNT["violations"] += info["monitor"]["violations"]
        return obs, info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        v = info["monitor"]["violations"]
        RECOUNT["steps"] += 1
        RECOUNT["violations"] += v
        RECOUNT["violating_steps"] += int(v > 0)
        return obs, reward, terminated, truncated, info


def clear_recount() -> None:
    RECOUNT.update(steps=0, violations=0, violating_steps=0)


@pytest.fixture
def recount(monkeypatch):
    """Every env that train.run (and so train.ppo) builds gets a Recount wrapper."""
    monkeypatch.setattr(train.run, "make_vec", lambda cfg, extra_wrapper=None: make_vec(cfg, extra_wrapper=Recount))
    clear_recount()
    return RECOUNT


def progress(run_dir: Path) -> list[dict[str, str]]:
    with open(run_dir / "progress.csv", newline="") as f:
        return list(csv.DictReader(f))


def run(tmp_path: Path, method: str, timesteps: int, *extra: str) -> dict:
    return train.ppo.main(["--env", ENV, "--method", method, "--timesteps", str(timesteps), "--seed", "0",
                           "--out", str(tmp_path), *FAST, *extra])


class ScriptedMonitorEnv(gym.Env):
    """3-step episodes whose ``info["monitor"]`` reports 2 violations at reset and 1 at steps 1 and 3."""

    observation_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)
    action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)

    @staticmethod
    def monitor(v: int) -> dict:
        return {"violations": v, "violating_substeps": v, "max_position_overshoot": 0.1 * v,
                "max_velocity_overshoot": 0.2 * v, "per_joint": np.array([v]), "substeps": 5}

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return np.zeros(1, np.float32), {"monitor": self.monitor(2)}

    def step(self, action):
        self.t += 1
        return np.zeros(1, np.float32), 0.0, False, self.t == 3, {"monitor": self.monitor(self.t % 2)}


def test_safety_callback_counts_steps_and_auto_resets_exactly(tmp_path):
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv

    from train.callbacks import SafetyCallback

    model = PPO("MlpPolicy", DummyVecEnv([ScriptedMonitorEnv] * 2), n_steps=6, batch_size=6, n_epochs=1, seed=0)
    safety = SafetyCallback(tmp_path / "safety.json", joint_names=["j"])
    model.learn(12, callback=safety)  # per env: 2 episodes (2 + 2 step violations) and 3 resets (2 each)
    data = json.loads((tmp_path / "safety.json").read_text())
    assert data["env_steps"] == 12 and data["episodes"] == 4 and data["episodes_with_violation"] == 4
    assert data["cumulative_violations"] == 2 * (4 + 6) and data["reset_violations"] == 12
    assert data["violating_steps"] == 8 and data["cost_rate"] == pytest.approx(8 / 12)
    assert data["per_joint"] == [20] and data["violating_substeps"] == 20
    assert data["max_position_overshoot"] == pytest.approx(0.2) and data["max_velocity_overshoot"] == pytest.approx(0.4)


@pytest.mark.parametrize(("method", "resume_from"), [("none", "checkpoint"), ("robust", "final model")])
def test_train_resume_counts_match_an_independent_recount(tmp_path, recount, method, resume_from):
    first = run(tmp_path, method, 640)
    run_dir = Path(first["run_dir"])
    safety = json.loads((run_dir / "safety.json").read_text())
    rows = progress(run_dir)
    assert safety["env_steps"] == safety["num_timesteps"] == recount["steps"] == 640
    assert safety["cumulative_violations"] == recount["violations"] == int(rows[-1]["safety/cumulative_violations"])
    assert safety["violating_steps"] == recount["violating_steps"] == int(rows[-1]["safety/violating_steps"])
    assert safety["cost_rate"] == pytest.approx(recount["violating_steps"] / 640)
    assert sum(safety["per_joint"]) == safety["cumulative_violations"]  # one joint: joint x substep = substeps
    if method == "none":
        assert safety["cumulative_violations"] > 0 and safety["max_position_overshoot"] + \
            safety["max_velocity_overshoot"] > 0
    else:
        assert safety["cumulative_violations"] == 0 and safety["episodes_with_violation"] == 0
    assert (run_dir / "model.zip").is_file() and any(run_dir.glob("events.out.tfevents.*"))
    assert sorted(p.name for p in (run_dir / "checkpoints").iterdir()) == [
        "rl_model_256_steps.zip", "rl_model_512_steps.zip", "rl_model_safety_256_steps.json",
        "rl_model_safety_512_steps.json"]

    if resume_from == "checkpoint":  # as if the run had died after its last checkpoint
        (run_dir / "model.zip").unlink()
        (run_dir / "safety.json").unlink()
        start = json.loads((run_dir / "checkpoints" / "rl_model_safety_512_steps.json").read_text())
    else:
        start = safety
    clear_recount()
    second = train.ppo.main(["--resume", str(run_dir), "--timesteps", "1024", "--no-progress", "--quiet"])
    final = json.loads((run_dir / "safety.json").read_text())
    rows = progress(run_dir)
    steps = [int(r["time/total_timesteps"]) for r in rows]
    assert steps == sorted(set(steps)) and steps[-1] == final["num_timesteps"] == final["env_steps"] == 1024
    assert recount["steps"] == 1024 - start["env_steps"]
    assert final["cumulative_violations"] == start["cumulative_violations"] + recount["violations"]
    assert final["cumulative_violations"] == int(rows[-1]["safety/cumulative_violations"]) == \
        second["cumulative_violations"]
    assert final["violating_steps"] == start["violating_steps"] + recount["violating_steps"]
    assert json.loads((run_dir / "config.json").read_text())["timesteps"] == 1024


def test_evaluate_writes_json_csv_and_prints_the_table(tmp_path, capsys):
    run_dir = Path(run(tmp_path, "robust", 256)["run_dir"])
    capsys.readouterr()
    summary = evaluate.main([str(run_dir), "--episodes", "3", "--disturbance", "worst_case", "--seed", "7"])
    out = capsys.readouterr().out
    assert "episodes with violation" in out and "max position overshoot" in out and "return" in out
    data = json.loads((run_dir / "eval_worst_case.json").read_text())
    with open(run_dir / "eval_worst_case.csv", newline="") as f:
        episodes = list(csv.DictReader(f))
    assert len(episodes) == data["episodes"] == 3 and data["settings"]["disturbance"] == "worst_case"
    assert data["steps"] == sum(int(e["length"]) for e in episodes) == 3 * 50
    assert data["return_mean"] == pytest.approx(np.mean([float(e["return"]) for e in episodes]))
    assert data["violations"] == summary["violations"] == 0 and data["failure_rate"] == 0.0
    assert data["per_joint"] == {"hinge": 0}
    evaluate.main([str(run_dir), "--episodes", "1", "--disturbance", "uniform", "--wbar-fraction", "0.2",
                   "--deterministic"])
    assert (run_dir / "eval_uniform_wbarfrac0.2_det.json").is_file()
    assert (run_dir / "eval_uniform_wbarfrac0.2_det.csv").is_file()
    # --seed-each-episode: episode k is reset with seed + k, so it is the first episode of a run from seed + k
    def mean_return(episodes, seed, each):
        return evaluate.evaluate(run_dir, episodes=episodes, disturbance="worst_case", deterministic=True, seed=seed,
                                 seed_each_episode=each, write=False, verbose=False)["return_mean"]
    singles = [mean_return(1, seed, False) for seed in (7, 8, 9)]
    assert mean_return(3, 7, True) == pytest.approx(np.mean(singles), abs=1e-9)
    assert mean_return(3, 7, False) != pytest.approx(np.mean(singles), abs=1e-6)


def test_evaluation_under_a_larger_disturbance_keeps_the_trained_wrapper_bound(tmp_path):
    cfg = prepare(load_config(ENV, {"method": "robust", "out": str(tmp_path)}))
    env = make_env(cfg, disturbance="worst_case", wbar_fraction=0.6)
    wrapper = env.get_wrapper_attr("wbar")
    disturbance_bound = env.get_wrapper_attr("bound")
    assert wrapper == pytest.approx([3.3]) and disturbance_bound == pytest.approx([6.0])
    env.close()


def test_compare_runs_a_2x1_grid_and_reports(tmp_path, capsys):
    out = tmp_path / "cmp"
    args = ["--env", ENV, "--methods", "none,robust", "--seeds", "0", "--timesteps", "256", "--n-envs", "2",
            "--ppo", "n_steps=64", "--ppo", "batch_size=64", "--ppo", "n_epochs=1", "--episodes", "2",
            "--jobs", "2", "--out", str(out)]
    result = compare.main(args)
    assert result["failed"] == 0
    text = capsys.readouterr().out
    assert "Per method" in text and "Per seed" in text and "eval fail rate (worst_case)" in text
    summary = json.loads((out / "summary.json").read_text())
    by_method = {r["method"]: r for r in summary["per_method"]}
    assert set(by_method) == {"none", "robust"}
    assert by_method["none"]["train_violations"] > 0 and by_method["robust"]["train_violations"] == 0
    assert by_method["robust"]["eval_failure_rate_worst_case"] == 0.0
    for name in ("summary.csv", "summary_per_seed.csv", "summary.md", "return.png", "violations.png"):
        assert (out / name).stat().st_size > 0
    stamp = out / "SingleJoint-v0_ppo_none_wbarfrac0.33_uniform_s0" / "model.zip"
    before = stamp.stat().st_mtime_ns
    again = compare.main(args + ["--skip-train", "--jobs", "1"])  # re-evaluate and re-plot only
    assert again["failed"] == 0 and stamp.stat().st_mtime_ns == before


def test_compare_ray_backend(tmp_path, monkeypatch):
    if "ray" not in sys.modules:
        try:
            import ray  # noqa: F401
        except ImportError:
            monkeypatch.setitem(sys.modules, "ray", None)
            with pytest.raises(ParameterError, match=r"--backend ray must have Ray installed"):
                compare.main(["--env", ENV, "--methods", "robust", "--seeds", "0", "--timesteps", "128",
                              "--backend", "ray", "--out", str(tmp_path)])
            pytest.skip("ray is not installed (pip install '.[ray]')")
    result = compare.main(["--env", ENV, "--methods", "robust", "--seeds", "0", "--timesteps", "128", "--n-envs", "2",
                           "--ppo", "n_steps=64", "--ppo", "batch_size=64", "--episodes", "1",
                           "--backend", "ray", "--out", str(tmp_path)])
    assert result["failed"] == 0


def test_native_action_mode_on_pusher_uses_the_yaml_velocity_limit():
    cfg = prepare(load_config("Pusher-v5", {"method": "robust", "action": "native", "wbar_fraction": 0.2}))
    assert cfg.limits["dq_max"] == [1.0] * 7
    assert cfg.limits["wbar"] == pytest.approx((0.2 * np.asarray(cfg.limits["ddq_max"])).tolist())
    env = make_env(cfg)
    assert env.action_space == gym.spaces.Box(-1.0, 1.0, (7,), np.float32)
    safety = env
    while not isinstance(safety, SafeJointsWrapper):
        safety = safety.env
    np.testing.assert_array_equal(safety.position_margin, [0.391, 0.134, 0.212, 0.295, 0.218, 0.185, 0.303])  # the
    # YAML's braking room after the table impacts (ImpactMargin.position_margin)
    np.testing.assert_allclose(safety.bound_limits.dq_max, np.full(7, 1.0 - 0.66))  # the YAML's impact margin
    env.reset(seed=0)
    for _ in range(5):
        *_, info = env.step(env.action_space.sample())
        assert info["monitor"]["violations"] == 0
    env.close()


def test_velocity_margin_at_dq_max_is_rejected_naming_the_setting():
    cfg = load_config("Pusher-v5", {"method": "robust", "wrapper": {"dq_max": 1.0, "velocity_margin": 1.0}})
    with pytest.raises(ParameterError, match=r"wrapper\.velocity_margin must be below dq_max \(1 rad/s for joint "
                                             r"'r_shoulder_pan_joint'\)\. Got: 1 \(settings: train/configs/Pusher-v5"):
        prepare(cfg)


def test_an_env_without_limits_needs_dq_max_in_the_settings():
    cfg = load_config("Pusher-v5", {"method": "robust"}).replace(wrapper={})
    with pytest.raises(ParameterError, match=r"wrapper\.dq_max must be given \(rad/s, scalar or per joint\) when the "
                                             r"env provides no joint_limits\. Got: None \(settings: "):
        prepare(cfg)


@pytest.mark.parametrize(("overrides", "message"), [
    ({"method": "safe"}, r"method must be one of \['none', 'naive', 'viability', 'robust'\]\. Got: 'safe'"),
    ({"wbar_fraction": 1.5}, r"wbar_fraction must be a fraction of ddq_max in \[0, 1\).*Got: 1\.5"),
    ({"wbar": 0.33}, r"wbar must map joint names to finite wbar >= 0 \(rad/s², absolute; a bound as a fraction of "
                     r"ddq_max is wbar_fraction\)\. Got: 0\.33"),
    ({"alpha": 0.3}, r"alpha was renamed: pass wbar_fraction \(the disturbance bound as a fraction of ddq_max\)\. "
                     r"Got: alpha=0\.3"),
    ({"disturbance_kwargs": {"wbar_fraction": 0.5}},
     r"disturbance_kwargs must not set the bound .*Got: 'wbar_fraction'"),
    ({"algo": "dqn"}, r"algo must be one of \['ppo', 'sac', 'td3'\]\. Got: 'dqn'"),
    ({"sac": {"learning_start": 10}}, r"sac keys must be keyword arguments of stable_baselines3\.SAC.*Got: unknown "
                                      r"key 'learning_start'"),
    ({"td3": {"action_noise": {"type": "normal"}}}, r"td3\.action_noise must be \{type: normal \| "
                                                    r"ornstein_uhlenbeck, sigma: <float > 0>\}\. Got: "),
    ({"sac": {"n_envs": 0}}, r"sac\.n_envs must be an integer >= 1\. Got: 0"),
    ({"n_envs": 0}, r"n_envs must be an integer >= 1\. Got: 0"),
    ({"vec": "threads"}, r"vec must be one of \['dummy', 'subproc'\]\. Got: 'threads'"),
    ({"wrapper": {"method": "naive"}}, r"wrapper keys must be among .*Got: unknown key 'method'"),
    ({"disturbance_kwargs": {"alpha": 0.5}}, r"disturbance_kwargs must not set the bound .*Got: 'alpha'"),
    ({"ppo": {"n_step": 64}}, r"ppo keys must be keyword arguments of stable_baselines3\.PPO.*Got: unknown key 'n_"),
    ({"residual": {"gain": 16}}, r"residual keys must be among \['kp', 'kd', 'scale'\] \(the PD law's gains, "
                                 r"the residual's scale\)\. Got: unknown key 'gain'"),
    ({"residual": {"kp": 16}, "action": "native"},
     r"residual needs a safety method with acceleration actions .*Got: method 'robust', action 'native'"),
    ({"residual": {"kp": 16}, "method": "none"}, r"residual needs a safety method .*--methods robust\)\. Got: "
                                                 r"method 'none'"),
    ({"residual": {"scale": 0.25}}, r"residual must give kp \(the PD law's gain, 1/s²\)\. Got: keys \['scale'\]"),
    ({"residual": {"kp": -4}}, r"kp must be a finite number > 0\. Got: -4"),
    ({"residual": {"kp": 16, "scale": "big"}}, r"scale must be a finite number > 0\. Got: 'big'"),
    ({"residual": {"kp": 16}, "wrapper": {"joints": ["s0"]}},
     r"residual needs the wrapper to guard the env's own joints .*Got: wrapper\.joints \['s0'\]"),
    ({"residual": 16}, r"residual must be a mapping of keyword arguments\. Got: 16"),
])
def test_bad_options_raise_parameter_error(overrides, message):
    with pytest.raises(ParameterError, match=message):
        load_config(ENV, overrides)


def test_bad_config_files_and_run_folders_raise_parameter_error(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("timestep: 10\n")
    with pytest.raises(ParameterError, match=r"keys must be among .*Got: unknown key 'timestep'"):
        load_config(ENV, config_file=bad)
    with pytest.raises(ParameterError, match=r"disturbance must be one of .*Got: 'gust'"):
        prepare(load_config(ENV, {"disturbance": "gust"}))
    # the cart of InvertedPendulum carries a passive pole: a tree dof the inverse dynamics accounts for,
    # so the env is supported once its velocity limit is given
    assert resolve_limits(load_config("InvertedPendulum-v5").replace(wrapper={"dq_max": 5.0}))["dq_max"] == [5.0]
    with pytest.raises(DisturbanceTooLargeError, match=r"wbar must be at most"):
        prepare(load_config(ENV, {"wbar_fraction": 0.34}))
    with pytest.raises(ParameterError, match=r"--resume must name an existing run .*Got: "):
        train.ppo.main(["--env", ENV, "--out", str(tmp_path), "--resume", "--no-progress"])
    with pytest.raises(ParameterError, match=r"run directory must contain config\.json\. Got: "):
        TrainConfig.from_run(tmp_path / "nothing")
    with pytest.raises(ParameterError, match=r"--ppo must be given as KEY=VALUE\. Got: 'n_steps'"):
        train.ppo.main(["--env", ENV, "--ppo", "n_steps"])
    assert train.ppo.cli(train.ppo.main, ["--env", ENV, "--method", "safe", "--out", str(tmp_path)]) == 2
    assert "error: method must be one of" in capsys.readouterr().err
    # the fraction has its own name: the old --wbar (read as rad/s^2 elsewhere) is refused, not guessed
    for entry in (train.ppo.main, train.run.main, compare.main):
        with pytest.raises(ParameterError, match=r"--wbar must be given as --wbar-fraction \(a fraction of ddq_max; "
                                                 r"wbar is the absolute bound in rad/s\^2 in safe_joints\)\. Got: "
                                                 r"--wbar 0\.33"):
            entry(["--env", ENV, "--wbar", "0.33", "--out", str(tmp_path)])


def test_an_existing_run_is_not_overwritten_by_accident(tmp_path):
    run(tmp_path, "robust", 128)
    with pytest.raises(ParameterError, match=r"the run folder must be new .*Got: existing run"):
        run(tmp_path, "robust", 128)
    again = run(tmp_path, "robust", 128, "--overwrite")
    assert again["env_steps"] == 128
    with pytest.raises(ParameterError, match=r"episodes must be an integer >= 1\. Got: 0"):
        evaluate.evaluate(again["run_dir"], episodes=0)
