"""Train SAC (Stable-Baselines3) through the robust wrapper and count violations while it explores.

The stack, from the inside out: the env; a bounded random disturbance at every physics substep
(what the guarantee must survive); an independent violation monitor that shares no code with the
wrapper; the wrapper itself. The agent's actions are joint accelerations in [-1, 1] (fractions of
``ddq_max``); the wrapper projects them into robustly viable bounds before the env sees them.

    python examples/train_sac.py --steps 20000
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np
from stable_baselines3 import SAC

import envs  # noqa: F401  (registers SafeJoints/* envs)
from envs import DisturbanceWrapper, SubstepViolationMonitor
from safe_joints import SafeJointsWrapper


def make_env(fraction: float) -> gym.Env:
    env = gym.make("SafeJoints/ArmReach-v0")
    ddq_max = env.unwrapped.joint_limits.ddq_max
    env = DisturbanceWrapper(env, {"type": "uniform", "wbar_fraction": fraction})  # |w| <= fraction * ddq_max
    env = SubstepViolationMonitor(env)  # counts every substep outside the nominal limits
    return SafeJointsWrapper(env, wbar=fraction * ddq_max)  # absolute wbar, rad/s², per joint


def main(argv: list[str] | None = None) -> dict:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--steps", type=int, default=20_000, help="training steps (default: %(default)s)")
    p.add_argument("--fraction", type=float, default=0.33, help="disturbance bound / ddq_max (default: %(default)s)")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)

    env = make_env(args.fraction)
    model = SAC("MlpPolicy", env, learning_starts=min(1000, args.steps // 2), seed=args.seed, verbose=0)
    model.learn(total_timesteps=args.steps, progress_bar=False)
    monitor = env.get_wrapper_attr("summary")()  # SubstepViolationMonitor.summary(): running totals
    obs, _ = env.reset(seed=args.seed + 1)
    returns, episode_return = [], 0.0
    for _ in range(300):  # a short deterministic evaluation
        action, _ = model.predict(obs, deterministic=True)
        obs, reward, terminated, truncated, _ = env.step(action)
        episode_return += float(reward)
        if terminated or truncated:
            returns.append(episode_return)
            episode_return = 0.0
            obs, _ = env.reset()
    total = env.get_wrapper_attr("summary")()
    result = {"training_violations": monitor["violations"], "substeps": total["substeps"],
              "all_violations": total["violations"], "eval_return": float(np.mean(returns)) if returns else None}
    print(f"SAC, {args.steps} steps on ArmReach-v0 under a uniform disturbance of {args.fraction} ddq_max:")
    print(f"  violating joint x substeps while exploring: {result['training_violations']}")
    print(f"  after evaluation too: {result['all_violations']} of {result['substeps']} substeps checked")
    if returns:
        print(f"  mean evaluation return: {result['eval_return']:.1f}")
    return result


if __name__ == "__main__":
    main()
