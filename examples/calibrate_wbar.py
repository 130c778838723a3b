"""Measure the disturbance of your setup, then run with the `wbar` it recommends.

The "real robot" here is ArmReach-v0 whose link masses and damping are 20 % off from the model the
wrapper reads (``envs.ModelMismatchWrapper``): an error nobody reading the model knows about.
``calibrate_wbar`` probes it through the robust wrapper and measures, at every physics substep,
how far the realised joint acceleration is from the commanded one; the recommended ``wbar`` is
that, times a margin. Then an independent monitor counts violations with ``wbar = 0`` and with the
recommendation.

    python examples/calibrate_wbar.py --probe-steps 5000 --steps 20000
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np

import envs  # noqa: F401  (registers SafeJoints/* envs)
from envs import ModelMismatchWrapper, SubstepViolationMonitor
from safe_joints import SafeJointsWrapper, calibrate_wbar


def real_robot() -> gym.Env:
    return ModelMismatchWrapper(gym.make("SafeJoints/ArmReach-v0"), mass_scale=1.2, damping_scale=1.2)


def violations(wbar: np.ndarray, steps: int, seed: int) -> int:
    env = SafeJointsWrapper(SubstepViolationMonitor(real_robot()), wbar=wbar)
    env.reset(seed=seed)
    env.action_space.seed(seed)
    for _ in range(steps):
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        if terminated or truncated:
            env.reset()
    count = env.get_wrapper_attr("summary")()["violations"]
    env.close()
    return count


def main(argv: list[str] | None = None) -> dict:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--probe-steps", type=int, default=5_000, help="calibration steps (default: %(default)s)")
    p.add_argument("--steps", type=int, default=20_000, help="steps of each check run (default: %(default)s)")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)

    calibration = calibrate_wbar(real_robot(), steps=args.probe_steps, seed=args.seed)
    print(calibration.table())
    calibration.check()  # raises DisturbanceTooLargeError, naming the joint and the fix, if inadmissible
    wbar = calibration.recommended_wbar
    result = {"wbar": wbar, "violations_wbar0": violations(np.zeros_like(wbar), args.steps, args.seed + 1),
              "violations_calibrated": violations(wbar, args.steps, args.seed + 1)}
    print(f"random policy, {args.steps} steps: violating joint x substeps with wbar = 0: "
          f"{result['violations_wbar0']}, with the calibrated wbar: {result['violations_calibrated']}")
    return result


if __name__ == "__main__":
    main()
