"""The benchmark scripts run and print their figures (quick settings, in a subprocess)."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _run(script: str, *args: str) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in (str(ROOT), os.environ.get("PYTHONPATH", "")) if p))
    return subprocess.run([sys.executable, str(ROOT / "benchmarks" / script), *args], capture_output=True, text=True,
                          env=env, timeout=300, cwd=ROOT, check=False)


def test_bench_bounds_quick_prints_every_figure():
    proc = _run("bench_bounds.py", "--quick")
    assert proc.returncode == 0, proc.stderr
    out = proc.stdout
    assert "NUMBA_NUM_THREADS = 1" in out and "kernel parallel = False" in out
    assert re.search(r"\(a\) throughput, 100,000 states x 7 joints.*\d+\.\d M joint-bounds/s\s+>= 20 M/s\s+(PASS|FAIL)",
                     out)
    assert re.search(r"\(b\) latency, one 7-joint state.*\d+\.\d\d µs/call\s+<= 10 µs\s+(PASS|FAIL)", out)
    assert re.search(r"\(c\) plain Python \(NUMBA_DISABLE_JIT=1\), per joint\s+\d+\.\d\d µs/joint", out)
    assert re.search(r"plain Python, one 7-joint state.*\d+\.\d\d µs/call", out)
    assert re.search(r"speed-up of the compiled kernel over plain Python: [\d,]+x per joint", out)
    # the subprocess really ran the uncompiled source and got the same numbers
    assert "max |difference| = 0 rad/s² (JIT disabled in the worker: True)" in out
    assert re.search(r"summary: (all targets met|FAIL: )", out)


def test_bench_bounds_check_flag_sets_the_exit_code():
    proc = _run("bench_bounds.py", "--quick", "--check")
    failed = "summary: FAIL" in proc.stdout
    assert proc.returncode == (1 if failed else 0), proc.stdout + proc.stderr


def test_single_joint_comparison_table():
    proc = _run("single_joint_comparison.py", "--steps", "1500")
    assert proc.returncode == 0, proc.stderr
    out = proc.stdout
    assert "A *violation* is a step" in out
    rows = [line for line in out.splitlines() if re.match(r"(naive|viability|robust)\s{2,}", line)]
    assert len(rows) == 18
    for line in rows:
        cells = re.split(r"\s{2,}", line.strip())
        assert len(cells) == 7, line
        if cells[0] == "robust":
            assert cells[3] == "0" and cells[4] == "0", line
    # the worst case of paper Fig. 5: the non-robust viability method crosses q_max
    fig5 = next(r for r in rows if r.startswith("viability") and "+wbar every step" in r and "upper bound" in r)
    assert int(re.split(r"\s{2,}", fig5.strip())[3].replace(",", "")) > 0
    assert "robust: no violation in any rollout. 18 rollouts of 1,500 steps" in out


def test_bench_training_prints_both_rates_and_the_ratio():
    """One warm-up and one timed PPO run per method (one 2000-step rollout each on ArmReach-v0)."""
    proc = _run("bench_training.py", "--timesteps", "2000", "--repeats", "1", "--warmup", "2000")
    assert proc.returncode == 0, proc.stderr[-2000:]
    rates = {m: float(v) for m, v in re.findall(r"^  (none|robust)\s+(\d+) env steps/s", proc.stdout, re.M)}
    assert set(rates) == {"none", "robust"} and all(v > 0 for v in rates.values())
    ratio = float(re.search(r"ratio robust / none = ([\d.]+)", proc.stdout).group(1))
    assert abs(ratio - rates["robust"] / rates["none"]) < 0.01


def test_reach_reference_tells_servo_envs_apart():
    """PandaReach's controllers act through its servos (targets), ArmReach's through torques."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("reach_reference", ROOT / "benchmarks" / "reach_reference.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    assert module.is_servo_env("SafeJoints/PandaReach-v0")
    assert not module.is_servo_env("SafeJoints/ArmReach-v0")


def test_reach_reference_quick():
    """Two episodes, one gain: the limit-respecting PD controller never violates, the unconstrained one does."""
    proc = _run("reach_reference.py", "--episodes", "2", "--gains", "100")
    assert proc.returncode == 0, proc.stderr[-2000:]
    rows = dict(re.findall(r"^(pd_clipped_robust|pd_target_none)\s+100\s+\S+\s+\S+\s+(\d+)$", proc.stdout, re.M))
    assert rows["pd_clipped_robust"] == "0" and int(rows["pd_target_none"]) > 0
    assert re.search(r"unavoidable cost of any limit-respecting policy: \d+\.\d per episode", proc.stdout)


@pytest.mark.slow  # a fresh process compiles the substep kernels: ~45 s
def test_cold_start_prints_the_seconds_to_the_first_step():
    proc = _run("cold_start.py", "--env", "Pusher-v5")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    row = re.search(r"^Pusher-v5\s+current\s+(\d+\.\d)\s+(\d+\.\d)\s+(\d+\.\d)\s+(\d+\.\d)\s*$", proc.stdout, re.M)
    assert row is not None, proc.stdout
    import_s, build_s, first_step_s, total_s = map(float, row.groups())
    assert first_step_s > 0 and abs(import_s + build_s + first_step_s - total_s) < 0.25
