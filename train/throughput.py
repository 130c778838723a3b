"""Steady-state training throughput of a run, from its ``progress.csv``.

``safety.json``'s ``env_steps_per_s`` is env steps over the whole wall time of the training, which
includes each process's start-up inside ``learn()``: numba compiles the substep kernels on their first
call (10-40 s on a loaded 2-core machine), a large share of a short run. Here each training segment
(a new one starts at every ``--resume``, where SB3's ``time/time_elapsed`` restarts from 0) is counted
from its first logged row on, so the first rollout, the one that pays the compilation, is left out.
"""

from __future__ import annotations

import csv
from pathlib import Path

__all__ = ["steady_steps_per_s"]


def steady_steps_per_s(run_dir: str | Path, until: int | None = None) -> float | None:
    """Env steps per second (wall clock, env + policy + updates) after the first logged row of every
    training segment, over the rows up to ``until`` env steps (None: all); None when no segment has
    two rows or the elapsed time is 0.

    SB3 logs ``time/time_elapsed`` in whole seconds, so segments shorter than a minute are coarse.
    """
    path = Path(run_dir) / "progress.csv"
    if not path.is_file():
        return None
    with open(path, newline="") as f:
        rows = [(float(r["time/total_timesteps"]), float(r["time/time_elapsed"])) for r in csv.DictReader(f)
                if r.get("time/total_timesteps") and r.get("time/time_elapsed")]
    rows = [r for r in rows if until is None or r[0] <= until]
    steps = seconds = 0.0
    for (s0, t0), (s1, t1) in zip(rows, rows[1:]):
        if t1 >= t0 and s1 > s0:  # same segment (time_elapsed restarts at a resume)
            steps += s1 - s0
            seconds += t1 - t0
    return steps / seconds if seconds > 0 else None
