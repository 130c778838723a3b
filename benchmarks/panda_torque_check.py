"""Which of Franka's published joint accelerations can the Panda's torque limits always deliver?

For the servo-driven Panda of ``envs/assets/panda.xml`` (Gaz et al. 2019 inertial parameters,
armature included), at sampled states with ``q`` in Franka's joint range and ``|dq| <= dq_max``
(published: 2.175 rad/s joints 1-4, 2.61 rad/s joints 5-7), the largest torque any acceleration
command within the published ``ddq_max`` = (15, 7.5, 10, 12.5, 15, 20, 20) rad/s² can need is

    sum_j |M_ij| ddq_max_j + |bias_i - passive_i| + frictionloss_i      (N m, per joint i),

(``M`` with ``h diag(damping)`` added, as implicitfast integrates the damping), to be compared with
the torque limits 87 N m (joints 1-4) and 12 N m (joints 5-7). Random states (uniform, range
corners, velocity-box vertices) are followed by a local search that climbs each joint's worst
case (:func:`envs.torque_check.sample_torque_demand`); :func:`envs.torque_check.check_ddq_max`
then scales ``ddq_max`` by the largest uniform factor that fits every joint with a reserve of
``--reserve`` of each torque limit. The result is hard-coded in ``envs/panda_reach.py``.

    python benchmarks/panda_torque_check.py                      # 20000 samples, 5 % reserve
    python benchmarks/panda_torque_check.py --samples 2000 --reserve 0.1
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
from envs.torque_check import check_ddq_max, sample_torque_demand  # noqa: E402


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--samples", type=int, default=20000, help="random states (default 20000)")
    parser.add_argument("--reserve", type=float, default=0.05, help="share of each torque limit kept free")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)

    env = PandaReachEnv()
    tau_max = env.torque_limits()
    demand = sample_torque_demand(env.model, env._qpos_ids, env._dof_ids, env._q_range, PANDA_LIMITS.dq_max,
                                  samples=args.samples, seed=args.seed, refine_ddq_max=PANDA_PUBLISHED_DDQ_MAX)
    result = check_ddq_max(demand, PANDA_PUBLISHED_DDQ_MAX, tau_max, reserve=args.reserve)
    np.set_printoptions(precision=4, suppress=True)
    print(f"states: {args.samples} random + {len(demand.drift) - args.samples} refined, seed {args.seed}, "
          f"reserve {args.reserve:.0%}")
    print(f"torque limits (N m):                  {tau_max}")
    print(f"max |bias - passive| (N m):           {demand.drift.max(axis=0)}")
    print(f"published ddq_max (rad/s^2):          {PANDA_PUBLISHED_DDQ_MAX}")
    print(f"  worst required / limit:             {result.ratio_given}")
    print(f"uniform factor:                       {result.factor:.4f}")
    print(f"deliverable ddq_max (rad/s^2):        {result.ddq_max}")
    print(f"  worst required / limit:             {result.ratio_checked}")
    print(f"env ddq_max (PANDA_LIMITS, rad/s^2):  {PANDA_LIMITS.ddq_max}")
    print(f"  worst required / limit:             {np.max(demand.required(PANDA_LIMITS.ddq_max), axis=0) / tau_max}")


if __name__ == "__main__":
    main()
