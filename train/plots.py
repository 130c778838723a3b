"""Figures of a comparison: training return and cumulative violations vs env steps, per method.

Each curve is the mean over seeds, the shaded band the range (min to max) over seeds, read from
the runs' ``progress.csv`` (``rollout/ep_rew_mean``: SB3's mean return of the last 100 training
episodes; ``safety/cumulative_violations``: joint × substep violations so far). The violation axis
is symlog, so zero (robust) stays visible next to thousands (none).

Usage::

    python -m train.plots runs/compare_armreach            # every run folder below it
    python -m train.plots runs/a runs/b --out figures/
"""

from __future__ import annotations

import csv
import json
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np

__all__ = ["find_runs", "load_curves", "main", "plot_comparison"]

CURVES = {
    "return": ("rollout/ep_rew_mean", "training return (mean of last 100 episodes)"),
    "violations": ("safety/cumulative_violations", "cumulative violations (joint × substep)"),
}
METHOD_ORDER = ("none", "naive", "viability", "robust")


def find_runs(paths: list[str | Path]) -> list[Path]:
    """Run folders (with ``config.json``) given directly or found one level below ``paths``."""
    runs: list[Path] = []
    for path in map(Path, paths):
        if (path / "config.json").is_file():
            runs.append(path)
        elif path.is_dir():
            runs.extend(sorted(p.parent for p in path.glob("*/config.json")))
    return runs


def load_curves(run_dir: str | Path) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """``{curve: (env steps, values)}`` from a run's ``progress.csv`` (rows without a value skipped)."""
    path = Path(run_dir) / "progress.csv"
    out: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    if not path.is_file():
        return out
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    for name, (key, _) in CURVES.items():
        pairs = [(float(r["time/total_timesteps"]), float(r[key])) for r in rows
                 if r.get(key) not in (None, "") and r.get("time/total_timesteps") not in (None, "")]
        if pairs:
            if name == "violations" and pairs[0][0] > 0:
                pairs.insert(0, (0.0, 0.0))  # nothing has happened before the first step
            x, y = np.array(pairs).T
            out[name] = (x, y)
    return out


def _method(run_dir: Path) -> str:
    cfg = json.loads((run_dir / "config.json").read_text())
    return cfg["method"] + ("_native" if cfg["method"] != "none" and cfg.get("action") == "native" else "")


def plot_comparison(run_dirs: list[str | Path], out_dir: str | Path, title: str = "") -> list[Path]:
    """Write ``return.png`` and ``violations.png`` into ``out_dir``; returns the paths written."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    groups: dict[str, list[dict[str, tuple[np.ndarray, np.ndarray]]]] = defaultdict(list)
    for run in map(Path, run_dirs):
        groups[_method(run)].append(load_curves(run))
    order = sorted(groups, key=lambda m: (METHOD_ORDER.index(m.split("_")[0]) if m.split("_")[0] in METHOD_ORDER
                                          else len(METHOD_ORDER), m))
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    for name, (_, label) in CURVES.items():
        fig, ax = plt.subplots(figsize=(6.4, 4.0), dpi=120)
        for method in order:
            curves = [c[name] for c in groups[method] if name in c]
            if not curves:
                continue
            end = min(x[-1] for x, _ in curves)
            grid = np.linspace(max(x[0] for x, _ in curves), end, 200) if end > 0 else np.array([0.0])
            ys = np.array([np.interp(grid, x, y) for x, y in curves])
            line, = ax.plot(grid, ys.mean(axis=0), label=f"{method} ({len(curves)} seed{'s' * (len(curves) > 1)})")
            ax.fill_between(grid, ys.min(axis=0), ys.max(axis=0), color=line.get_color(), alpha=0.2, linewidth=0)
        if name == "violations":
            ax.set_yscale("symlog", linthresh=1.0)
        ax.set_xlabel("env steps")
        ax.set_ylabel(label)
        ax.set_title(title or label)
        ax.grid(alpha=0.3)
        ax.legend()
        fig.tight_layout()
        path = out_dir / f"{name}.png"
        fig.savefig(path)
        plt.close(fig)
        written.append(path)
    return written


def main(argv: list[str] | None = None) -> list[Path]:
    from .cli import add_out, parser

    p = parser("plots", __doc__)
    p.add_argument("paths", nargs="+", help="run folders, or folders holding run folders")
    add_out(p, None, "the PNG figures; default: the first path")
    p.add_argument("--title", default="", help="figure title")
    args = p.parse_args(argv)
    runs = find_runs(args.paths)
    if not runs:
        from safe_joints import ParameterError

        raise ParameterError(f"paths must contain run folders (with config.json). Got: {args.paths}")
    written = plot_comparison(runs, args.out or args.paths[0], args.title)
    for path in written:
        print(f"wrote {path}")
    return written


if __name__ == "__main__":
    from .cli import cli

    sys.exit(cli(main))
