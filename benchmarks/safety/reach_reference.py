"""What return can a policy that respects a reaching env's limits get? Reference controllers, no learning.

SafeJoints/ArmReach-v0 (torque motors) and SafeJoints/PandaReach-v0 (position servos) draw targets
``q*`` of which a third of the coordinates lie beyond a joint limit, so
any policy that respects the limits pays at least ``sum_k ||q* - clip(q*, q_min, q_max)||`` over an
episode (the *unavoidable* cost; the reward is ``-||q - q*||`` per step plus a small control cost).
This script measures, over the same seeded episodes and the same uniform disturbance
``|w| <= alpha ddq_max`` as the training comparison:

* ``unavoidable``: that lower bound on the cost, per episode (no controller);
* ``pd_clipped_robust``: a PD law on the *clipped* target, ``a = kp (clip(q*) - q) - kd dq``, sent as
  an acceleration through ``SafeJointsWrapper(method="robust")`` (it never leaves the limits;
  ``envs.ReachPD``, which a residual policy adds its action to);
* ``pd_target_none``: the same PD law on the raw target, realised by inverse dynamics without any
  safety layer (it leaves the limits, as ``none`` does), for comparison; on a servo env (PandaReach)
  the env's own servos track the raw target instead (``servo_target_none``), the native action
  ``none`` trains with;
* on a servo env also ``servo_clipped_robust``: the clipped target as the native action, through
  ``SafeJointsWrapper(action="native")``;
* ``brake_clipped_robust``: close to the fastest motion the limits allow, for comparison with the PD
  law: the velocity ``v* = sign(e) min(dq_max, sqrt(2 f ddq_max |e|))`` toward the clipped target
  (``e = clip(q*) - q``: braking at ``f ddq_max`` from there stops at it), tracked as
  ``a = (v* - dq) / 0.1 s`` through the robust wrapper; ``--brake-fractions`` is its grid of ``f``.

Each PD row is the best of a small gain grid (``kp`` in ``--gains``, ``kd = 2 sqrt(kp)``, critically
damped). Violations are recounted per substep by ``envs.SubstepViolationMonitor``.

    python -m benchmarks.safety.reach_reference                                    # ArmReach, 50 episodes
    python -m benchmarks.safety.reach_reference --env SafeJoints/PandaReach-v0     # Panda
    python -m benchmarks.safety.reach_reference --episodes 5                       # quick
    python -m benchmarks.safety.reach_reference --env SafeJoints/JointReach-v0 --config train/configs/arms/ur5e.yaml
    python -m benchmarks.safety.reach_reference --out runs/bench    # + runs/bench/reach_reference.json
"""

from __future__ import annotations

import argparse
import sys

import gymnasium as gym
import numpy as np

import envs
from benchmarks import harness
from envs.actuators import POSITION_SERVO
from safe_joints import SafeJointsWrapper
from train.config import load_config

SCRIPT = "benchmarks.safety.reach_reference"
_BRAKE_TRACKING_S = 0.1  # brake_clipped_robust's velocity tracking time constant (0.05-0.2 s change its return < 1 %)
ENV_ID = "SafeJoints/ArmReach-v0"


def is_servo_env(env_id: str, env_kwargs: dict | None = None) -> bool:
    """Whether ``env_id``'s joints are driven by position servos (its native action is a target)."""
    return POSITION_SERVO in getattr(gym.make(env_id, **(env_kwargs or {})).unwrapped, "actuator_kinds", ())


def _stack(env_id: str, alpha: float, wrapper: str | None, seed: int, env_kwargs: dict | None = None):
    """The env under a uniform disturbance, ``wrapper`` None or a SafeJointsWrapper action mode, monitored."""
    env = gym.make(env_id, **(env_kwargs or {}))
    limits = env.unwrapped.joint_limits
    env = envs.DisturbanceWrapper(env, envs.make_disturbance("uniform", wbar=alpha * limits.ddq_max))
    if wrapper is not None:
        env = SafeJointsWrapper(env, wbar=alpha * limits.ddq_max, action=wrapper)
    env = envs.SubstepViolationMonitor(env)
    env.reset(seed=seed)
    return env, limits


def run_controller(env_id: str, name: str, kp: float, episodes: int, alpha: float, seed: int,
                   env_kwargs: dict | None = None) -> dict:
    """Mean return and violations of controller ``name`` over ``episodes`` seeded episodes."""
    clipped = name.endswith("_robust")
    servo = name.startswith("servo_")
    brake = name.startswith("brake_")
    env, limits = _stack(env_id, alpha, ("native" if servo else "acceleration") if clipped else None, seed,
                         env_kwargs)
    base = env.unwrapped
    kd = 2.0 * np.sqrt(kp)
    law = envs.ReachPD(kp=kp, kd=kd)
    returns = []
    for episode in range(episodes):
        env.reset(seed=seed + episode)
        total, done = 0.0, False
        while not done:
            q, dq = base.joint_positions, base.joint_velocities
            goal = np.clip(base.target, limits.q_min, limits.q_max) if clipped else base.target
            if brake:  # (kp is the braking fraction f here)
                v = np.sign(goal - q) * np.minimum(limits.dq_max, np.sqrt(2 * kp * limits.ddq_max * np.abs(goal - q)))
                action = np.clip((v - dq) / (_BRAKE_TRACKING_S * limits.ddq_max), -1.0, 1.0)
            elif servo:  # the env's position servos track the target themselves
                action = np.clip(goal, env.action_space.low, env.action_space.high)
            elif clipped:  # (the law a residual policy starts from: train/configs/residual/)
                action = law(env)
            else:  # the PD law on the raw target by computed torque, clipped to the motors' range
                action = _torque(base, kp * (goal - q) - kd * dq)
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


def unavoidable(env_id: str, episodes: int, seed: int, env_kwargs: dict | None = None) -> float:
    """Mean over the episodes of ``sum_k ||q* - clip(q*)||`` (every step of the episode, same target)."""
    env = gym.make(env_id, **(env_kwargs or {}))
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
    parser.add_argument("--env", default=ENV_ID, help="a SafeJoints reaching env (default: %(default)s)")
    parser.add_argument("--episodes", type=int, default=50)
    parser.add_argument("--alpha", type=float, default=0.33, help="disturbance bound, fraction of ddq_max")
    parser.add_argument("--gains", default="25,100,400", help="comma-separated kp values (1/s²)")
    parser.add_argument("--brake-fractions", default="0.3,0.5,0.7",
                        help="comma-separated fractions f of ddq_max that brake_clipped_robust brakes at")
    parser.add_argument("--seed", type=int, default=1000, help="first episode seed")
    parser.add_argument("--config", metavar="YAML", help="a training settings file whose env_kwargs make the env "
                        "(e.g. train/configs/arms/ur5e.yaml for SafeJoints/JointReach-v0)")
    harness.add_out_argument(parser)
    args = parser.parse_args(argv)
    kwargs = load_config(args.env, config_file=args.config).env_kwargs if args.config else {}
    report = harness.Report(SCRIPT, argv)
    gains = [float(g) for g in args.gains.split(",")]
    print(f"# {args.env}, {args.episodes} episodes from seed {args.seed}, uniform disturbance alpha = {args.alpha}")
    cost = unavoidable(args.env, args.episodes, args.seed, kwargs)
    print(f"unavoidable cost of any limit-respecting policy: {cost:.1f} per episode")
    report.figure("unavoidable_cost", cost, "per episode (sum over its steps of ||q* - clip(q*)||, rad)")
    table = []
    print(f"{'controller':<20} {'kp / f':>6} {'mean return':>12} {'std':>6} {'violations (joint x substep)':>29}")
    names = ["pd_clipped_robust", "brake_clipped_robust"]
    names += ["servo_clipped_robust", "servo_target_none"] if is_servo_env(args.env, kwargs) else ["pd_target_none"]
    for name in names:
        grid = [0.0] if name.startswith("servo_") else gains  # the servos' own gains, no grid
        if name.startswith("brake_"):
            grid = [float(f) for f in args.brake_fractions.split(",")]
        rows = [(kp, run_controller(args.env, name, kp, args.episodes, args.alpha, args.seed, kwargs)) for kp in grid]
        for kp, r in rows:
            print(f"{name:<20} {kp:>6g} {r['return']:>12.1f} {r['return_std']:>6.1f} {r['violations']:>29}", flush=True)
            table.append([name, kp, r["return"], r["return_std"], r["violations"]])
        kp, best = max(rows, key=lambda row: row[1]["return"])
        print(f"  best {name}: {'f' if name.startswith('brake_') else 'kp'} = {kp:g}, return {best['return']:.1f}")
        report.figure(f"best_{name}", {"kp": kp, **best},
                      "kp 1/s² (brake_clipped_robust: its braking fraction f), mean return per episode, "
                      "joint x substep violations")
    report.table("controllers", ["controller", "kp", "mean return", "std", "violations"], table, printed=False)
    return report.finish(args.out)


if __name__ == "__main__":
    sys.exit(main())
