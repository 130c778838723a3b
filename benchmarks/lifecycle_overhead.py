"""What the model-change checks of ``SafeJointsWrapper`` cost, as a fraction of a wrapped step.

``step`` compares the model/data objects and four scalars with those the wrapper was built from
(``ModelWatch.step_change``); ``reset`` also compares the array fields (``ModelWatch.reset_change``).
Both are timed with ``timeit`` (best of 3) side by side with a wrapped step (zero action) in one run.

    python benchmarks/lifecycle_overhead.py
"""

from __future__ import annotations

import functools
import timeit

import gymnasium as gym
import numpy as np

from safe_joints import SafeJointsWrapper

ENVS = (("Reacher-v5", 5.0), ("Pusher-v5", 1.0))


def main() -> None:
    print("# command: python benchmarks/lifecycle_overhead.py")
    print(f"{'env':<12} {'step us':>9} {'step check us':>14} {'of a step':>10} {'reset check us':>15}")
    for env_id, dq_max in ENVS:
        env = SafeJointsWrapper(gym.make(env_id), dq_max=dq_max)
        env.reset(seed=0)
        action = np.zeros(env.action_space.shape, np.float32)
        for _ in range(50):  # compile and warm up
            env.step(action)
        step = min(timeit.repeat(functools.partial(env.step, action), number=2000, repeat=3)) / 2000
        check = min(timeit.repeat(env._watch.step_change, number=20000, repeat=3)) / 20000
        full = min(timeit.repeat(env._watch.reset_change, number=2000, repeat=3)) / 2000
        print(f"{env_id:<12} {step * 1e6:>9.1f} {check * 1e6:>14.2f} {check / step:>10.2%} {full * 1e6:>15.1f}")


if __name__ == "__main__":
    main()
