"""Seconds from a fresh process to its first wrapped env step, with an empty and with a warm kernel cache.

Each measurement is a child process (:func:`benchmarks.harness.start_child`) that imports
``gymnasium``, ``numpy`` and ``safe_joints``, wraps the env, resets it and takes one float32 step;
the table gives the seconds of each part (``import_s``, ``build_s``: wrap and reset,
``first_step_s``) and their sum (``total_s``). Per env, the first child runs with an empty
``SAFE_JOINTS_CACHE_DIR`` (``cold``: numba compiles every kernel and saves it), the next with the
same folder (``warm``: every kernel loaded; this is what a rerun of a script or a vector env's
worker sees). A fresh folder per env, so each cold figure is that env's whole compilation.
Targets: warm <= 2 s, cold <= 25 s. ``--baseline DIR`` runs the same children on the code in
``DIR`` (e.g. a git worktree of an older commit) beside them, pinned one per CPU::

    python -m benchmarks.speed.cold_start
    python -m benchmarks.speed.cold_start --env Pusher-v5 --baseline /tmp/base
    python -m benchmarks.speed.cold_start --out runs/bench   # + runs/bench/cold_start.json
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time

from benchmarks import harness

SCRIPT = "benchmarks.speed.cold_start"
ENVS = ("Pusher-v5", "Reacher-v5", "SafeJoints/ArmReach-v0", "SafeJoints/PandaReach-v0:native")
CACHE_VARIABLE = "SAFE_JOINTS_CACHE_DIR"


def _worker(spec: str) -> None:
    """In a child process: seconds to import, to build and reset the wrapped env, and to take its first step
    (``spec``: an env id, ``:native`` for native actions)."""
    import warnings  # noqa: PLC0415

    t0 = time.perf_counter()
    warnings.filterwarnings("ignore")
    import gymnasium as gym  # noqa: PLC0415
    import numpy as np  # noqa: PLC0415

    from safe_joints import SafeJointsWrapper  # noqa: PLC0415

    env_id, _, action = spec.partition(":")
    if env_id.startswith("SafeJoints/"):
        import envs  # noqa: F401, PLC0415 - registers the SafeJoints envs
    t1 = time.perf_counter()
    # the project's envs declare their own limits; Gymnasium's get the benchmarks' dq_max = 1 rad/s
    limits = {} if env_id.startswith("SafeJoints/") else {"dq_max": 1.0}
    env = SafeJointsWrapper(gym.make(env_id), action=action or "acceleration", **limits)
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
    codes = [("current", str(harness.REPO))] + ([("baseline", args.baseline)] if args.baseline else [])
    pinned = cpus if len(cpus) == 2 and len(codes) == 2 else [None] * len(codes)
    with tempfile.TemporaryDirectory(prefix="cold_start_") as scratch:
        for env_id in args.env or ENVS:
            caches = {name: os.path.join(scratch, f"{name}_{len(rows)}") for name, _ in codes}
            for state in ("cold", "warm"):
                procs = [(name, code, harness.start_child(SCRIPT, [env_id], code, cpu,
                                                          env={CACHE_VARIABLE: caches[name]}))
                         for (name, code), cpu in zip(codes, pinned)]
                for name, code, proc in procs:
                    r = harness.child_result(proc, code)
                    total = r["import"] + r["build"] + r["first_step"]
                    rows.append([env_id, name, state, r["import"], r["build"], r["first_step"], total])
                    print(f"# {env_id} {name} {state}: {total:.1f} s to the first step", flush=True)
                    if name == "current":
                        report.target(f"{env_id} {state} s", total, "<=", 2.0 if state == "warm" else 25.0, "s", ".1f")
    report.table("cold_start", ["env", "code", "cache", "import_s", "build_s", "first_step_s", "total_s"], rows,
                 ["", "", "", ".1f", ".1f", ".1f", ".1f"])
    return report.finish(args.out)


if __name__ == "__main__":
    sys.exit(main())
