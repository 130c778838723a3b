"""The one harness of the benchmark scripts: how they run, time in child processes, summarise and report.

How a script runs: as a module, from the repository root::

    python -m benchmarks.speed.bench_wrapper --quick --out runs/bench

The root is then first on ``sys.path``, so ``benchmarks``, ``envs``, ``train`` and ``safe_joints`` all
import from this checkout and no script patches ``sys.path``. The one exception is in this module: a
child process that measures *other* code (``--baseline DIR``, e.g. ``git worktree add --detach DIR
<commit>``) is started by :func:`start_child` with ``BENCH_CODE=DIR`` in its environment, and importing
this module puts ``DIR`` first on ``sys.path``; ``safe_joints``, ``envs`` and ``train`` then come from
``DIR`` while the measuring code (``benchmarks``, already imported) stays this checkout's:
``benchmarks/__init__.py`` imports this module, so that happens before any script imports them. This
module imports no numpy (``cold_start`` times the import of numpy and ``safe_joints`` in its child).

What it gives the scripts:

* :func:`summary`: median, quartiles and IQR of repeated timings (units those of the values);
* :class:`Report`: the ``# command:`` line, tables (printed, and kept for the JSON), figures, targets
  with their verdict printed in one format, ``target: <figure> <= <limit>  measured: <value>  verdict:
  met`` (or ``missed``), a ``summary:`` line, and ``<--out>/<script>.json``;
* :func:`start_child`, :func:`child_result`, :func:`run_child`: one child process running the script's
  ``--worker`` entry, its result the JSON of its last output line, checked to come from the code asked
  for (:func:`worker_output` prints it); :func:`alternate_children`: paired timing of two codes,
  rounds alternating ``baseline, current, baseline, current`` so both see the same machine load.
"""

from __future__ import annotations

import json
import math
import os
import shlex
import statistics
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
CODE_VARIABLE = "BENCH_CODE"  # the code a child process measures (see the module docstring)
WORKER_FLAG = "--worker"

if os.environ.get(CODE_VARIABLE):
    sys.path.insert(0, os.environ[CODE_VARIABLE])  # the only sys.path change of the benchmarks


# ------------------------------------------------------------------------------------------------ statistics
def median(values) -> float:
    """Median of ``values`` (a non-empty sequence of numbers, any unit)."""
    return float(statistics.median(values))


def summary(values) -> dict:
    """``{"n", "median", "q1", "q3", "iqr", "min", "max"}`` of ``values`` (same unit as the values;
    quartiles by ``statistics.quantiles(method="inclusive")``, equal to the median for one value)."""
    values = [float(v) for v in values]
    q1, _, q3 = statistics.quantiles(values, n=4, method="inclusive") if len(values) > 1 else values * 3
    return {"n": len(values), "median": median(values), "q1": q1, "q3": q3, "iqr": q3 - q1,
            "min": min(values), "max": max(values)}


# ------------------------------------------------------------------------------------------------ reporting
def command_line(script: str, argv: list[str] | None) -> str:
    """``python -m <script> <args>`` of this run (``argv`` None: ``sys.argv[1:]``)."""
    return f"python -m {shlex.join([script, *(sys.argv[1:] if argv is None else argv)])}"


def add_out_argument(parser) -> None:
    """The ``--out DIR`` option every script has: the folder of its JSON report."""
    parser.add_argument("--out", metavar="DIR", help="folder for the JSON report <script>.json (default: none)")


def _plain(value):
    """``value`` as JSON can hold it (numpy scalars and arrays through ``tolist``/``item``)."""
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if hasattr(value, "tolist"):
        return value.tolist()
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    return value


class Report:
    """What one run of a script measured: printed as it goes, written as JSON by :meth:`finish`.

    ``script`` is the module name (``"benchmarks.speed.bench_wrapper"``); the JSON file is
    ``<out>/<last part>.json`` with ``script``, ``command``, ``figures`` (``{name: {"value", "unit"}}``),
    ``targets`` (``{"figure", "op", "limit", "measured", "unit", "met"}``), ``tables`` (``{name: rows as
    dicts}``), ``data`` (anything else the script keeps) and ``seconds`` (wall time of the run, s).
    """

    def __init__(self, script: str, argv: list[str] | None = None, *, print_command: bool = True) -> None:
        self.script, self.command = script, command_line(script, argv)
        self.figures: dict[str, dict] = {}
        self.targets: list[dict] = []
        self.tables: dict[str, list[dict]] = {}
        self.data: dict = {}
        self._start = time.perf_counter()
        if print_command:
            print(f"# command: {self.command}", flush=True)

    def figure(self, name: str, value, unit: str = "") -> None:
        """Keep a figure for the JSON (not printed: the script's own lines show it)."""
        self.figures[name] = {"value": _plain(value), "unit": unit}

    def target(self, figure: str, measured: float, op: str, limit: float, unit: str = "", fmt: str = ".2f") -> bool:
        """Print ``target: <figure> <op> <limit>  measured: <value>  verdict: met|missed``; whether met.
        ``op`` is ``"<="``, ``">="`` or ``"=="``; ``unit`` is appended to the limit and the value."""
        met = {"<=": measured <= limit, ">=": measured >= limit, "==": measured == limit}[op]
        suffix = f" {unit}" if unit else ""
        print(f"target: {figure} {op} {limit:{fmt}}{suffix}  measured: {measured:{fmt}}{suffix}  "
              f"verdict: {'met' if met else 'missed'}", flush=True)
        self.targets.append({"figure": figure, "op": op, "limit": limit, "measured": _plain(measured), "unit": unit,
                             "met": bool(met)})
        return bool(met)

    def table(self, name: str, header: list[str], rows: list[list], formats: list[str] | None = None,
              printed: bool = True) -> None:
        """Print ``rows`` under ``header`` (columns as wide as their widest cell; ``formats``: one format
        spec per column for the printed cells, ``""`` for ``str``), and keep them for the JSON."""
        self.tables[name] = [dict(zip(header, _plain(list(row)))) for row in rows]
        if not printed:
            return
        formats = formats or [""] * len(header)
        cells = [[format(v, f) if f else str(v) for v, f in zip(row, formats)] for row in rows]
        widths = [max([len(h), *(len(r[i]) for r in cells)]) for i, h in enumerate(header)]
        numeric = [bool(f) for f in formats]
        line = lambda row: "  ".join(c.rjust(w) if num else c.ljust(w)  # noqa: E731
                                     for c, w, num in zip(row, widths, numeric)).rstrip()
        print(line(header))
        for row in cells:
            print(line(row), flush=True)

    @property
    def missed(self) -> list[str]:
        return [t["figure"] for t in self.targets if not t["met"]]

    def finish(self, out: str | None = None, check: bool = False) -> int:
        """Print the ``summary:`` line (where there are targets), write ``<out>/<script>.json`` (``out`` given);
        the exit status: 1 if ``check`` and a target was missed, else 0."""
        if self.targets:
            met = len(self.targets) - len(self.missed)
            print(f"summary: {met} of {len(self.targets)} targets met"
                  + (f"; missed: {'; '.join(self.missed)}" if self.missed else ""))
        if out:
            path = Path(out) / f"{self.script.rsplit('.', 1)[-1]}.json"
            path.parent.mkdir(parents=True, exist_ok=True)
            payload = {"script": self.script, "command": self.command, "figures": self.figures,
                       "targets": self.targets, "tables": self.tables, "data": _plain(self.data),
                       "seconds": time.perf_counter() - self._start}
            path.write_text(json.dumps(payload, indent=1) + "\n", encoding="utf-8")
            print(f"# JSON: {path}")
        return 1 if (check and self.missed) else 0


# ------------------------------------------------------------------------------------------ child processes
def measured_code() -> str:
    """The directory whose ``safe_joints`` this process imported (imports it)."""
    import safe_joints

    return str(Path(safe_joints.__file__).resolve().parents[1])


def worker_output(payload: dict) -> None:
    """Print a worker's result as the last output line, with the code it measured (``"code"``)."""
    print(json.dumps({**_plain(payload), "code": measured_code()}), flush=True)


def start_child(script: str, args: list[str], code: str | Path | None = None, cpu: int | None = None,
                env: dict | None = None) -> subprocess.Popen:
    """Start ``python -m <script> --worker <args>`` in the repository root, measuring the code in ``code``
    (default: this checkout), pinned to CPU ``cpu`` if given, with ``env`` added to its environment."""
    environment = dict(os.environ, **(env or {}))
    environment.pop(CODE_VARIABLE, None)
    if code is not None and Path(code).resolve() != REPO:
        environment[CODE_VARIABLE] = str(Path(code).resolve())
    pin = None if cpu is None else (lambda: os.sched_setaffinity(0, {cpu}))  # in the child, before it runs
    return subprocess.Popen([sys.executable, "-m", script, WORKER_FLAG, *map(str, args)], cwd=REPO, env=environment,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, preexec_fn=pin)


def child_result(proc: subprocess.Popen, code: str | Path | None = None) -> dict:
    """The JSON result of a child started by :func:`start_child`; raises if it failed or measured other code."""
    out, err = proc.communicate()
    if proc.returncode != 0:
        raise RuntimeError(f"the child process {proc.args} failed:\n{err[-4000:]}")
    result = json.loads(out.strip().splitlines()[-1])
    expected = Path(code or REPO).resolve()
    if Path(result["code"]).resolve() != expected:
        raise RuntimeError(f"the child process measured {result['code']}, not {expected}")
    return result


def run_child(script: str, args: list[str], code: str | Path | None = None, env: dict | None = None) -> dict:
    """:func:`start_child` and wait for its :func:`child_result`."""
    return child_result(start_child(script, args, code, env=env), code)


def alternate_children(script: str, args: list[str], baseline: str | Path, rounds: int = 2,
                       on_result=None) -> dict[str, list[dict]]:
    """Paired timing of two codes: ``rounds`` rounds of one child on ``baseline`` then one on this checkout,
    one at a time; ``{"baseline": [results], "current": [results]}`` in round order. ``on_result(round,
    name, result)`` is called after each child (e.g. to print it)."""
    results: dict[str, list[dict]] = {"baseline": [], "current": []}
    for k in range(rounds):
        for name, code in (("baseline", baseline), ("current", REPO)):
            results[name].append(run_child(script, args, code))
            if on_result is not None:
                on_result(k, name, results[name][-1])
    return results
