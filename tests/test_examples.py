"""Every script in examples/ runs with short settings and prints what its docstring promises."""

from __future__ import annotations

import runpy
from pathlib import Path

import numpy as np
import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def _main(name: str):
    return runpy.run_path(str(EXAMPLES / name), run_name="examples_smoke")["main"]


def test_every_example_has_a_smoke_test():
    tested = {"train_sac.py", "evaluate_sb3_model.py", "calibrate_wbar.py", "wrap_your_robot.py"}
    assert {p.name for p in EXAMPLES.glob("*.py")} == tested


def test_train_sac_explores_without_violations(capsys):
    result = _main("train_sac.py")(["--steps", "300"])
    assert result["training_violations"] == 0 and result["all_violations"] == 0
    assert result["substeps"] > 0
    assert "violating joint x substeps while exploring: 0" in capsys.readouterr().out


def test_evaluate_sb3_model_guards_a_raw_policy(capsys, tmp_path):
    import gymnasium as gym
    from stable_baselines3 import PPO

    import envs  # noqa: F401

    model = PPO("MlpPolicy", gym.make("SafeJoints/ArmReach-v0"), n_steps=64, batch_size=32, seed=0, verbose=0)
    model.learn(total_timesteps=64)
    path = tmp_path / "raw_policy.zip"
    model.save(path)
    result = _main("evaluate_sb3_model.py")([str(path), "--episodes", "1"])
    assert result["guarded"]["violations"] == 0 and result["guarded"]["substeps"] > 0
    assert result["raw"]["violations"] > 0  # an untrained torque policy under a disturbance leaves its limits
    assert "behind SafeJointsWrapper(action='native')" in capsys.readouterr().out


def test_calibrate_wbar_example_finds_an_admissible_wbar_with_no_violations(capsys):
    result = _main("calibrate_wbar.py")(["--probe-steps", "400", "--steps", "600"])
    assert np.all(result["wbar"] > 0)
    assert result["violations_calibrated"] == 0
    out = capsys.readouterr().out
    assert "recommended" in out and "with the calibrated wbar: 0" in out


@pytest.mark.parametrize("argv", [["--steps", "200"]])
def test_wrap_your_robot(argv, capsys):
    result = _main("wrap_your_robot.py")(argv)
    assert result["violations"] == 0 and result["substeps"] > 0
    assert "violating joint x substeps: 0" in capsys.readouterr().out
