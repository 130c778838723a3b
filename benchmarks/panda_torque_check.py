"""Which of Franka's published joint accelerations can the Panda's torque limits always deliver?

For the servo-driven Panda of ``envs/assets/panda.xml`` (Gaz et al. 2019 inertial parameters,
armature included), at sampled states with ``q`` in Franka's joint range and ``|dq| <= dq_max``
(published: 2.175 rad/s joints 1-4, 2.61 rad/s joints 5-7), the largest torque any acceleration
command within the published ``ddq_max`` = (15, 7.5, 10, 12.5, 15, 20, 20) rad/s² can need is

    sum_j |M_ij| ddq_max_j + |bias_i - passive_i| + frictionloss_i      (N m, per joint i),

(``M`` with ``h (damping + kv)`` added, what implicitfast integrates implicitly), to be compared with
the torque limits 87 N m (joints 1-4) and 12 N m (joints 5-7). Random states (uniform, range
corners, velocity-box vertices) are followed by a local search that climbs each joint's worst
case (``PandaReachEnv.torque_check``, :mod:`envs.torque_check`); :func:`envs.torque_check.check_ddq_max`
then scales ``ddq_max`` by the largest uniform factor that fits every joint with a reserve of
``--reserve`` of each torque limit. The smallest factor over ``--seeds``, rounded down, is
hard-coded in ``envs/panda_reach.py``; the last line rechecks those values at a fresh seed.

    python benchmarks/panda_torque_check.py                      # seeds 0 1 2, 5 % reserve (~40 s)
    python benchmarks/panda_torque_check.py --samples 2000 --refine-steps 300 --seeds 0   # quick
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from envs.panda_reach import PANDA_LIMITS, PANDA_PUBLISHED_DDQ_MAX, PandaReachEnv  # noqa: E402
from envs.torque_check import sample_torque_demand  # noqa: E402


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--samples", type=int, default=20000, help="random states per seed (default 20000)")
    parser.add_argument("--refine-starts", type=int, default=16, help="local searches per joint (default 16)")
    parser.add_argument("--refine-steps", type=int, default=1000, help="steps per local search (default 1000)")
    parser.add_argument("--reserve", type=float, default=0.05, help="share of each torque limit kept free")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    args = parser.parse_args(argv)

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
    factors = []
    for seed in args.seeds:
        published = env.torque_check(dq_max, PANDA_PUBLISHED_DDQ_MAX, seed=seed, **kw)
        factors.append(published.factor)
        print(f"seed {seed}: max |bias - passive| (N m) {published.drift_max}")
        print(f"        worst required / limit, published ddq_max  {published.ratio_given}")
        print(f"        uniform factor {published.factor:.5f}, worst required / limit then {published.ratio_checked}")
    factor = min(factors)
    print(f"smallest factor over the seeds: {factor:.5f}")
    print(f"deliverable ddq_max (rad/s^2): {factor * PANDA_PUBLISHED_DDQ_MAX}")
    print(f"env ddq_max (PANDA_LIMITS):    {PANDA_LIMITS.ddq_max}")
    used = env.torque_check(dq_max, PANDA_LIMITS.ddq_max, seed=max(args.seeds) + 1, **kw)
    print(f"  worst required / limit at a fresh seed ({max(args.seeds) + 1}): {used.ratio_given}")

if __name__ == "__main__":
    main()
