"""Training throughput of PPO with the robust wrapper against PPO without a safety layer.

Both methods train alternately in this one process (``none, robust, none, robust, ...``) on the
same env, disturbance and hyperparameters, so they see the same machine load; the figure is the
ratio of the median env steps per second. Target: robust >= 0.8x none, printed as ``target: ratio
robust / none >= 0.80  measured: ...  verdict: met|missed``. A short untimed run of each
method comes first (``--warmup`` steps), so that numba's one-off compilation of the substep code
and torch's start-up are not counted as throughput.

Usage::

    python -m benchmarks.speed.bench_training                       # ArmReach-v0, 5 x 20000 steps each
    python -m benchmarks.speed.bench_training --env Pusher-v5 --action native
    python -m benchmarks.speed.bench_training --out runs/bench      # + runs/bench/bench_training.json
"""

from __future__ import annotations

import argparse
import tempfile

from benchmarks import harness
from train import ppo

SCRIPT = "benchmarks.speed.bench_training"
TARGET = 0.8  # robust / none, env steps/s


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--env", default="SafeJoints/ArmReach-v0")
    parser.add_argument("--action", default="acceleration", help="robust wrapper action mode")
    parser.add_argument("--timesteps", type=int, default=20_000, help="env steps per run")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--warmup", type=int, default=1000, help="env steps of the untimed first run per method")
    parser.add_argument("--check", action="store_true", help="exit 1 if the ratio is below 0.8")
    harness.add_out_argument(parser)
    args = parser.parse_args(argv)
    report = harness.Report(SCRIPT, argv)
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
    none, robust = harness.median(rates["none"]), harness.median(rates["robust"])
    ratio = robust / none
    print(f"\nPPO training throughput on {args.env} (uniform disturbance 0.33 ddq_max, {args.repeats} alternating runs "
          f"of {args.timesteps} steps each after a {args.warmup}-step warm-up, this process)")
    print(f"  none    {none:8.0f} env steps/s  (runs: {', '.join(f'{r:.0f}' for r in rates['none'])})")
    print(f"  robust  {robust:8.0f} env steps/s  (runs: {', '.join(f'{r:.0f}' for r in rates['robust'])})")
    for method in ("none", "robust"):
        report.figure(f"{method}_env_steps_per_s", harness.summary(rates[method]), "env steps/s")
    report.figure("ratio", ratio, "robust / none")
    report.target("ratio robust / none", ratio, ">=", TARGET)
    return report.finish(args.out, args.check)


if __name__ == "__main__":
    raise SystemExit(main())
