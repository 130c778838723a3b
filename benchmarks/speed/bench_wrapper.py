"""Overhead of ``SafeJointsWrapper.step`` over the raw ``env.step``.

For each case the raw env (``gym.make(env_id)``) and the wrapped env (``SafeJointsWrapper`` around a
second ``gym.make(env_id)``) run in the same process on the same sequence of random actions (one
uniform draw ``u`` in [-1, 1]^nu per step: the raw env gets the control ``u`` scaled onto its
ctrlrange, the wrapped env ``u`` itself in acceleration mode and the same control in native mode).
After a warm-up block (numba compilation), ``--reps`` blocks of ``--steps`` steps alternate
raw/wrapped (ABBA order, so a drift of the machine's load biases neither); the table reports the
median µs per step of each, their ratio, and the median of the per-rep ratios (``paired``: each
rep's raw and wrapped blocks run back to back), on which the verdict is. The paired ratio is the
one that survives a host whose speed jumps between two levels: on the 2-core VMs used here the raw
Pusher-v5 step ran at 37 µs or at 51-55 µs, switching every few seconds
(``/tmp`` probe of 60 blocks of 500 steps), so medians of blocks taken seconds apart can mix the
two levels while a pair is almost always within one. Only ``env.step`` is timed (resets at episode
ends are excluded from both).

Targets (wrapped/raw): Pusher-v5 acceleration <= 1.20, Pusher-v5 native <= 1.30, Reacher-v5
(RK4, stages compiled in MuJoCo's control callback) <= 1.30, SafeJoints/PandaReach-v0 (position servos,
implicitfast) acceleration and native <= 1.30, each printed as ``target: <env> <mode> paired ratio <= ...
measured: ...  verdict: met|missed``. ``--check`` exits with status 1 when one is missed.

``--baseline DIR`` also measures steps/s of SingleJoint-v0 (RK4, 10 substeps) with a uniform
disturbance (``DisturbanceWrapper`` alpha 0.33 inside ``SafeJointsWrapper(wbar=0.33 ddq_max)``)
with this code and with the code in ``DIR`` (e.g. a git worktree of an older commit), in
alternating rounds (baseline, current, baseline, current) in child processes
(:func:`benchmarks.harness.alternate_children`), so both see the same machine load; the table reports
the median µs per step of each and the speed-up (target >= 3.0).

    python -m benchmarks.speed.bench_wrapper            # 7 x 2000 steps per case
    python -m benchmarks.speed.bench_wrapper --check    # same, exit 1 if a target is missed
    python -m benchmarks.speed.bench_wrapper --quick    # smoke run (numbers meaningless)
    python -m benchmarks.speed.bench_wrapper --baseline /tmp/base   # + SingleJoint-v0 before/after
    python -m benchmarks.speed.bench_wrapper --env Pusher-v5        # one env's cases
    python -m benchmarks.speed.bench_wrapper --cpu 1                # pinned to CPU 1 (children too)
    python -m benchmarks.speed.bench_wrapper --quick --out runs/bench   # + runs/bench/bench_wrapper.json
"""

from __future__ import annotations

import argparse
import os
import sys
import time
import warnings

import gymnasium as gym
import numpy as np

import envs  # noqa: F401  (registers SafeJoints/PandaReach-v0)
from benchmarks import harness
from safe_joints import SafeJointsWrapper

SCRIPT = "benchmarks.speed.bench_wrapper"
CASES = [  # (env id, dq_max, action mode, target wrapped/raw)
    ("Pusher-v5", 1.0, "acceleration", 1.20),
    ("Pusher-v5", 1.0, "native", 1.30),
    ("Reacher-v5", 5.0, "acceleration", 1.30),
    ("SafeJoints/PandaReach-v0", None, "acceleration", 1.30),  # position servos; dq_max from the env
    ("SafeJoints/PandaReach-v0", None, "native", 1.30),
]
SPEEDUP_TARGET = 3.0  # SingleJoint-v0 with a uniform disturbance: steps/s over the baseline


def _timed_block(env, actions: np.ndarray, seed: int) -> float:
    """Seconds spent in ``env.step`` over ``actions`` (resets at episode ends not counted)."""
    env.reset(seed=seed)
    total = 0.0
    step = env.step
    start = time.perf_counter()
    for action in actions:
        _, _, terminated, truncated, _ = step(action)
        if terminated or truncated:
            total += time.perf_counter() - start
            env.reset()
            start = time.perf_counter()
    return total + time.perf_counter() - start


def bench_case(env_id: str, dq_max: float | None, mode: str, reps: int, steps: int, warmup: int, seed: int = 0):
    """``(raw µs/step, wrapped µs/step)`` medians over ``reps`` interleaved blocks."""
    raw = gym.make(env_id)
    wrapped = SafeJointsWrapper(gym.make(env_id), dq_max=dq_max, action=mode)
    low, high = raw.action_space.low.astype(np.float64), raw.action_space.high.astype(np.float64)
    rng = np.random.default_rng(seed)
    unit = rng.uniform(-1.0, 1.0, (steps, low.shape[0]))
    controls = low + (unit + 1.0) / 2.0 * (high - low)
    raw_actions = controls.astype(np.float32)
    wrapped_actions = (unit if mode == "acceleration" else controls).astype(np.float32)
    _timed_block(raw, raw_actions[:warmup], seed)
    _timed_block(wrapped, wrapped_actions[:warmup], seed)
    t_raw, t_wrapped = [], []
    for rep in range(reps):
        order = ((raw, raw_actions, t_raw), (wrapped, wrapped_actions, t_wrapped))
        if rep % 2:
            order = order[::-1]
        for env, actions, out in order:
            out.append(_timed_block(env, actions, seed + rep) / steps * 1e6)
    raw.close()
    wrapped.close()
    return float(np.median(t_raw)), float(np.median(t_wrapped)), t_raw, t_wrapped


def single_joint_blocks(reps: int, steps: int, warmup: int, seed: int = 0) -> dict[str, list[float]]:
    """µs per step of ``reps`` blocks of SingleJoint-v0 + uniform disturbance + SafeJointsWrapper
    (``"stack"``) and of the raw env (``"raw"``, zero disturbance, no wrapper), interleaved."""

    probe = gym.make("SafeJoints/SingleJoint-v0")
    wbar = 0.33 * probe.unwrapped.joint_limits.ddq_max
    env = envs.DisturbanceWrapper(gym.make("SafeJoints/SingleJoint-v0"), {"type": "uniform", "wbar_fraction": 0.33})
    env = SafeJointsWrapper(env, wbar=wbar)
    raw = gym.make("SafeJoints/SingleJoint-v0")
    actions = np.random.default_rng(seed).uniform(-1.0, 1.0, (steps, 1)).astype(np.float32)
    _timed_block(env, actions[:warmup], seed)
    _timed_block(raw, actions[:warmup], seed)
    out: dict[str, list[float]] = {"stack": [], "raw": []}
    for rep in range(reps):
        out["stack"].append(_timed_block(env, actions, seed + rep) / steps * 1e6)
        out["raw"].append(_timed_block(raw, actions, seed + rep) / steps * 1e6)
    return out


def single_joint_speedup(baseline: str, reps: int, steps: int, warmup: int) -> tuple[float, float, float, list, list]:
    """Median µs/step of the baseline code, of this code and of the raw env, two alternating rounds of
    ``reps`` blocks each (child processes: baseline, current, baseline, current)."""
    rounds = harness.alternate_children(SCRIPT, [reps, steps, warmup], baseline, rounds=2)
    before = [t for r in rounds["baseline"] for t in r["stack"]]
    after = [t for r in rounds["current"] for t in r["stack"]]
    raw = [t for r in rounds["current"] for t in r["raw"]]
    return harness.median(before), harness.median(after), harness.median(raw), before, after


def main(argv: list[str] | None = None) -> int:
    if argv is None and sys.argv[1:2] == [harness.WORKER_FLAG]:  # a child of single_joint_speedup
        warnings.filterwarnings("ignore")
        reps, steps, warmup = (int(x) for x in sys.argv[2:5])
        harness.worker_output(single_joint_blocks(reps, steps, warmup))
        return 0
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--reps", type=int, default=7, help="interleaved blocks per variant (default 7)")
    parser.add_argument("--steps", type=int, default=2000, help="steps per block (default 2000)")
    parser.add_argument("--quick", action="store_true", help="smoke run: 3 blocks of 100 steps")
    parser.add_argument("--check", action="store_true", help="exit 1 if a target is missed")
    parser.add_argument("--baseline", help="directory of the code to compare SingleJoint-v0 steps/s against")
    parser.add_argument("--env", action="append", help="only this env id (repeatable; default: every case)")
    parser.add_argument("--cpu", type=int, help="pin this process and its children to one CPU (less scheduler noise)")
    harness.add_out_argument(parser)
    args = parser.parse_args(argv)
    unknown = sorted(set(args.env or ()) - {case[0] for case in CASES})
    if unknown:
        parser.error(f"--env must be one of {sorted({case[0] for case in CASES})}. Got: {', '.join(unknown)}")
    if args.cpu is not None:  # both variants run on the same core, so neither gains from a migration
        os.sched_setaffinity(0, {args.cpu})
    reps, steps = (3, 100) if args.quick else (args.reps, args.steps)
    warmup = min(steps, 300)
    warnings.filterwarnings("ignore", message="Cannot cache compiled function")

    report = harness.Report(SCRIPT, argv)
    print(f"# {reps} interleaved blocks x {steps} steps per variant after {warmup} warm-up steps; medians of "
          f"µs per env.step; verdicts on paired (the median of the per-rep ratios)", flush=True)
    rows, spreads = [], []
    for env_id, dq_max, mode, target in CASES:
        if args.env and env_id not in args.env:
            continue
        raw_us, wrapped_us, t_raw, t_wrapped = bench_case(env_id, dq_max, mode, reps, steps, warmup)
        ratio = wrapped_us / raw_us
        paired = harness.median(np.array(t_wrapped) / np.array(t_raw))  # each rep's blocks ran back to back
        report.target(f"{env_id} {mode} paired ratio", paired, "<=", target)
        rows.append([env_id, mode, raw_us, wrapped_us, ratio, paired])
        report.data[f"{env_id} {mode}"] = {"raw_us": harness.summary(t_raw), "wrapped_us": harness.summary(t_wrapped),
                                           "raw_blocks_us": t_raw, "wrapped_blocks_us": t_wrapped}
        spreads.append(f"#   {env_id} {mode}: raw {min(t_raw):.1f}-{max(t_raw):.1f} µs, "
                       f"wrapped {min(t_wrapped):.1f}-{max(t_wrapped):.1f} µs, ratio of the fastest blocks "
                       f"{min(t_wrapped) / min(t_raw):.2f}x")
    report.table("cases", ["env", "mode", "raw_us", "wrapped_us", "ratio", "paired"], rows,
                 ["", "", ".1f", ".1f", ".2f", ".2f"])
    # (the fastest blocks' ratio shows what a load on the machine hid)
    print("# block spread (min-max):")
    print("\n".join(spreads))
    if args.baseline:
        before, after, raw_us, t_before, t_after = single_joint_speedup(args.baseline, reps, steps, warmup)
        speedup = before / after
        print(f"# SingleJoint-v0 + uniform disturbance (alpha 0.33) + SafeJointsWrapper, baseline {args.baseline}; "
              f"rounds baseline, current, baseline, current of {reps} blocks x {steps} steps, child processes")
        report.table("single_joint", ["code", "us/step", "steps/s"],
                     [["baseline", before, 1e6 / before], ["current", after, 1e6 / after],
                      ["raw env", raw_us, 1e6 / raw_us]], ["", ".1f", ".0f"])
        print(f"# raw env: no wrapper, no disturbance: the bound on any speed-up, baseline/raw = "
              f"{before / raw_us:.2f}x")
        report.target("SingleJoint-v0 speed-up over the baseline", speedup, ">=", SPEEDUP_TARGET)
        report.data["single_joint"] = {"baseline_blocks_us": t_before, "current_blocks_us": t_after}
        print(f"#   spread: baseline {min(t_before):.1f}-{max(t_before):.1f} µs, current {min(t_after):.1f}-"
              f"{max(t_after):.1f} µs")
    return report.finish(args.out, args.check)


if __name__ == "__main__":
    sys.exit(main())
