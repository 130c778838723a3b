"""Off-policy training (SAC, TD3) end to end: exact violation counts, resume with the replay buffer,
evaluation of a SAC model, ``train.compare --algo``.

Tiny runs (a few hundred env steps of SafeJoints/SingleJoint-v0, 2 envs, 16-unit networks, one
gradient step per 2 env steps), so the file takes seconds, not minutes.
"""

from __future__ import annotations

import json
from pathlib import Path

import gymnasium as gym
import pytest
from stable_baselines3.common.save_util import load_from_pkl

import train.ppo
import train.run
from safe_joints import ParameterError
from train import compare, evaluate
from train.config import TrainConfig, load_config
from train.make import make_vec
from train.throughput import steady_steps_per_s

ENV = "SafeJoints/SingleJoint-v0"


def fast(algo: str) -> list[str]:
    return ["--n-envs", "2", "--checkpoint-every", "200", "--no-progress", "--quiet",
            f"--{algo}", "learning_starts=64", f"--{algo}", "batch_size=32", f"--{algo}", "buffer_size=1000",
            f"--{algo}", "policy_kwargs={net_arch: [16]}"]


class Recount(gym.Wrapper):
    """Counts, independently of train/callbacks.py, what the monitor reports to the agent (steps and resets)."""

    totals = {"steps": 0, "violations": 0, "violating_steps": 0}
    crash_at: int | None = None  # env steps (all envs together) after which a step raises

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        if "monitor" in info:  # the monitor reports a reset that simulated substeps
            Recount.totals["violations"] += info["monitor"]["violations"]
        return obs, info

    def step(self, action):
        if Recount.crash_at is not None and Recount.totals["steps"] >= Recount.crash_at:
            raise RuntimeError("simulated crash")
        obs, reward, terminated, truncated, info = self.env.step(action)
        v = info["monitor"]["violations"]
        Recount.totals["steps"] += 1
        Recount.totals["violations"] += v
        Recount.totals["violating_steps"] += int(v > 0)
        return obs, reward, terminated, truncated, info


@pytest.fixture
def recount(monkeypatch):
    monkeypatch.setattr(train.run, "make_vec", lambda cfg, extra_wrapper=None: make_vec(cfg, extra_wrapper=Recount))
    Recount.totals.update(steps=0, violations=0, violating_steps=0)
    Recount.crash_at = None
    return Recount


def run(tmp_path: Path, algo: str, method: str, timesteps: int, *extra: str) -> dict:
    return train.run.main(["--algo", algo, "--env", ENV, "--method", method, "--timesteps", str(timesteps),
                           "--seed", "0", "--out", str(tmp_path), *fast(algo), *extra])


@pytest.mark.parametrize(("algo", "method"), [("sac", "robust"), ("td3", "robust"), ("sac", "none")])
def test_off_policy_training_counts_every_violation(tmp_path, recount, algo, method):
    summary = run(tmp_path, algo, method, 300)
    run_dir = Path(summary["run_dir"])
    assert run_dir.name == f"SingleJoint-v0_{algo}_{method}_wbarfrac0.33_uniform_s0"
    safety = json.loads((run_dir / "safety.json").read_text())
    assert safety["env_steps"] == safety["num_timesteps"] == recount.totals["steps"] == 300
    assert safety["cumulative_violations"] == recount.totals["violations"]
    assert safety["violating_steps"] == recount.totals["violating_steps"]
    if method == "robust":
        assert safety["cumulative_violations"] == 0 and safety["episodes_with_violation"] == 0
    else:  # random actions before learning_starts and the disturbance push the joint out
        assert safety["cumulative_violations"] > 0
    cfg = TrainConfig.from_run(run_dir)
    assert cfg.algo == algo and cfg.n_envs == 2 and cfg.algo_kwargs["learning_starts"] == 64
    assert (run_dir / "model.zip").is_file() and (run_dir / "replay_buffer.pkl").is_file()
    assert not list((run_dir / "checkpoints").glob("*replay_buffer*"))  # model.zip's buffer supersedes them


def test_sac_resumes_from_a_checkpoint_with_its_replay_buffer(tmp_path, recount):
    recount.crash_at = 260  # dies after the checkpoint at 200 env steps
    with pytest.raises(RuntimeError, match="simulated crash"):
        run(tmp_path, "sac", "none", 400)
    run_dir = tmp_path / "SingleJoint-v0_sac_none_wbarfrac0.33_uniform_s0"
    point = train.run.find_resume_point(run_dir)
    assert point.steps == 200 and point.model.name == "rl_model_200_steps.zip"
    assert point.replay_buffer.name == "rl_model_replay_buffer_200_steps.pkl"
    # 200 env steps of 2 envs are 100 buffer rows, less the last: SB3 stores a step's transitions after the
    # callbacks (the checkpoint) ran
    assert load_from_pkl(point.replay_buffer).size() == 99
    start = point.safety
    recount.crash_at = None
    recount.totals.update(steps=0, violations=0, violating_steps=0)
    final = train.run.main(["--resume", str(run_dir), "--no-progress", "--quiet"])
    assert final["env_steps"] == 400 and recount.totals["steps"] == 200
    assert final["cumulative_violations"] == start["cumulative_violations"] + recount.totals["violations"] > 0
    assert final["violating_steps"] == start["violating_steps"] + recount.totals["violating_steps"]
    # the resumed run learned from the checkpoint's transitions too: 99 restored + 100 new rows
    assert load_from_pkl(run_dir / "replay_buffer.pkl").size() == 199
    with pytest.raises(ParameterError, match=r"--resume must continue with the run's own algorithm 'sac'\. "
                                             r"Got: 'ppo'"):
        train.ppo.main(["--resume", str(run_dir), "--timesteps", "600"])


def test_evaluate_loads_a_sac_model(tmp_path):
    run_dir = Path(run(tmp_path, "sac", "robust", 200)["run_dir"])
    summary = evaluate.main([str(run_dir), "--episodes", "2", "--disturbance", "worst_case", "--seed", "3"])
    assert summary["settings"]["algo"] == "sac" and summary["episodes"] == 2
    assert summary["steps"] == 2 * 50 and summary["violations"] == 0
    assert json.loads((run_dir / "eval_worst_case.json").read_text())["settings"]["algo"] == "sac"


def test_compare_parses_the_algorithm_and_its_settings(tmp_path, monkeypatch):
    seen = []

    def capture(configs, **kwargs):
        seen.extend(configs)
        raise KeyboardInterrupt  # stop before training

    monkeypatch.setattr(compare, "run_grid", capture)
    with pytest.raises(KeyboardInterrupt):
        compare.main(["--algo", "td3", "--env", ENV, "--methods", "none,robust", "--seeds", "0,1", "--timesteps",
                      "300", "--td3", "learning_starts=10", "--wbar-fraction", "0.2", "--out", str(tmp_path)])
    assert [(c.algo, c.method, c.seed) for c in seen] == [("td3", m, s) for m in ("none", "robust") for s in (0, 1)]
    assert all(c.td3["learning_starts"] == 10 and c.td3["action_noise"]["type"] == "normal" for c in seen)
    assert all(c.wbar_fraction == 0.2 and c.n_envs == 1 for c in seen)
    assert seen[0].name == "SingleJoint-v0_td3_none_wbarfrac0.2_uniform_s0"
    with pytest.raises(ParameterError, match=r"algo must be one of \['ppo', 'sac', 'td3'\]\. Got: 'dqn'"):
        compare.main(["--algo", "dqn", "--env", ENV, "--out", str(tmp_path)])


def test_a_run_folder_from_before_algo_existed_loads_as_ppo(tmp_path):
    data = load_config(ENV, {"method": "robust"}).to_dict()
    for key in ("algo", "sac", "td3"):
        del data[key]
    data["wbar"] = data.pop("wbar_fraction")
    data["limits"] = {"joints": ["hinge"], "alpha": 0.33}
    (tmp_path / "config.json").write_text(json.dumps(data))
    cfg = TrainConfig.from_run(tmp_path)
    assert cfg.algo == "ppo" and cfg.wbar_fraction == 0.33
    assert cfg.limits == {"joints": ["hinge"], "wbar_fraction": 0.33}


def test_steady_throughput_leaves_out_the_first_row_of_every_segment(tmp_path):
    rows = [(100, 30), (200, 31), (300, 33),  # first segment: 200 steps in 3 s after its first row
            (400, 20), (600, 22)]  # resumed (time restarts): 200 steps in 2 s
    (tmp_path / "progress.csv").write_text("time/total_timesteps,time/time_elapsed\n" +
                                           "".join(f"{s},{t}\n" for s, t in rows))
    assert steady_steps_per_s(tmp_path) == pytest.approx(400 / 5)
    assert steady_steps_per_s(tmp_path, until=400) == pytest.approx(200 / 3)
    assert steady_steps_per_s(tmp_path / "missing") is None


def test_a_run_folder_with_the_old_wrapper_wbar_key_loads_it_as_wbar(tmp_path):
    data = load_config(ENV, {"method": "robust"}).to_dict()
    data["wrapper_wbar"] = {"hinge": 1.5}
    del data["wbar"]
    (tmp_path / "config.json").write_text(json.dumps(data))
    assert TrainConfig.from_run(tmp_path).wbar == {"hinge": 1.5}
