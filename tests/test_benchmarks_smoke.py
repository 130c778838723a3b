"""The benchmark scripts run (quick settings, ``python -m benchmarks...`` in a subprocess) and report figures.

Each run writes its JSON report with ``--out``; the tests read the figures from it (finite positive
timings and ratios, integer violation counts of 0 where the wrapper guarantees them) and check that
every verdict agrees with its measured value and limit.
"""

from __future__ import annotations

import json
import math
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
TARGET_LINE = re.compile(r"^target: (.+?) (<=|>=|==) (\S+)(.*?)  measured: (\S+).*?  verdict: (met|missed)$", re.M)


def _run(module: str, out: Path, *args: str, ok_codes=(0,)) -> tuple[subprocess.CompletedProcess, dict]:
    proc = subprocess.run([sys.executable, "-m", module, *args, "--out", str(out)], capture_output=True, text=True,
                          timeout=600, cwd=ROOT, check=False)
    assert proc.returncode in ok_codes, proc.stdout[-3000:] + proc.stderr[-3000:]
    name = module.rsplit(".", 1)[-1]
    report = json.loads((out / f"{name}.json").read_text(encoding="utf-8"))
    assert report["script"] == module and report["command"].startswith(f"python -m {module}")
    assert f"# command: python -m {module}" in proc.stdout
    _check_verdicts(proc.stdout, report)
    return proc, report


def _positive(x) -> bool:
    return isinstance(x, (int, float)) and math.isfinite(x) and x > 0


def _check_verdicts(stdout: str, report: dict) -> None:
    """Every target: printed once in the one format, its verdict the comparison of measured and limit."""
    printed = TARGET_LINE.findall(stdout)
    assert len(printed) == len(report["targets"]), stdout
    for target, (figure, op, _, _, measured, verdict) in zip(report["targets"], printed):
        value, limit = target["measured"], target["limit"]
        assert isinstance(value, (int, float)) and math.isfinite(value), target
        expected = {"<=": value <= limit, ">=": value >= limit, "==": value == limit}[target["op"]]
        assert target["met"] is expected and verdict == ("met" if expected else "missed"), target
        assert (figure, op) == (target["figure"], target["op"]) and math.isclose(float(measured), value, rel_tol=0.01,
                                                                                 abs_tol=0.01)
    if report["targets"]:
        met = sum(t["met"] for t in report["targets"])
        assert f"summary: {met} of {len(report['targets'])} targets met" in stdout


def test_report_prints_one_target_format_and_writes_json(tmp_path, monkeypatch, capsys):
    monkeypatch.syspath_prepend(str(ROOT))
    from benchmarks import harness

    stats = harness.summary([1.0, 2.0, 3.0, 4.0, 5.0])
    assert stats["median"] == 3.0 and stats["q1"] == 2.0 and stats["q3"] == 4.0 and stats["iqr"] == 2.0
    assert harness.summary([7.0])["iqr"] == 0.0
    report = harness.Report("benchmarks.speed.example", ["--x", "1"])
    assert report.target("ratio", 1.18, "<=", 1.25) and not report.target("count", 3, "==", 0, fmt="d")
    report.table("rows", ["name", "us"], [["a", 1.234]], ["", ".1f"])
    assert report.finish(str(tmp_path), check=True) == 1 and report.finish(None) == 0
    out = capsys.readouterr().out
    assert "# command: python -m benchmarks.speed.example --x 1" in out
    assert "target: ratio <= 1.25  measured: 1.18  verdict: met" in out
    assert "target: count == 0  measured: 3  verdict: missed" in out
    assert "summary: 1 of 2 targets met; missed: count" in out and re.search(r"^a\s+1\.2$", out, re.M)
    written = json.loads((tmp_path / "example.json").read_text())
    assert written["tables"]["rows"] == [{"name": "a", "us": 1.234}] and len(written["targets"]) == 2


def test_bench_bounds_quick_reports_every_figure_and_check_sets_the_exit_code(tmp_path):
    proc, report = _run("benchmarks.speed.bench_bounds", tmp_path, "--quick", "--check", ok_codes=(0, 1))
    assert proc.returncode == (1 if any(not t["met"] for t in report["targets"]) else 0)
    assert "NUMBA_NUM_THREADS = 1" in proc.stdout and "kernel parallel = False" in proc.stdout
    figures = {name: f["value"] for name, f in report["figures"].items()}
    for name in ("throughput", "latency", "plain_python_per_joint", "plain_python_per_call", "speedup_per_joint",
                 "speedup_per_call"):
        assert _positive(figures[name]), name
    # the child really ran the uncompiled source and got the same numbers
    assert figures["max_difference"] == 0
    assert "(JIT disabled in the worker: True)" in proc.stdout
    assert [(t["figure"], t["op"], t["limit"]) for t in report["targets"]] == [("throughput", ">=", 20.0),
                                                                              ("latency", "<=", 10.0)]


def test_bench_wrapper_quick_reports_a_paired_ratio_per_case(tmp_path):
    _, report = _run("benchmarks.speed.bench_wrapper", tmp_path, "--quick")
    rows = report["tables"]["cases"]
    assert [(r["env"], r["mode"]) for r in rows] == [("Pusher-v5", "acceleration"), ("Pusher-v5", "native"),
                                                     ("Reacher-v5", "acceleration"),
                                                     ("SafeJoints/PandaReach-v0", "acceleration"),
                                                     ("SafeJoints/PandaReach-v0", "native")]
    for row in rows:
        assert all(_positive(row[k]) for k in ("raw_us", "wrapped_us", "ratio", "paired")), row
        assert math.isclose(row["ratio"], row["wrapped_us"] / row["raw_us"], rel_tol=1e-9)
    assert [t["limit"] for t in report["targets"]] == [1.2, 1.3, 1.3, 1.3, 1.3]
    assert [t["measured"] for t in report["targets"]] == [r["paired"] for r in rows]


def test_single_joint_comparison_counts(tmp_path):
    proc, report = _run("benchmarks.safety.single_joint_comparison", tmp_path, "--steps", "1500")
    assert "A *violation* is a step" in proc.stdout
    rows = report["tables"]["rollouts"]
    assert len(rows) == 18
    for row in rows:
        for key in ("pos_violation_steps", "vel_violation_steps"):
            assert isinstance(row[key], int) and row[key] >= 0
        if row["method"] == "robust":
            assert row["pos_violation_steps"] == 0 and row["vel_violation_steps"] == 0, row
    # the worst case of paper Fig. 5: the non-robust viability method crosses q_max
    fig5 = next(r for r in rows if (r["method"], r["disturbance"], r["command"]) == ("viability", "max", "upper"))
    assert fig5["pos_violation_steps"] > 0
    assert report["targets"] == [{"figure": "robust violating steps", "op": "==", "limit": 0, "measured": 0,
                                  "unit": "", "met": True}]
    assert "18 rollouts of 1,500 steps" in proc.stdout


@pytest.mark.slow  # a fresh process compiles the wrapper's kernels (~40-60 s); CI keeps bench_wrapper's
def test_bench_training_reports_both_rates_and_the_ratio(tmp_path):
    """One warm-up and one timed PPO run per method (one 2000-step rollout each on ArmReach-v0)."""
    _, report = _run("benchmarks.speed.bench_training", tmp_path, "--timesteps", "2000", "--repeats", "1",
                     "--warmup", "2000")
    none = report["figures"]["none_env_steps_per_s"]["value"]["median"]
    robust = report["figures"]["robust_env_steps_per_s"]["value"]["median"]
    ratio = report["figures"]["ratio"]["value"]
    assert _positive(none) and _positive(robust) and _positive(ratio)
    assert math.isclose(ratio, robust / none, rel_tol=1e-9)
    assert report["targets"][0]["figure"] == "ratio robust / none" and report["targets"][0]["limit"] == 0.8


def test_reach_reference_tells_servo_envs_apart(monkeypatch):
    """PandaReach's controllers act through its servos (targets), ArmReach's through torques."""
    monkeypatch.syspath_prepend(str(ROOT))
    from benchmarks.safety import reach_reference

    assert reach_reference.is_servo_env("SafeJoints/PandaReach-v0")
    assert not reach_reference.is_servo_env("SafeJoints/ArmReach-v0")


@pytest.mark.slow  # a fresh process compiles the wrapper's kernels (~40-60 s); CI keeps bench_wrapper's
def test_reach_reference_quick(tmp_path):
    """Two episodes, one gain: the limit-respecting PD controller never violates, the unconstrained one does."""
    _, report = _run("benchmarks.safety.reach_reference", tmp_path, "--episodes", "2", "--gains", "100",
                     "--brake-fractions", "0.5")
    rows = {r["controller"]: r for r in report["tables"]["controllers"]}
    assert set(rows) == {"pd_clipped_robust", "brake_clipped_robust", "pd_target_none"}
    assert rows["pd_clipped_robust"]["kp"] == rows["pd_target_none"]["kp"] == 100
    assert rows["brake_clipped_robust"]["kp"] == 0.5 and rows["brake_clipped_robust"]["violations"] == 0
    assert rows["pd_clipped_robust"]["violations"] == 0 and isinstance(rows["pd_clipped_robust"]["violations"], int)
    assert rows["pd_target_none"]["violations"] > 0
    assert _positive(report["figures"]["unavoidable_cost"]["value"])


@pytest.mark.slow  # a fresh process compiles the wrapper's kernels (~40-60 s); CI keeps bench_wrapper's
def test_wrapper_safety_quick_counts_no_robust_violation_on_reacher(tmp_path):
    """500 steps per row on Reacher-v5 (no contacts on the arm): the robust wrapper never leaves the limits."""
    _, report = _run("benchmarks.safety.wrapper_safety", tmp_path, "--quick", "--envs", "Reacher-v5")
    a, b = report["tables"]["(a) random policy"], report["tables"]["(b) disturbance"]
    assert [r["variant"] for r in a] == ["wrapped", "unwrapped"]
    assert [(r["disturbance"], r["method"]) for r in b] == [(d, m) for d in ("uniform", "adversarial")
                                                            for m in ("robust", "viability", "naive")]
    for row in a + b:
        assert row["steps"] == 500 and isinstance(row["bad_substeps"], int) and row["substeps"] >= 0
    assert a[0]["bad_substeps"] == 0 and all(r["bad_substeps"] == 0 for r in b if r["method"] == "robust")
    (c,) = report["tables"]["(c) realised acceleration"]
    assert math.isfinite(c["max_abs_realised_minus_commanded_rad_s2"])


@pytest.mark.slow  # a fresh process compiles the wrapper's kernels (~40-60 s); CI keeps bench_wrapper's
def test_callback_recorder_sees_no_violation_on_reacher(tmp_path):
    proc, report = _run("benchmarks.safety.callback_recorder", tmp_path, "--steps", "300", "--envs", "Reacher-v5",
                        "--seeds", "0,1")
    (runs, calls) = report["targets"]
    assert runs["figure"] == "recorded violations" and runs["measured"] == 0 and isinstance(runs["measured"], int)
    assert calls["measured"] == 0 and proc.returncode == 0
    for row in report["tables"]["runs"]:
        assert row["calls_per_step"] == row["expected_per_step"] and row["violations"] == 0


@pytest.mark.slow  # the cold child compiles every kernel into an empty cache: ~45 s
def test_cold_start_reports_the_seconds_to_the_first_step_cold_and_warm(tmp_path):
    _, report = _run("benchmarks.speed.cold_start", tmp_path, "--env", "Pusher-v5")
    cold, warm = report["tables"]["cold_start"]
    assert [(r["env"], r["code"], r["cache"]) for r in (cold, warm)] == [("Pusher-v5", "current", "cold"),
                                                                        ("Pusher-v5", "current", "warm")]
    for row in (cold, warm):
        assert _positive(row["first_step_s"])
        assert math.isclose(row["import_s"] + row["build_s"] + row["first_step_s"], row["total_s"], rel_tol=1e-9)
    assert warm["total_s"] < cold["total_s"]
    assert [t["figure"] for t in report["targets"]] == ["Pusher-v5 cold s", "Pusher-v5 warm s"]
