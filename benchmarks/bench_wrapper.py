"""Overhead of ``SafeJointsWrapper.step`` over the raw ``env.step``.

For each case the raw env (``gym.make(env_id)``) and the wrapped env (``SafeJointsWrapper`` around a
second ``gym.make(env_id)``) run in the same process on the same sequence of random actions (one
uniform draw ``u`` in [-1, 1]^nu per step: the raw env gets the control ``u`` scaled onto its
ctrlrange, the wrapped env ``u`` itself in acceleration mode and the same control in native mode).
After a warm-up block (numba compilation), ``--reps`` blocks of ``--steps`` steps alternate
raw/wrapped (ABBA order, so a drift of the machine's load biases neither); the table reports the
median µs per step of each and their ratio. Only ``env.step`` is timed (resets at episode ends are
excluded from both).

Target: wrapped/raw <= 1.30 on Pusher-v5 and SafeJoints/PandaReach-v0 (position servos, implicitfast)
in acceleration mode (the compiled substep loop); the native mode and Reacher-v5 (RK4: compiled
stage callback) are printed for information. ``--check`` exits with status 1 when the target is missed.

    python benchmarks/bench_wrapper.py            # 7 x 2000 steps per case
    python benchmarks/bench_wrapper.py --check    # same, exit 1 on FAIL
    python benchmarks/bench_wrapper.py --quick    # smoke run (numbers meaningless)
"""

from __future__ import annotations

import argparse
import shlex
import sys
import time
import warnings
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the repo's envs package (SafeJoints/ ids)

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402

import envs  # noqa: E402, F401  (registers SafeJoints/PandaReach-v0)
from safe_joints import SafeJointsWrapper  # noqa: E402

TARGET = 1.30
CASES = [  # (env id, dq_max, action mode, judged against the target)
    ("Pusher-v5", 1.0, "acceleration", True),
    ("Pusher-v5", 1.0, "native", False),
    ("Reacher-v5", 5.0, "acceleration", False),
    ("SafeJoints/PandaReach-v0", None, "acceleration", True),  # position servos; dq_max from the env
    ("SafeJoints/PandaReach-v0", None, "native", False),
]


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


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--reps", type=int, default=7, help="interleaved blocks per variant (default 7)")
    parser.add_argument("--steps", type=int, default=2000, help="steps per block (default 2000)")
    parser.add_argument("--quick", action="store_true", help="smoke run: 3 blocks of 100 steps")
    parser.add_argument("--check", action="store_true", help=f"exit 1 if wrapped/raw > {TARGET} on the target case")
    args = parser.parse_args(argv)
    reps, steps = (3, 100) if args.quick else (args.reps, args.steps)
    warmup = min(steps, 300)
    warnings.filterwarnings("ignore", message="Cannot cache compiled function")

    print(f"# command: python {shlex.join(['benchmarks/bench_wrapper.py', *(sys.argv[1:] if argv is None else argv)])}")
    print(f"# {reps} interleaved blocks x {steps} steps per variant after {warmup} warm-up steps; medians of "
          f"µs per env.step; target wrapped/raw <= {TARGET:.2f} on the acceleration-mode cases marked PASS/FAIL")
    print(f"{'env':<24} {'mode':<13} {'raw_us':>8} {'wrapped_us':>11} {'ratio':>7}  verdict")
    failed = False
    spreads = []
    for env_id, dq_max, mode, judged in CASES:
        raw_us, wrapped_us, t_raw, t_wrapped = bench_case(env_id, dq_max, mode, reps, steps, warmup)
        ratio = wrapped_us / raw_us
        verdict = ("PASS" if ratio <= TARGET else "FAIL") if judged else "info"
        failed |= verdict == "FAIL"
        print(f"{env_id:<24} {mode:<13} {raw_us:>8.1f} {wrapped_us:>11.1f} {ratio:>6.2f}x  {verdict}", flush=True)
        spreads.append(f"#   {env_id} {mode}: raw {min(t_raw):.1f}-{max(t_raw):.1f} µs, "
                       f"wrapped {min(t_wrapped):.1f}-{max(t_wrapped):.1f} µs")
    print("# block spread (min-max):")
    print("\n".join(spreads))
    return 1 if (args.check and failed) else 0


if __name__ == "__main__":
    sys.exit(main())
