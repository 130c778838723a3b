"""Speed of ``safe_joints.acc_bounds`` on the 7-joint Baxter arm (single thread).

Figures, each printed with its target:

(a) throughput: one call on a batch of 1e6 random 7-joint states, best of 5 runs, in million
    joint-bounds per second (target >= 20 M/s);
(b) latency: one call on a single 7-joint state, median over many calls, in µs (target <= 10 µs);
(c) the same kernel run as plain scalar Python: a child process (:func:`benchmarks.harness.run_child`)
    with ``NUMBA_DISABLE_JIT=1`` executes the identical source without compiling it; reported in µs
    per joint and µs per 7-joint call, with the speed-ups of the compiled kernel over it.

The targets print as ``target: throughput >= 20.00 M joint-bounds/s  measured: ...  verdict: met``.

Usage::

    python -m benchmarks.speed.bench_bounds            # full run (a few seconds)
    python -m benchmarks.speed.bench_bounds --quick    # smoke run: smaller batches, fewer repeats
    python -m benchmarks.speed.bench_bounds --check    # exit 1 if a target is missed
    python -m benchmarks.speed.bench_bounds --out runs/bench   # + runs/bench/bench_bounds.json

The exit code is 0 otherwise: the script is a report.
"""

from __future__ import annotations

import os

# Single thread, set before numba (or numpy's BLAS) is imported.
for _var in ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from benchmarks import harness  # noqa: E402
from envs.arm_reach import BAXTER_LIMITS  # noqa: E402
from safe_joints import JointLimits, acc_bounds, max_wbar  # noqa: E402

SCRIPT = "benchmarks.speed.bench_bounds"

BAXTER = {name: getattr(BAXTER_LIMITS, name).tolist() for name in ("q_min", "q_max", "dq_max", "ddq_max")}
DT = 0.05
THROUGHPUT_TARGET = 20.0  # million joint-bounds per second
LATENCY_TARGET = 10.0  # µs per 7-joint call


def _setup():
    limits = JointLimits(**BAXTER)
    wbar = 0.33 * limits.ddq_max
    assert np.all(wbar <= max_wbar(limits, DT))
    return limits, wbar


def _states(limits: JointLimits, m: int, seed: int = 0):
    """``m`` random states, ``(m, 7)``: uniform in the position range and ``|dq| <= dq_max`` (some are
    outside the viability kernel, so the recovery branch is exercised as well)."""
    rng = np.random.default_rng(seed)
    q = rng.uniform(limits.q_min, limits.q_max, (m, limits.n))
    dq = rng.uniform(-limits.dq_max, limits.dq_max, (m, limits.n))
    return q, dq


def _median_call_us(fn, calls: int) -> float:
    times = []
    for _ in range(calls):
        t0 = time.perf_counter_ns()
        fn()
        times.append(time.perf_counter_ns() - t0)
    return harness.median(times) / 1e3


def scalar_worker(batch: int, calls: int) -> dict:
    """Run in the ``NUMBA_DISABLE_JIT=1`` subprocess: the kernel as plain Python."""
    from safe_joints.core import joint_kernel as _kernel

    limits, wbar = _setup()
    q, dq = _states(limits, batch, seed=1)
    acc_bounds(q[:2], dq[:2], limits, DT, wbar)  # imports, caches
    t0 = time.perf_counter()
    acc_bounds(q, dq, limits, DT, wbar)
    per_joint = (time.perf_counter() - t0) / (batch * limits.n) * 1e6
    one_q, one_dq = q[0].copy(), dq[0].copy()
    per_call = _median_call_us(lambda: acc_bounds(one_q, one_dq, limits, DT, wbar), calls)
    check_q, check_dq = _states(limits, 200, seed=2)
    b = acc_bounds(check_q, check_dq, limits, DT, wbar)
    jit_disabled = not hasattr(_kernel.bounds_batch, "signatures")
    return dict(per_joint_us=per_joint, per_call_us=per_call, lower=b.lower.tolist(), upper=b.upper.tolist(),
                jit_disabled=jit_disabled)


def run_scalar_subprocess(batch: int, calls: int) -> dict:
    """:func:`scalar_worker` in a child process with ``NUMBA_DISABLE_JIT=1``."""
    return harness.run_child(SCRIPT, [batch, calls], env={"NUMBA_DISABLE_JIT": "1"})


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="small batches and few repeats (smoke test)")
    parser.add_argument("--check", action="store_true", help="exit with status 1 if a target is missed")
    harness.add_out_argument(parser)
    if argv is None and sys.argv[1:2] == [harness.WORKER_FLAG]:  # the plain-Python child of (c)
        harness.worker_output(scalar_worker(int(sys.argv[2]), int(sys.argv[3])))
        return 0
    args = parser.parse_args(argv)

    import numba

    from safe_joints.core import joint_kernel as _kernel

    batch = 100_000 if args.quick else 1_000_000
    repeats = 3 if args.quick else 5
    calls = 3_000 if args.quick else 30_000
    scalar_batch = 200 if args.quick else 2_000
    scalar_calls = 30 if args.quick else 300

    report = harness.Report(SCRIPT, argv)
    limits, wbar = _setup()
    parallel = bool(_kernel.bounds_batch.targetoptions.get("parallel", False))
    print("safe_joints.acc_bounds benchmark: Baxter arm (7 joints), dt = 0.05 s, wbar = 0.33 ddq_max, robust method")
    print(f"numba {numba.__version__}, NUMBA_NUM_THREADS = {numba.config.NUMBA_NUM_THREADS}, "
          f"kernel parallel = {parallel}, numpy {np.__version__}, python {sys.version.split()[0]}"
          + (", QUICK run" if args.quick else ""))

    # (a) throughput
    q, dq = _states(limits, batch)
    acc_bounds(q[:10], dq[:10], limits, DT, wbar)  # compile / load the cache
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        acc_bounds(q, dq, limits, DT, wbar)
        best = min(best, time.perf_counter() - t0)
    throughput = batch * limits.n / best / 1e6
    compiled_per_joint_us = best / (batch * limits.n) * 1e6

    # (b) latency
    one_q, one_dq = q[0].copy(), dq[0].copy()
    for _ in range(200):
        acc_bounds(one_q, one_dq, limits, DT, wbar)
    latency = _median_call_us(lambda: acc_bounds(one_q, one_dq, limits, DT, wbar), calls)

    # (c) plain Python
    scalar = run_scalar_subprocess(scalar_batch, scalar_calls)
    check_q, check_dq = _states(limits, 200, seed=2)
    b = acc_bounds(check_q, check_dq, limits, DT, wbar)
    diff = max(float(np.max(np.abs(b.lower - np.array(scalar["lower"])))),
               float(np.max(np.abs(b.upper - np.array(scalar["upper"])))))

    per_joint_speedup = scalar["per_joint_us"] / compiled_per_joint_us
    per_call_speedup = scalar["per_call_us"] / latency
    print()
    report.table("figures", ["figure", "measured", "unit"], [
        [f"(a) throughput, {batch:,} states x 7 joints, best of {repeats}", throughput, "M joint-bounds/s"],
        [f"(b) latency, one 7-joint state, median of {calls}", latency, "µs/call"],
        ["(c) plain Python (NUMBA_DISABLE_JIT=1), per joint", scalar["per_joint_us"], "µs/joint"],
        [f"    plain Python, one 7-joint state, median of {scalar_calls}", scalar["per_call_us"], "µs/call"],
    ], ["", ".2f", ""])
    for name, value, unit in ((("throughput", throughput, "M joint-bounds/s"), ("latency", latency, "µs/call"),
                               ("plain_python_per_joint", scalar["per_joint_us"], "µs/joint"),
                               ("plain_python_per_call", scalar["per_call_us"], "µs/call"),
                               ("speedup_per_joint", per_joint_speedup, "x"),
                               ("speedup_per_call", per_call_speedup, "x"), ("max_difference", diff, "rad/s²"))):
        report.figure(name, value, unit)
    print()
    print(f"speed-up of the compiled kernel over plain Python: {per_joint_speedup:,.0f}x "
          f"per joint (batched), {per_call_speedup:,.1f}x per 7-joint call")
    print(f"plain-Python results equal the compiled ones: max |difference| = {diff:.3g} rad/s² "
          f"(JIT disabled in the worker: {scalar['jit_disabled']})")
    report.target("throughput", throughput, ">=", THROUGHPUT_TARGET, "M joint-bounds/s")
    report.target("latency", latency, "<=", LATENCY_TARGET, "µs/call")
    return report.finish(args.out, args.check)


if __name__ == "__main__":
    sys.exit(main())
