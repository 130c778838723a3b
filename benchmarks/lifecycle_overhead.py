"""What the model-change checks of ``SafeJointsWrapper`` cost, as a fraction of a wrapped step.

``step`` compares the model/data/joint-limit objects and ``frame_skip`` in Python
(``ModelWatch.same_objects``) and the array fields and mjOption scalars in compiled code, first thing
in the wrapper's one compiled call (``first_changed``); ``reset`` runs both (``ModelWatch.change``).
The two parts of the per-step check are timed with ``timeit`` (best of 3) side by side with a wrapped
step (zero action) in one run; the compiled part's call overhead is included, so the figure is an
upper bound for what it adds inside the wrapper's call.

    python benchmarks/lifecycle_overhead.py
"""

from __future__ import annotations

import functools
import timeit

import gymnasium as gym
import numpy as np

from safe_joints import SafeJointsWrapper
from safe_joints.engine.model_watch import first_changed

ENVS = (("Reacher-v5", 5.0), ("Pusher-v5", 1.0))


def main() -> None:
    print("# command: python benchmarks/lifecycle_overhead.py")
    print(f"{'env':<12} {'step us':>9} {'check us':>9} {'of a step':>10}")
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
        print(f"{env_id:<12} {step * 1e6:>9.1f} {check * 1e6:>9.2f} {check / step:>10.2%}")


if __name__ == "__main__":
    main()
