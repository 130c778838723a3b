"""Quickstart: does the safety wrapper keep an RL agent inside its joint limits while it learns?

Trains PPO on ``SafeJoints/ArmReach-v0`` (7-DoF arm with Baxter's limits, uniform random
joint-acceleration disturbance of ``wbar = 0.33 ddq_max`` at every physics substep) twice, in
parallel: without a safety layer (``none``, the arm's own torque actions) and with
``safe_joints.SafeJointsWrapper(method="robust")``. Then both policies are evaluated (under the
training disturbance and the worst case ``+wbar``) and a comparison table is printed: return,
joint-limit violations during training and evaluation, throughput. A few minutes on 2 CPU cores.

This is a short version of::

    python -m train.compare --env SafeJoints/ArmReach-v0 --methods none,robust --seeds 0 \\
        --timesteps 30000 --disturbance uniform --wbar-fraction 0.33 --jobs 2 --out runs/quickstart
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

from . import compare

__all__ = ["main"]


def main(argv: list[str] | None = None) -> dict[str, Any]:
    p = argparse.ArgumentParser(prog="python -m train.quickstart", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--timesteps", type=int, default=30_000, help="env steps per run (default: %(default)s)")
    p.add_argument("--seed", type=int, default=0, help="seed (default: %(default)s)")
    p.add_argument("--jobs", type=int, default=2, help="parallel processes (default: %(default)s)")
    p.add_argument("--eval-episodes", type=int, default=20, help="evaluation episodes (default: %(default)s)")
    p.add_argument("--out", default="runs/quickstart", help="output folder (default: %(default)s)")
    args = p.parse_args(argv)
    print("Quickstart: PPO on SafeJoints/ArmReach-v0 (7-DoF arm, Baxter's joint limits) with a uniform random\n"
          "joint-acceleration disturbance of 0.33 ddq_max at every physics substep, trained twice in parallel:\n"
          "  none   - no safety layer (the arm's own torque actions)\n"
          "  robust - safe_joints.SafeJointsWrapper(method='robust', wbar=0.33 ddq_max)\n"
          f"{args.timesteps} env steps each, then evaluation under the uniform and the worst-case disturbance.\n")
    result = compare.main([
        "--env", "SafeJoints/ArmReach-v0", "--methods", "none,robust", "--seeds", str(args.seed),
        "--timesteps", str(args.timesteps), "--disturbance", "uniform", "--wbar-fraction", "0.33",
        "--jobs", str(args.jobs), "--eval-episodes", str(args.eval_episodes), "--out", args.out,
    ])
    print(f"\nRuns, TensorBoard logs and figures are in {args.out}/ (tensorboard --logdir {args.out}). "
          f"'none' violates the joint limits while it explores; 'robust' should show 0 everywhere.")
    return result


if __name__ == "__main__":
    from .cli import cli

    sys.exit(cli(main))
