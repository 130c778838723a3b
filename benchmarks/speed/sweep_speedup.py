"""Steps/s of one safety-sweep cell with this code and with an older checkout, side by side.

The cell is the one whose throughput users see when they measure safety: SingleJoint-v0 (RK4, 10
substeps a step) behind ``DisturbanceWrapper`` (uniform, ``wbar = 0.33 ddq_max``) and
``SafeJointsWrapper(method="robust")``, counted by the independent ``SubstepViolationMonitor``,
stepped by the sweep's uniform random policy: ``train.safety_sweep.run_cell`` of each code, so each
checkout measures its own sweep. Each child process first runs a short warm-up cell (numba
compiles at the first step, and ``run_cell`` times from its first step), then ``--reps`` timed
cells; rounds alternate baseline, current, baseline, current, so both see the same machine load.
The child processes and their alternation are :func:`benchmarks.harness.alternate_children`'s.
The speed-up is the ratio of the medians of steps/s (target >= 3x over the code the speed issue was
filed against, ``dcd27b8``), printed as ``target: sweep cell speed-up over the baseline >= 3.00
measured: ...  verdict: met|missed``.

    git worktree add --detach /tmp/engine/filed dcd27b8
    python -m benchmarks.speed.sweep_speedup --baseline /tmp/engine/filed --cpu 1
    python -m benchmarks.speed.sweep_speedup --baseline /tmp/engine/filed --out runs/bench   # + JSON
"""

from __future__ import annotations

import argparse
import os
import sys

from benchmarks import harness

SCRIPT = "benchmarks.speed.sweep_speedup"
TARGET = 3.0  # steps/s over the baseline
CELL = ("SafeJoints/SingleJoint-v0", "uniform", "random", "robust")
WBAR_FRACTION = 0.33  # the sweep's default disturbance bound, a fraction of ddq_max
WARMUP_STEPS = 500  # enough for every kernel to compile (episodes are 50 steps)


def _worker(reps: int, steps: int) -> None:
    """In a child process: a warm-up cell, then ``reps`` timed cells of ``steps`` steps, of the code under test."""
    import warnings  # noqa: PLC0415

    warnings.filterwarnings("ignore")
    import mujoco  # noqa: PLC0415

    from train.safety_sweep import run_cell  # noqa: PLC0415 - the code under test's own sweep

    run_cell(*CELL, WARMUP_STEPS, WBAR_FRACTION, 0)
    rows = [run_cell(*CELL, steps, WBAR_FRACTION, rep + 1) for rep in range(reps)]
    harness.worker_output({"steps_per_s": [r["steps_per_s"] for r in rows],
                           "violating_substeps": sum(r["violating_substeps"] for r in rows),
                           "mujoco": mujoco.__version__})


def main(argv: list[str] | None = None) -> int:
    if argv is None and sys.argv[1:2] == [harness.WORKER_FLAG]:
        _worker(int(sys.argv[2]), int(sys.argv[3]))
        return 0
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--baseline", required=True, help="directory of the older code (a git worktree)")
    parser.add_argument("--reps", type=int, default=3, help="timed cells per child (default 3)")
    parser.add_argument("--steps", type=int, default=5000, help="env steps per timed cell (default 5000)")
    parser.add_argument("--rounds", type=int, default=2, help="baseline/current rounds (default 2)")
    parser.add_argument("--cpu", type=int, help="pin this process and its children to one CPU")
    harness.add_out_argument(parser)
    args = parser.parse_args(argv)
    if args.cpu is not None:
        os.sched_setaffinity(0, {args.cpu})
    report = harness.Report(SCRIPT, argv)
    print(f"# cell {' / '.join(CELL)}, wbar {WBAR_FRACTION} ddq_max; {args.rounds} rounds x {args.reps} cells x "
          f"{args.steps} steps per code, after a {WARMUP_STEPS}-step warm-up cell", flush=True)

    def show(k: int, name: str, result: dict) -> None:
        print(f"round {k + 1} {name:<8} mujoco {result['mujoco']}: "
              f"{', '.join(f'{r:.0f}' for r in result['steps_per_s'])} steps/s, "
              f"{result['violating_substeps']} violating substeps", flush=True)

    results = harness.alternate_children(SCRIPT, [args.reps, args.steps], args.baseline, args.rounds, show)
    rates = {name: [r for result in rs for r in result["steps_per_s"]] for name, rs in results.items()}
    before, after = harness.median(rates["baseline"]), harness.median(rates["current"])
    report.table("codes", ["code", "steps/s", "us/step"],
                 [[name, rate, 1e6 / rate] for name, rate in (("baseline", before), ("current", after))],
                 ["", ".0f", ".1f"])
    report.data.update({name: {"steps_per_s": harness.summary(r), "violating_substeps":
                               sum(x["violating_substeps"] for x in results[name])} for name, r in rates.items()})
    report.target("sweep cell speed-up over the baseline", after / before, ">=", TARGET)
    return report.finish(args.out)


if __name__ == "__main__":
    sys.exit(main())
