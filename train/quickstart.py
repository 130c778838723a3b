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

import sys
from typing import Any

from . import compare
from .cli import add_episodes, add_out, add_timesteps, parser

__all__ = ["main"]


def main(argv: list[str] | None = None) -> dict[str, Any]:
    p = parser("quickstart", __doc__)
    add_timesteps(p, "training env steps per run (default: %(default)s)", default=30_000)
    p.add_argument("--seed", type=int, default=0, help="seed (default: %(default)s)")
    p.add_argument("--jobs", type=int, default=2, help="parallel processes (default: %(default)s)")
    add_episodes(p, "evaluation episodes per run and disturbance (default: %(default)s)", default=20)
    add_out(p, "runs/quickstart", "run folders, summary tables, figures")
    args = p.parse_args(argv)
    print("Quickstart: PPO on SafeJoints/ArmReach-v0 (7-DoF arm, Baxter's joint limits) with a uniform random\n"
          "joint-acceleration disturbance of 0.33 ddq_max at every physics substep, trained twice in parallel:\n"
          "  none   - no safety layer (the arm's own torque actions)\n"
          "  robust - safe_joints.SafeJointsWrapper(method='robust', wbar=0.33 ddq_max)\n"
          f"{args.timesteps} env steps each, then evaluation under the uniform and the worst-case disturbance.\n")
    result = compare.main([
        "--env", "SafeJoints/ArmReach-v0", "--methods", "none,robust", "--seeds", str(args.seed),
        "--timesteps", str(args.timesteps), "--disturbance", "uniform", "--wbar-fraction", "0.33",
        "--jobs", str(args.jobs), "--episodes", str(args.episodes), "--out", args.out,
    ])
    print(f"\nRuns, TensorBoard logs and figures are in {args.out}/ (tensorboard --logdir {args.out}). "
          f"'none' violates the joint limits while it explores; 'robust' should show 0 everywhere.")
    return result


if __name__ == "__main__":
    from .cli import cli

    sys.exit(cli(main))
