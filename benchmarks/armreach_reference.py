"""What return can a policy that respects ArmReach-v0's limits get? Reference controllers, no learning.

ArmReach-v0 draws targets ``q*`` of which a third of the coordinates lie beyond a joint limit, so
any policy that respects the limits pays at least ``sum_k ||q* - clip(q*, q_min, q_max)||`` over an
episode (the *unavoidable* cost; the reward is ``-||q - q*||`` per step plus a small control cost).
This script measures, over the same seeded episodes and the same uniform disturbance
``|w| <= alpha ddq_max`` as the training comparison:

* ``unavoidable``: that lower bound on the cost, per episode (no controller);
* ``pd_clipped_robust``: a PD law on the *clipped* target, ``a = kp (clip(q*) - q) - kd dq``, sent as
  an acceleration through ``SafeJointsWrapper(method="robust")`` (it never leaves the limits);
* ``pd_target_none``: the same PD law on the raw target, realised by inverse dynamics without any
  safety layer (it leaves the limits, as ``none`` does), for comparison.

Each PD row is the best of a small gain grid (``kp`` in ``--gains``, ``kd = 2 sqrt(kp)``, critically
damped). Violations are recounted per substep by ``envs.SubstepViolationMonitor``.

    python benchmarks/armreach_reference.py                  # 50 episodes
    python benchmarks/armreach_reference.py --episodes 5     # quick
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402

import envs  # noqa: E402
from safe_joints import SafeJointsWrapper  # noqa: E402

ENV_ID = "SafeJoints/ArmReach-v0"


def _stack(alpha: float, wrapped: bool, seed: int):
    env = gym.make(ENV_ID)
    limits = env.unwrapped.joint_limits
    env = envs.DisturbanceWrapper(env, envs.make_disturbance("uniform", wbar=alpha * limits.ddq_max))
    if wrapped:
        env = SafeJointsWrapper(env, wbar=alpha * limits.ddq_max)
    env = envs.SubstepViolationMonitor(env)
    env.reset(seed=seed)
    return env, limits


def run_pd(kp: float, episodes: int, alpha: float, seed: int, *, clipped: bool) -> dict:
    """Mean return and violations of the PD law over ``episodes`` seeded episodes."""
    env, limits = _stack(alpha, clipped, seed)
    base = env.unwrapped
    kd = 2.0 * np.sqrt(kp)
    returns = []
    for episode in range(episodes):
        env.reset(seed=seed + episode)
        total, done = 0.0, False
        while not done:
            q, dq = base.joint_positions, base.joint_velocities
            goal = np.clip(base.target, limits.q_min, limits.q_max) if clipped else base.target
            accel = kp * (goal - q) - kd * dq
            if clipped:
                action = np.clip(accel / limits.ddq_max, -1.0, 1.0)
            else:  # computed torque, clipped to the motors' range
                action = _torque(base, accel)
            _, reward, terminated, truncated, _ = env.step(action.astype(np.float32))
            total += reward
            done = terminated or truncated
        returns.append(total)
    summary = env.summary()
    env.close()
    return {"return": float(np.mean(returns)), "return_std": float(np.std(returns)),
            "violations": int(summary["violations"])}


def _torque(base, accel: np.ndarray) -> np.ndarray:
    import mujoco

    m, d = base.model, base.data
    mujoco.mj_forward(m, d)
    M = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, M)
    M += np.diag(m.opt.timestep * m.dof_damping)
    tau = M @ accel + d.qfrc_bias - d.qfrc_passive
    return np.clip(tau, m.actuator_ctrlrange[:, 0], m.actuator_ctrlrange[:, 1])


def unavoidable(episodes: int, seed: int) -> float:
    """Mean over the episodes of ``sum_k ||q* - clip(q*)||`` (100 steps of the same target)."""
    env = gym.make(ENV_ID)
    limits, costs = env.unwrapped.joint_limits, []
    for episode in range(episodes):
        env.reset(seed=seed + episode)
        target = env.unwrapped.target
        steps = env.spec.max_episode_steps
        costs.append(steps * float(np.linalg.norm(target - np.clip(target, limits.q_min, limits.q_max))))
    env.close()
    return float(np.mean(costs))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--episodes", type=int, default=50)
    parser.add_argument("--alpha", type=float, default=0.33, help="disturbance bound, fraction of ddq_max")
    parser.add_argument("--gains", default="25,100,400", help="comma-separated kp values (1/s²)")
    parser.add_argument("--seed", type=int, default=1000, help="first episode seed")
    args = parser.parse_args(argv)
    gains = [float(g) for g in args.gains.split(",")]
    print(f"# {ENV_ID}, {args.episodes} episodes from seed {args.seed}, uniform disturbance alpha = {args.alpha}")
    print(f"unavoidable cost of any limit-respecting policy: {unavoidable(args.episodes, args.seed):.1f} per episode")
    print(f"{'controller':<20} {'kp':>6} {'mean return':>12} {'std':>6} {'violations (joint x substep)':>29}")
    for name, clipped in (("pd_clipped_robust", True), ("pd_target_none", False)):
        rows = [(kp, run_pd(kp, args.episodes, args.alpha, args.seed, clipped=clipped)) for kp in gains]
        for kp, r in rows:
            print(f"{name:<20} {kp:>6g} {r['return']:>12.1f} {r['return_std']:>6.1f} {r['violations']:>29}", flush=True)
        kp, best = max(rows, key=lambda row: row[1]["return"])
        print(f"  best {name}: kp = {kp:g}, return {best['return']:.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
