"""The velocity margin that no sampled impact can push past ``dq_max``, per env.

For each env, :func:`safe_joints.estimate_impact_margin` runs ``--steps`` env steps of uniformly
random controls (per seed), and at every state reached with a contact on the arm's kinematic trees
computes how much an inelastic impact there can amplify the joint velocities (over the contact
subsets, frictionless and sticking; ``docs/theory.md``, "How large a velocity margin an impact
needs"). The table gives, per joint, the largest
amplification over all seeds, and the margin ``(1 - 1 / max F) dq_max`` that keeps every joint
within ``dq_max`` after any of the sampled impacts with one scale for all joints, the per-joint scales
(:attr:`safe_joints.ImpactMargin.scales`: no joint slower, each faster where no sampled impact binds) and
their margins, and per joint the position margin that gives
the braking room after such an impact (:meth:`safe_joints.ImpactMargin.position_margin`, with the
wrapper's ``ddq_max`` and ``wbar = --wbar-fraction x ddq_max``; docs/theory.md, "How large a
position margin an impact needs"). ``dq_max`` is the env's own (``env.unwrapped.joint_limits``) or
``train/configs/<env>.yaml``'s ``wrapper.dq_max``.

    python -m benchmarks.safety.impact_margin                         # Pusher-v5, 3 seeds x 20000 steps
    python -m benchmarks.safety.impact_margin --envs Pusher-v5,Reacher-v5,SafeJoints/PandaReach-v0
    python -m benchmarks.safety.impact_margin --out runs/bench        # + runs/bench/impact_margin.json
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
import warnings

import gymnasium as gym
import numpy as np

import envs  # noqa: F401  (registers SafeJoints/*)
from benchmarks import harness
from safe_joints import ImpactMargin, SafeJointsWrapper, estimate_impact_margin
from train.config import load_config

SCRIPT = "benchmarks.safety.impact_margin"


def _dq_max(env_id: str, env: gym.Env) -> np.ndarray:
    limits = getattr(env.unwrapped, "joint_limits", None)
    if limits is not None:
        return limits.dq_max
    configured = load_config(env_id).wrapper.get("dq_max")
    if configured is None:
        raise SystemExit(f"--envs: {env_id} has no dq_max of its own nor in train/configs")
    return np.asarray(configured, dtype=float)


def _wrapper_settings(env_id: str) -> dict:
    """The wrapper settings of ``train/configs/<env>.yaml`` that decide ``ddq_max`` (limits, joints)."""
    wrapper = load_config(env_id).wrapper
    return {k: wrapper[k] for k in ("dq_max", "ddq_max", "joints") if wrapper.get(k) is not None}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--envs", default="Pusher-v5", help="comma-separated env ids (default Pusher-v5)")
    parser.add_argument("--steps", type=int, default=20000, help="env steps per seed (default 20000)")
    parser.add_argument("--seeds", default="0,1,2", help="comma-separated seeds (default 0,1,2)")
    parser.add_argument("--wbar-fraction", type=float, default=0.33,
                        help="wbar as a fraction of ddq_max for the position margin (default 0.33)")
    harness.add_out_argument(parser)
    args = parser.parse_args(argv)
    warnings.filterwarnings("ignore", message="Cannot cache compiled function")
    report = harness.Report(SCRIPT, argv)
    for env_id in args.envs.split(","):
        env = gym.make(env_id)
        dq_max = _dq_max(env_id, env)
        results, start = [], time.perf_counter()
        for seed in (int(s) for s in args.seeds.split(",")):
            result = estimate_impact_margin(env, dq_max, steps=args.steps, seed=seed)
            results.append(result)
            print(f"# {env_id} seed {seed}: {result.contact_substeps} of {result.substeps} substeps had a contact "
                  f"on the controlled joints' trees, "
                  f"scale {result.scale:.3f} ({time.perf_counter() - start:.0f} s)", flush=True)
        env.close()
        merged = ImpactMargin.merged(results)
        amplification, scale = merged.amplification, merged.scale
        uniform = (1.0 - scale) * merged.dq_max
        wrapped = SafeJointsWrapper(gym.make(env_id), **_wrapper_settings(env_id))
        ddq_max, dt = wrapped.joint_limits.ddq_max, wrapped.dt
        wrapped.close()
        wbar = args.wbar_fraction * ddq_max
        position = merged.position_margin(ddq_max, wbar, dt)  # with the per-joint scales
        one_scale = dataclasses.replace(merged, scales=np.full(merged.dq_max.size, scale), post_impact=None)
        position_uniform = one_scale.position_margin(ddq_max, wbar, dt)  # (the bound over the rows, one scale)
        print(f"{env_id}: largest amplification per joint over {len(results)} seeds x {args.steps} steps "
              f"({merged.rows.shape[0]} undominated impact rows)")
        print(f"{'joint':<26} {'dq_max':>7} {'amplif.':>8} {'uniform: margin':>15} {'pos. margin':>11} "
              f"{'per joint: s':>13} {'margin':>7} {'pos. margin':>11} {'ddq_max':>8}  "
              f"(velocity margins rad/s, position margins rad at wbar = {args.wbar_fraction} ddq_max)")
        for row in zip(merged.joints, merged.dq_max, amplification, uniform, position_uniform, merged.scales,
                       merged.velocity_margin, position, ddq_max):
            name, limit, factor, um, upm, s_j, m, pm, acc = row
            print(f"{name:<26} {limit:>7.3g} {factor:>8.3f} {um:>15.3f} {upm:>11.3f} {s_j:>13.3f} {m:>7.3f} "
                  f"{pm:>11.3f} {acc:>8.3g}")
        rounded = np.ceil(merged.velocity_margin * 100) / 100  # (a margin must stay below dq_max: s > 0, so it does)
        print(f"uniform scale s = 1 / max F = {scale:.3f}; per-joint scales {np.round(merged.scales, 3).tolist()}: "
              f"velocity_margin {np.array2string(rounded, separator=', ')} rad/s (rounded up to 0.01) keeps every "
              f"joint within dq_max after the sampled impacts")
        report.figure(env_id, {"joints": list(merged.joints), "dq_max": merged.dq_max,
                               "amplification": amplification, "max_F": float(amplification.max()), "scale": scale,
                               "velocity_margin_uniform": uniform, "position_margin_uniform": position_uniform,
                               "scales": merged.scales, "velocity_margin": merged.velocity_margin,
                               "velocity_margin_rounded": rounded, "post_impact": merged.post_impact,
                               "ddq_max": ddq_max, "position_margin": position},
                      "dq_max and velocity margins rad/s; position margins rad; amplification and scales dimensionless")
    return report.finish(args.out)


if __name__ == "__main__":
    sys.exit(main())
