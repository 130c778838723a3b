"""Benchmark suite: ``speed/`` (time per call, per step, per frame; training throughput) and ``safety/``
(violations counted independently of the wrapper, margins, calibration). Run each script as a module
from the repository root, ``python -m benchmarks.speed.bench_wrapper``; ``benchmarks/README.md`` lists
them, and :mod:`benchmarks.harness` is what they share."""

from . import harness  # noqa: F401  (imported first: a --baseline child's sys.path, see its docstring)
