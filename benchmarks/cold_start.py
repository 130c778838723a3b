"""Seconds from a fresh process to its first wrapped env step (numba compiles the substep kernels then).

The substep kernels call MuJoCo through ctypes, which numba cannot cache on disk, so every process
(every ``SubprocVecEnv`` worker, every ``train.compare`` job) compiles them at its first wrapped
step. Each measurement is a child process that imports ``safe_joints``, wraps the env, resets it
and takes one float32 step. ``--baseline DIR`` runs the same child on the code in ``DIR`` (e.g. a
git worktree of an older commit) at the same time, one child per CPU when two are available, so
both see the same machine::

    python benchmarks/cold_start.py
    python benchmarks/cold_start.py --baseline /tmp/base --env Pusher-v5
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
ENVS = ("Pusher-v5", "Reacher-v5")

_CHILD = """
import json, sys, time, warnings
t0 = time.perf_counter()
sys.path.insert(0, {code!r})
warnings.filterwarnings("ignore")
import gymnasium as gym, numpy as np
import safe_joints
from safe_joints import SafeJointsWrapper
t1 = time.perf_counter()
env = SafeJointsWrapper(gym.make({env_id!r}), dq_max=1.0)
env.reset(seed=0)
t2 = time.perf_counter()
env.step(np.zeros(env.action_space.shape, np.float32))
t3 = time.perf_counter()
print(json.dumps({{"code": safe_joints.__file__, "import": t1 - t0, "build": t2 - t1, "first_step": t3 - t2}}))
"""


def _start(code: str, env_id: str, cpu: int | None) -> subprocess.Popen:
    command = [sys.executable, "-c", _CHILD.format(code=code, env_id=env_id)]
    pin = None if cpu is None else (lambda: os.sched_setaffinity(0, {cpu}))  # in the child, before it runs
    return subprocess.Popen(command, cwd=code, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=pin)


def _result(proc: subprocess.Popen, code: str) -> dict:
    out, err = proc.communicate()
    if proc.returncode != 0:
        raise RuntimeError(f"the child process for {code} failed:\n{err}")
    result = json.loads(out.strip().splitlines()[-1])
    if not Path(result["code"]).resolve().is_relative_to(Path(code).resolve()):
        raise RuntimeError(f"the child process measured {result['code']}, not {code}")
    return result


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--env", action="append", help=f"env id (repeatable; default: {', '.join(ENVS)})")
    parser.add_argument("--baseline", help="directory of other code measured at the same time")
    args = parser.parse_args(argv)
    cpus = sorted(os.sched_getaffinity(0))[:2] if hasattr(os, "sched_getaffinity") else []
    print(f"# command: python {shlex.join(['benchmarks/cold_start.py', *(sys.argv[1:] if argv is None else argv)])}")
    print(f"{'env':<12} {'code':<10} {'import_s':>8} {'build_s':>8} {'first_step_s':>12} {'total_s':>8}")
    for env_id in args.env or ENVS:
        codes = [("current", str(REPO))] + ([("baseline", args.baseline)] if args.baseline else [])
        pinned = cpus if len(cpus) == 2 and len(codes) == 2 else [None] * len(codes)
        procs = [(name, code, _start(code, env_id, cpu)) for (name, code), cpu in zip(codes, pinned)]
        for name, code, proc in procs:
            r = _result(proc, code)
            total = r["import"] + r["build"] + r["first_step"]
            print(f"{env_id:<12} {name:<10} {r['import']:>8.1f} {r['build']:>8.1f} {r['first_step']:>12.1f} "
                  f"{total:>8.1f}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
