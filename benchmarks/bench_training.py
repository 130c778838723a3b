"""Training throughput of PPO with the robust wrapper against PPO without a safety layer.

Both methods train alternately in this one process (``none, robust, none, robust, ...``) on the
same env, disturbance and hyperparameters, so they see the same machine load; the figure is the
ratio of the median env steps per second. Target: robust >= 0.8x none. A short untimed run of each
method comes first (``--warmup`` steps), so that numba's one-off compilation of the substep code
and torch's start-up are not counted as throughput.

Usage::

    python benchmarks/bench_training.py                       # ArmReach-v0, 5 x 20000 steps each
    python benchmarks/bench_training.py --env Pusher-v5 --action native
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from train import ppo  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--env", default="SafeJoints/ArmReach-v0")
    parser.add_argument("--action", default="acceleration", help="robust wrapper action mode")
    parser.add_argument("--timesteps", type=int, default=20_000, help="env steps per run")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--warmup", type=int, default=1000, help="env steps of the untimed first run per method")
    parser.add_argument("--check", action="store_true", help="exit 1 if the ratio is below 0.8")
    args = parser.parse_args(argv)
    rates: dict[str, list[float]] = {"none": [], "robust": []}
    with tempfile.TemporaryDirectory() as out:
        def train(method: str, steps: int, seed: int) -> float:
            extra = ["--action", args.action] if method == "robust" else []
            summary = ppo.main(["--env", args.env, "--method", method, "--wbar-fraction", "0.33",
                                "--disturbance", "uniform",
                                "--timesteps", str(steps), "--seed", str(seed), "--out", out,
                                "--no-progress", "--quiet", "--overwrite", *extra])
            return summary["env_steps_per_s"]

        if args.warmup:
            for method in ("none", "robust"):
                train(method, args.warmup, 1000)
        for k in range(args.repeats):
            for method in ("none", "robust"):
                rates[method].append(train(method, args.timesteps, k))
    none, robust = statistics.median(rates["none"]), statistics.median(rates["robust"])
    ratio = robust / none
    print(f"\nPPO training throughput on {args.env} (uniform disturbance 0.33 ddq_max, {args.repeats} alternating runs "
          f"of {args.timesteps} steps each after a {args.warmup}-step warm-up, this process)")
    print(f"  none    {none:8.0f} env steps/s  (runs: {', '.join(f'{r:.0f}' for r in rates['none'])})")
    print(f"  robust  {robust:8.0f} env steps/s  (runs: {', '.join(f'{r:.0f}' for r in rates['robust'])})")
    print(f"  ratio robust / none = {ratio:.2f}  (target >= 0.80: {'PASS' if ratio >= 0.8 else 'FAIL'})")
    return 1 if args.check and ratio < 0.8 else 0


if __name__ == "__main__":
    raise SystemExit(main())
