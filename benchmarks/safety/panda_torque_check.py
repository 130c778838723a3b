"""Which of Franka's published joint accelerations can the Panda's torque limits always deliver?

For the servo-driven Panda of ``envs/assets/panda.xml`` (Gaz et al. 2019 inertial parameters,
armature included), at sampled states with ``q`` in Franka's joint range, the largest torque any
acceleration command within ``ddq_max`` (published: (15, 7.5, 10, 12.5, 15, 20, 20) rad/s²) can
need is

    sum_j |M_ij| ddq_max_j + |bias_i - passive_i| + frictionloss_i      (N m, per joint i),

(``M`` with ``h (damping + kv)`` added, what implicitfast integrates implicitly), to be compared with
the torque limits 87 N m (joints 1-4) and 12 N m (joints 5-7). Random states (uniform, range
corners, velocity-box vertices) are followed by a local search that climbs each joint's worst case
(:mod:`envs.torque_check`). Two state sets:

* **box**: every ``|dq| <= dq_max`` (published: 2.175 rad/s joints 1-4, 2.61 rad/s joints 5-7);
  ``check_ddq_max`` scales the published ``ddq_max`` by the largest uniform factor that fits every
  joint with a reserve of ``--reserve`` of each torque limit (``PandaReachEnv.torque_check``).
* **kernel**: only the states the safety wrapper can reach, the viability kernel of the scaled
  limits (``|dq_j| <= min(dq_max_j, sqrt(2 t ddq_pub_j d_j))``, ``d_j`` the distance to the limit
  ``dq_j`` points to; see the docstring of :mod:`envs.torque_check` for why that suffices);
  ``kernel_ddq_factor`` bisects on ``t``. The smallest kernel factor over ``--seeds``, rounded down,
  is ``PANDA_DDQ_FACTOR`` in ``envs/panda_reach.py``; the last lines recheck the env's values on
  their kernel at a fresh seed.

    python -m benchmarks.safety.panda_torque_check                      # seeds 0 1 2, 5 % reserve (~10 min)
    python -m benchmarks.safety.panda_torque_check --samples 2000 --refine-steps 300 --seeds 0   # quick
    python -m benchmarks.safety.panda_torque_check --out runs/bench     # + runs/bench/panda_torque_check.json
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from benchmarks import harness
from envs.panda_reach import PANDA_LIMITS, PANDA_PUBLISHED_DDQ_MAX, PandaReachEnv
from envs.torque_check import kernel_ddq_factor, kernel_velocity_caps, sample_torque_demand

SCRIPT = "benchmarks.safety.panda_torque_check"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--samples", type=int, default=20000, help="random states per seed (default 20000)")
    parser.add_argument("--refine-starts", type=int, default=16, help="local searches per joint (default 16)")
    parser.add_argument("--refine-steps", type=int, default=1000, help="steps per local search (default 1000)")
    parser.add_argument("--reserve", type=float, default=0.05, help="share of each torque limit kept free")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--tol", type=float, default=0.01, help="bisection: relative bracket width (default 0.01)")
    harness.add_out_argument(parser)
    args = parser.parse_args(argv)
    report = harness.Report(SCRIPT, argv)

    env = PandaReachEnv()
    tau_max, dq_max = env.torque_limits(), PANDA_LIMITS.dq_max
    kw = dict(samples=args.samples, reserve=args.reserve, refine_starts=args.refine_starts,
              refine_steps=args.refine_steps)
    np.set_printoptions(precision=4, suppress=True)
    print(f"reserve {args.reserve:.0%}; per seed {args.samples} random states + {args.refine_starts} local searches "
          f"x {args.refine_steps} steps per joint")
    print(f"torque limits (N m):          {tau_max}")
    print(f"published ddq_max (rad/s^2):  {PANDA_PUBLISHED_DDQ_MAX}")
    at_rest = sample_torque_demand(env.model, np.arange(7), np.arange(7), env.model.jnt_range, np.zeros(7),
                                   samples=args.samples, seed=args.seeds[0])
    print(f"at rest, max |gravity| (N m): {at_rest.drift.max(axis=0)}  ({args.samples} random configurations)")
    random_only = sample_torque_demand(env.model, np.arange(7), np.arange(7), env.model.jnt_range, dq_max,
                                       samples=args.samples, seed=args.seeds[0])
    print(f"random states only, max |bias - passive| (N m): {random_only.drift.max(axis=0)}  (no local search)")
    print("--- box: every |dq| <= dq_max")
    factors = []
    for seed in args.seeds:
        published = env.torque_check(dq_max, PANDA_PUBLISHED_DDQ_MAX, seed=seed, **kw)
        factors.append(published.factor)
        print(f"seed {seed}: max |bias - passive| (N m) {published.drift_max}")
        print(f"        worst required / limit, published ddq_max  {published.ratio_given}")
        print(f"        uniform factor {published.factor:.5f}, worst required / limit then {published.ratio_checked}")
    print(f"box: smallest factor over the seeds: {min(factors):.5f}")
    print(f"box: deliverable ddq_max (rad/s^2): {min(factors) * PANDA_PUBLISHED_DDQ_MAX}")

    print("--- kernel: the states of the viability kernel of t * published ddq_max")
    joints = np.arange(7)  # panda.xml: joint k is qpos k and dof k, driven by actuator k
    q_range = env.model.jnt_range
    ids = (env.model, joints, joints, q_range, dq_max)
    search = dict(reserve=args.reserve, samples=args.samples,
                  refine_starts=args.refine_starts, refine_steps=args.refine_steps)
    kernel_factors = []
    for seed in args.seeds:
        found = kernel_ddq_factor(*ids, PANDA_PUBLISHED_DDQ_MAX, tau_max, seed=seed, tol=args.tol, **search)
        kernel_factors.append(found.factor)
        print(f"seed {seed}: factor {found.factor:.5f} passes, {found.failing:.5f} fails ({found.evaluations} "
              f"bisection steps)")
        print(f"        max |bias - passive| (N m) {found.check.drift_max}")
        print(f"        worst required / limit then {found.check.ratio_given}")
    factor = min(kernel_factors)
    print(f"smallest factor over the seeds: {factor:.5f}")
    print(f"deliverable ddq_max (rad/s^2): {factor * PANDA_PUBLISHED_DDQ_MAX}")
    print(f"env ddq_max (PANDA_LIMITS):    {PANDA_LIMITS.ddq_max}")
    mid = q_range.mean(axis=1)
    print(f"  kernel speed cap at mid-range (rad/s): "
          f"{kernel_velocity_caps(mid, q_range, dq_max, PANDA_LIMITS.ddq_max)[1]}")
    fresh = max(args.seeds) + 1
    recheck = sample_torque_demand(*ids, samples=args.samples, seed=fresh,
                                   refine_ddq_max=PANDA_LIMITS.ddq_max, refine_starts=args.refine_starts,
                                   refine_steps=args.refine_steps, kernel_ddq_max=PANDA_LIMITS.ddq_max)
    ratio = recheck.required(PANDA_LIMITS.ddq_max).max(axis=0) / tau_max
    print(f"  worst required / limit on its kernel at a fresh seed ({fresh}): {ratio}")
    box = env.torque_check(dq_max, PANDA_LIMITS.ddq_max, seed=fresh, **kw)
    print(f"  the same ddq_max on the whole box, fresh seed ({fresh}):     {box.ratio_given}")
    report.figure("box_factor", min(factors), "fraction of the published ddq_max")
    report.figure("kernel_factor", factor, "fraction of the published ddq_max")
    report.figure("kernel_factors_per_seed", kernel_factors, "fraction of the published ddq_max")
    report.figure("env_ddq_max", PANDA_LIMITS.ddq_max, "rad/s^2")
    report.figure("fresh_seed_kernel_required_over_limit", ratio, "required torque / limit")
    report.figure("fresh_seed_box_required_over_limit", box.ratio_given, "required torque / limit")
    return report.finish(args.out)


if __name__ == "__main__":
    sys.exit(main())
