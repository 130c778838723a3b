"""What the model-change checks of ``SafeJointsWrapper`` cost, as a fraction of a wrapped step.

``step`` compares the model/data/joint-limit objects and ``frame_skip`` in Python
(``ModelWatch.same_objects``) and the array fields and mjOption scalars in compiled code, first thing
in the wrapper's one compiled call (``first_changed``); ``reset`` runs both (``ModelWatch.change``).
The two parts of the per-step check are timed with ``timeit`` (best of 3) side by side with a wrapped
step (zero action) in one run; the compiled part's call overhead is included, so the figure is an
upper bound for what it adds inside the wrapper's call.

    python -m benchmarks.speed.lifecycle_overhead
    python -m benchmarks.speed.lifecycle_overhead --out runs/bench   # + runs/bench/lifecycle_overhead.json
"""

from __future__ import annotations

import argparse
import functools
import sys
import timeit

import gymnasium as gym
import numpy as np

from benchmarks import harness
from safe_joints import SafeJointsWrapper
from safe_joints.engine.model_watch import first_changed

SCRIPT = "benchmarks.speed.lifecycle_overhead"
ENVS = (("Reacher-v5", 5.0), ("Pusher-v5", 1.0))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    harness.add_out_argument(parser)
    args = parser.parse_args(argv)
    report = harness.Report(SCRIPT, argv)
    rows = []
    for env_id, dq_max in ENVS:
        env = SafeJointsWrapper(gym.make(env_id), dq_max=dq_max)
        env.reset(seed=0)
        action = np.zeros(env.action_space.shape, np.float32)
        for _ in range(50):  # compile and warm up
            env.step(action)
        step = min(timeit.repeat(functools.partial(env.step, action), number=2000, repeat=3)) / 2000
        table = env._watch.table
        compare = functools.partial(first_changed, table.fields, table.saved)
        check = sum(min(timeit.repeat(f, number=20000, repeat=3)) / 20000 for f in (env._watch.same_objects, compare))
        rows.append([env_id, step * 1e6, check * 1e6, 100 * check / step])
    report.table("overhead", ["env", "step us", "check us", "of a step %"], rows, ["", ".1f", ".2f", ".2f"])
    return report.finish(args.out)


if __name__ == "__main__":
    sys.exit(main())
