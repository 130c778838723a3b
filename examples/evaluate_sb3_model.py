"""Evaluate a Stable-Baselines3 model trained elsewhere, with and without the safety wrapper.

A policy trained on the raw env (torque actions, no safety layer) can be deployed behind the
wrapper in ``action="native"`` mode: its actions keep their meaning (the env's own controls), the
wrapper turns them into the accelerations they would produce, projects those into the robust
bounds and turns them back into controls. The independent monitor counts violations both ways.

    python examples/evaluate_sb3_model.py path/to/model.zip --env SafeJoints/ArmReach-v0
    python examples/evaluate_sb3_model.py --train-first 5000   # no model at hand: train a quick one
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np
from stable_baselines3 import PPO, SAC, TD3
from stable_baselines3.common.base_class import BaseAlgorithm

import envs  # noqa: F401  (registers SafeJoints/* envs)
from envs import DisturbanceWrapper, SubstepViolationMonitor
from safe_joints import SafeJointsWrapper

ALGOS = {"ppo": PPO, "sac": SAC, "td3": TD3}


def run(model: BaseAlgorithm, env: gym.Env, episodes: int, seed: int) -> dict:
    returns = []
    for i in range(episodes):
        obs, _ = env.reset(seed=seed + i)
        done, total = False, 0.0
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, reward, terminated, truncated, _ = env.step(action)
            total += float(reward)
            done = terminated or truncated
        returns.append(total)
    summary = env.get_wrapper_attr("summary")()
    return {"return": float(np.mean(returns)), "violations": summary["violations"],
            "substeps": summary["substeps"]}


def main(argv: list[str] | None = None) -> dict:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("model", nargs="?", help="an SB3 .zip trained on the raw env's actions")
    p.add_argument("--algo", choices=sorted(ALGOS), default="ppo", help="the model's algorithm (default: %(default)s)")
    p.add_argument("--env", default="SafeJoints/ArmReach-v0")
    p.add_argument("--episodes", type=int, default=5)
    p.add_argument("--fraction", type=float, default=0.33, help="disturbance bound / ddq_max (default: %(default)s)")
    p.add_argument("--train-first", type=int, metavar="STEPS", help="train a PPO model on the raw env first")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    if args.model is None and not args.train_first:
        p.error("give a model .zip or --train-first STEPS")

    def disturbed() -> gym.Env:
        env = gym.make(args.env)
        return SubstepViolationMonitor(DisturbanceWrapper(env, {"type": "uniform", "wbar_fraction": args.fraction}))

    if args.model is None:
        model: BaseAlgorithm = PPO("MlpPolicy", gym.make(args.env), seed=args.seed, verbose=0)
        model.learn(total_timesteps=args.train_first)
    else:
        model = ALGOS[args.algo].load(args.model, device="cpu")

    raw = run(model, disturbed(), args.episodes, args.seed)
    inner = disturbed()
    ddq_max = inner.unwrapped.joint_limits.ddq_max
    guarded = run(model, SafeJointsWrapper(inner, wbar=args.fraction * ddq_max, action="native"), args.episodes,
                  args.seed)
    print(f"{args.episodes} episodes on {args.env}, uniform disturbance {args.fraction} ddq_max:")
    for name, r in (("raw policy", raw), ("behind SafeJointsWrapper(action='native')", guarded)):
        print(f"  {name:44s} return {r['return']:9.1f}   violating joint x substeps {r['violations']} "
              f"of {r['substeps']}")
    return {"raw": raw, "guarded": guarded}


if __name__ == "__main__":
    main()
