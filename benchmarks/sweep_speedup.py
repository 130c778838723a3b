"""Steps/s of one safety-sweep cell with this code and with an older checkout, side by side.

The cell is the one whose throughput users see when they measure safety: SingleJoint-v0 (RK4, 10
substeps a step) behind ``DisturbanceWrapper`` (uniform, ``wbar = 0.33 ddq_max``) and
``SafeJointsWrapper(method="robust")``, counted by the independent ``SubstepViolationMonitor``,
stepped by the sweep's uniform random policy: ``train.safety_sweep.run_cell`` of each code, so each
checkout measures its own sweep. Each child process first runs a short warm-up cell (numba
compiles at the first step, and ``run_cell`` times from its first step), then ``--reps`` timed
cells; rounds alternate baseline, current, baseline, current, so both see the same machine load.
The speed-up is the ratio of the medians (target >= 3x over the code the speed issue was filed
against, ``dcd27b8``).

    git worktree add --detach /tmp/engine/filed dcd27b8
    python benchmarks/sweep_speedup.py --baseline /tmp/engine/filed --cpu 1
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import statistics
import subprocess
import sys
from pathlib import Path

TARGET = 3.0  # steps/s over the baseline
CELL = ("SafeJoints/SingleJoint-v0", "uniform", "random", "robust")
WBAR_FRACTION = 0.33  # the sweep's default disturbance bound, a fraction of ddq_max
WARMUP_STEPS = 500  # enough for every kernel to compile (episodes are 50 steps)


def _worker(reps: int, steps: int) -> None:
    import warnings  # noqa: PLC0415

    warnings.filterwarnings("ignore")
    import mujoco  # noqa: PLC0415

    import safe_joints  # noqa: PLC0415
    from train.safety_sweep import run_cell  # noqa: PLC0415 - the code under test's own sweep

    run_cell(*CELL, WARMUP_STEPS, WBAR_FRACTION, 0)
    rows = [run_cell(*CELL, steps, WBAR_FRACTION, rep + 1) for rep in range(reps)]
    print(json.dumps({"steps_per_s": [r["steps_per_s"] for r in rows],
                      "violating_substeps": sum(r["violating_substeps"] for r in rows),
                      "code": str(Path(safe_joints.__file__).parents[1]), "mujoco": mujoco.__version__}))


def _child(code_dir: str, reps: int, steps: int) -> dict:
    env = dict(os.environ, PYTHONPATH=code_dir)
    out = subprocess.run([sys.executable, str(Path(__file__).resolve()), "--worker", str(reps), str(steps)],
                         env=env, cwd=code_dir, capture_output=True, text=True, check=True).stdout
    result = json.loads(out.strip().splitlines()[-1])
    if Path(result["code"]).resolve() != Path(code_dir).resolve():
        raise RuntimeError(f"the child process measured {result['code']}, not {code_dir}")
    return result


def main(argv: list[str] | None = None) -> int:
    if argv is None and sys.argv[1:2] == ["--worker"]:
        _worker(int(sys.argv[2]), int(sys.argv[3]))
        return 0
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--baseline", required=True, help="directory of the older code (a git worktree)")
    parser.add_argument("--reps", type=int, default=3, help="timed cells per child (default 3)")
    parser.add_argument("--steps", type=int, default=5000, help="env steps per timed cell (default 5000)")
    parser.add_argument("--rounds", type=int, default=2, help="baseline/current rounds (default 2)")
    parser.add_argument("--cpu", type=int, help="pin this process and its children to one CPU")
    args = parser.parse_args(argv)
    if args.cpu is not None:
        os.sched_setaffinity(0, {args.cpu})
    current = str(Path(__file__).resolve().parents[1])
    print(f"# command: python {shlex.join(['benchmarks/sweep_speedup.py', *(sys.argv[1:] if argv is None else argv)])}")
    print(f"# cell {' / '.join(CELL)}, wbar {WBAR_FRACTION} ddq_max; {args.rounds} rounds x {args.reps} cells x "
          f"{args.steps} steps per code, after a {WARMUP_STEPS}-step warm-up cell", flush=True)
    rates: dict[str, list[float]] = {"baseline": [], "current": []}
    for k in range(args.rounds):
        for name, code in (("baseline", args.baseline), ("current", current)):
            result = _child(code, args.reps, args.steps)
            rates[name] += result["steps_per_s"]
            print(f"round {k + 1} {name:<8} mujoco {result['mujoco']}: "
                  f"{', '.join(f'{r:.0f}' for r in result['steps_per_s'])} steps/s, "
                  f"{result['violating_substeps']} violating substeps", flush=True)
    before, after = statistics.median(rates["baseline"]), statistics.median(rates["current"])
    speedup = after / before
    print(f"{'code':<9} {'steps/s':>9} {'us/step':>8}")
    for name, rate in (("baseline", before), ("current", after)):
        print(f"{name:<9} {rate:>9.0f} {1e6 / rate:>8.1f}")
    print(f"speed-up {speedup:.2f}x (target >= {TARGET:.1f}x)  {'PASS' if speedup >= TARGET else 'FAIL'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
