"""The ``safe-joints`` command (``python -m train``): every subcommand's ``--help``, exit status 2 with one
line ``error: ...`` for bad input, old flag spellings naming the new ones, ``--out`` as a folder."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from train.__main__ import SUBCOMMANDS, main

ROOT = Path(__file__).resolve().parents[1]


def _run(args: list[str], timeout: float = 240) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    return subprocess.run([sys.executable, "-m", "train", *args], cwd=ROOT, env=env, capture_output=True, text=True,
                          timeout=timeout)


def test_the_subcommands_are_the_documented_ones():
    assert list(SUBCOMMANDS) == ["train", "evaluate", "compare", "sweep", "calibrate", "paper", "video", "plots",
                                 "quickstart"]


@pytest.mark.parametrize("name", list(SUBCOMMANDS))
def test_every_subcommand_has_help(name, capsys):
    assert main([name, "--help"]) == 0
    out = capsys.readouterr().out
    assert out.startswith(f"usage: safe-joints {name}") and "--help" in out


def test_no_or_an_unknown_subcommand_exits_2(capsys):
    assert main(["--help"]) == 0
    assert "quickstart" in capsys.readouterr().out
    assert main([]) == 2
    assert "usage: safe-joints <subcommand>" in capsys.readouterr().err
    assert main(["trian"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: safe-joints subcommand must be one of ['train', ") and err.endswith("Got: 'trian'\n")


@pytest.mark.parametrize(("argv", "message"), [
    (["video", "--alpha", "0.5"], "--alpha must be given as --wbar-fraction (a fraction of ddq_max"),
    (["calibrate", "--disturbance-fraction", "0.2"], "--disturbance-fraction must be given as --wbar-fraction"),
    (["train", "--wbar", "0.33"], "--wbar must be given as --wbar-fraction"),
    (["compare", "--eval-episodes", "5"], "--eval-episodes must be given as --episodes (evaluation episodes)"),
    (["quickstart", "--eval-episodes", "5"], "--eval-episodes must be given as --episodes"),
    (["sweep", "--env", "SafeJoints/ArmReach-v0"], "--env must be given as --envs (this command takes a comma-"),
    (["compare", "--method", "robust"], "--method must be given as --methods"),
    (["train", "--methods", "robust"], "--methods must be given as --method (this command takes one method)"),
    (["train", "--steps", "100"], "--steps must be given as --timesteps (training env steps"),
    (["sweep", "--timesteps", "100"], "--timesteps must be given as --steps (env steps outside training"),
    (["paper", "--timesteps", "100"], "--timesteps must be given as --steps"),
])
def test_an_old_flag_exits_2_naming_the_new_one(argv, message, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and message in err and err.count("\n") == 1, err


@pytest.mark.parametrize("argv", [["train", "--bogus"], ["evaluate"], ["paper", "--steps", "many"],
                                  ["sweep", "--tim", "3"]])
def test_argparse_errors_are_one_line_and_exit_2(argv, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: safe-joints {argv[0]}: ") and err.count("\n") == 1, err


@pytest.mark.parametrize("name", ["calibrate", "sweep", "video", "paper", "compare"])
def test_out_must_be_a_folder(name, tmp_path, capsys):
    assert main([name, "--out", str(tmp_path / "result.json")]) == 2
    err = capsys.readouterr().err
    assert "argument --out: must be a folder (the command names its files inside)" in err


def test_sweep_writes_its_json_into_the_out_folder(tmp_path, capsys):
    out = tmp_path / "sweep"
    status = main(["sweep", "--envs", "SafeJoints/SingleJoint-v0", "--disturbances", "uniform", "--policies",
                   "random", "--methods", "robust", "--steps", "30", "--jobs", "1", "--out", str(out)])
    assert status == 0
    rows = json.loads((out / "safety_sweep.json").read_text())
    assert [(r["env"], r["method"], r["violating_substeps"]) for r in rows] == [
        ("SafeJoints/SingleJoint-v0", "robust", 0)]
    assert f"wrote {out / 'safety_sweep.json'}" in capsys.readouterr().out


def test_python_dash_m_train_and_the_old_module_alias():
    done = _run(["paper", "--steps", "20", "--no-plots"])
    assert done.returncode == 0 and "Single joint" in done.stdout, done.stderr
    done = _run(["calibrate", "--disturbance-fraction", "0.2"])
    assert done.returncode == 2 and done.stderr.startswith("error: --disturbance-fraction must be given as")
    assert "Traceback" not in done.stderr
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    old = subprocess.run([sys.executable, "-m", "train.reproduce_paper", "--timesteps", "3"], cwd=ROOT, env=env,
                         capture_output=True, text=True, timeout=240)
    assert old.returncode == 2 and "--timesteps must be given as --steps" in old.stderr
    assert "Traceback" not in old.stderr


@pytest.mark.skipif(shutil.which("safe-joints") is None, reason="the console script is not installed")
def test_the_console_script():
    done = subprocess.run(["safe-joints", "--help"], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0 and "subcommands:" in done.stdout
    done = subprocess.run(["safe-joints", "nope"], capture_output=True, text=True, timeout=120)
    assert done.returncode == 2 and done.stderr.startswith("error: ")
