"""Seconds from a fresh process to its first wrapped env step (numba compiles the substep kernels then).

The substep kernels call MuJoCo through ctypes, which numba cannot cache on disk, so every process
(every ``SubprocVecEnv`` worker, every ``train.compare`` job) compiles them at its first wrapped
step. Each measurement is a child process (:func:`benchmarks.harness.start_child`) that imports
``gymnasium``, ``numpy`` and ``safe_joints``, wraps the env, resets it and takes one float32 step;
the table gives the seconds of each part (``import_s``, ``build_s``: wrap and reset,
``first_step_s``) and their sum (``total_s``). ``--baseline DIR`` runs the same child on the code in
``DIR`` (e.g. a git worktree of an older commit) at the same time, one child per CPU when two are
available, so both see the same machine::

    python -m benchmarks.speed.cold_start
    python -m benchmarks.speed.cold_start --baseline /tmp/base --env Pusher-v5
    python -m benchmarks.speed.cold_start --env Pusher-v5 --out runs/bench   # + runs/bench/cold_start.json
"""

from __future__ import annotations

import argparse
import os
import sys
import time

from benchmarks import harness

SCRIPT = "benchmarks.speed.cold_start"
ENVS = ("Pusher-v5", "Reacher-v5")


def _worker(env_id: str) -> None:
    """In a child process: seconds to import, to build and reset the wrapped env, and to take its first step."""
    import warnings  # noqa: PLC0415

    t0 = time.perf_counter()
    warnings.filterwarnings("ignore")
    import gymnasium as gym  # noqa: PLC0415
    import numpy as np  # noqa: PLC0415

    from safe_joints import SafeJointsWrapper  # noqa: PLC0415

    t1 = time.perf_counter()
    env = SafeJointsWrapper(gym.make(env_id), dq_max=1.0)
    env.reset(seed=0)
    t2 = time.perf_counter()
    env.step(np.zeros(env.action_space.shape, np.float32))
    t3 = time.perf_counter()
    harness.worker_output({"import": t1 - t0, "build": t2 - t1, "first_step": t3 - t2})


def main(argv: list[str] | None = None) -> int:
    if argv is None and sys.argv[1:2] == [harness.WORKER_FLAG]:
        _worker(sys.argv[2])
        return 0
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--env", action="append", help=f"env id (repeatable; default: {', '.join(ENVS)})")
    parser.add_argument("--baseline", help="directory of other code measured at the same time")
    harness.add_out_argument(parser)
    args = parser.parse_args(argv)
    cpus = sorted(os.sched_getaffinity(0))[:2] if hasattr(os, "sched_getaffinity") else []
    report = harness.Report(SCRIPT, argv)
    rows = []
    for env_id in args.env or ENVS:
        codes = [("current", str(harness.REPO))] + ([("baseline", args.baseline)] if args.baseline else [])
        pinned = cpus if len(cpus) == 2 and len(codes) == 2 else [None] * len(codes)
        procs = [(name, code, harness.start_child(SCRIPT, [env_id], code, cpu))
                 for (name, code), cpu in zip(codes, pinned)]
        for name, code, proc in procs:
            r = harness.child_result(proc, code)
            rows.append([env_id, name, r["import"], r["build"], r["first_step"],
                         r["import"] + r["build"] + r["first_step"]])
            print(f"# {env_id} {name}: {rows[-1][-1]:.1f} s to the first step", flush=True)
    report.table("cold_start", ["env", "code", "import_s", "build_s", "first_step_s", "total_s"], rows,
                 ["", "", ".1f", ".1f", ".1f", ".1f"])
    return report.finish(args.out)


if __name__ == "__main__":
    sys.exit(main())
