"""Compare safety methods: train methods × seeds in parallel, evaluate every run, tabulate and plot.

Each job trains one run of ``--algo`` (PPO, SAC or TD3) with :func:`train.run.train` (in its own
process: a spawn-started ``ProcessPoolExecutor`` by default, or Ray tasks with ``--backend ray``),
then evaluates it under the training disturbance and under ``worst_case`` (``--eval-disturbances``).
A finished run of the same name is reused (not retrained), an unfinished one resumed, so an interrupted comparison can
be restarted with the same command. Written into ``--out``: the run folders,
``summary.{csv,json,md}`` (per method: mean over seeds; per seed), ``return.png`` and
``violations.png``.

Ray (``pip install '.[ray]'``): ``--backend ray --ray-address auto`` joins a running cluster (every
node needs this package installed and ``--out`` on a shared filesystem); without an address a
local Ray instance is started. Each job asks Ray for one CPU.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import sys
import time
import traceback
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any

import numpy as np

from safe_joints import ParameterError

from .algos import ALGOS
from .cli import (
    add_algo_kwargs,
    add_env,
    add_env_settings,
    add_episodes,
    add_methods,
    add_out,
    add_residual,
    add_timesteps,
    add_wbar_fraction,
    add_wrapper,
    algo_kwargs,
    env_kwargs,
    parser,
    residual_kwargs,
)
from .config import METHODS, TrainConfig, load_config, parse_assignments
from .evaluate import _cell, format_table
from .throughput import steady_steps_per_s

__all__ = ["aggregate", "build_parser", "main", "run_grid", "run_job"]

EXAMPLES = """examples:
  python -m train.compare --env SafeJoints/ArmReach-v0 --methods none,naive,viability,robust --seeds 0,1,2 \\
      --timesteps 300000 --disturbance uniform --wbar-fraction 0.33 --jobs 2 --out runs/compare_armreach
  python -m train.compare --algo sac --methods none,robust --seeds 0,1,2 --timesteps 100000 --jobs 1 \\
      --out runs/compare_armreach_sac
  python -m train.compare --out runs/compare_armreach --skip-train      # re-evaluate and re-plot
  python -m train.compare --backend ray --ray-address auto --seeds 0,1,2,3,4 --out /shared/compare
"""


def run_job(cfg_dict: dict[str, Any], eval_disturbances: list[str], eval_episodes: int, skip_train: bool,
            overwrite: bool = False) -> dict[str, Any]:
    """Train (unless ``skip_train``, or already done) and evaluate one run; a JSON-ready result."""
    from .evaluate import evaluate
    from .run import train

    cfg = TrainConfig.from_dict(cfg_dict)
    run_dir = cfg.run_dir
    started = time.perf_counter()
    if not skip_train:
        exists = (run_dir / "config.json").is_file() and not overwrite
        done = exists and (run_dir / "safety.json").is_file() and (run_dir / "model.zip").is_file() and \
            json.loads((run_dir / "safety.json").read_text()).get("num_timesteps", 0) >= cfg.timesteps
        if not done:
            resumed = TrainConfig.from_run(run_dir).replace(timesteps=cfg.timesteps) if exists else cfg
            train(resumed, resume=exists, overwrite=overwrite)
    safety_path = run_dir / "safety.json"
    if not safety_path.is_file():
        raise ParameterError(f"run must be trained before --skip-train can evaluate it. Got: no {safety_path}")
    stored = TrainConfig.from_run(run_dir)
    evals = {d: evaluate(run_dir, episodes=eval_episodes, disturbance=d, verbose=False) for d in eval_disturbances}
    return {"run_dir": str(run_dir), "algo": stored.algo, "method": stored.method, "seed": stored.seed,
            "safety": json.loads(safety_path.read_text()), "evals": evals, "seconds": time.perf_counter() - started}


def _run_pool(payloads: list[tuple], jobs: int) -> list[dict[str, Any]]:
    results = []
    with ProcessPoolExecutor(max_workers=jobs, mp_context=multiprocessing.get_context("spawn")) as pool:
        futures = {pool.submit(run_job, *p): p[0] for p in payloads}
        for future in as_completed(futures):
            results.append(_collect(futures[future], future.result, len(results) + 1, len(payloads)))
    return results


def _run_ray(payloads: list[tuple], address: str | None) -> list[dict[str, Any]]:
    try:
        import ray
    except ImportError as exc:
        raise ParameterError("--backend ray must have Ray installed: pip install 'safe-joints[ray]'. "
                             f"Got: {exc}") from exc
    # workers import this repository's packages from its root (also where it is not installed)
    root = str(Path(__file__).resolve().parents[1])
    path = os.pathsep.join(p for p in (root, os.environ.get("PYTHONPATH", "")) if p)
    ray.init(address=address, ignore_reinit_error=True, runtime_env={"env_vars": {"PYTHONPATH": path}})
    remote = ray.remote(num_cpus=1)(run_job)
    refs = {remote.remote(*p): p[0] for p in payloads}
    pending, results = list(refs), []
    while pending:
        ready, pending = ray.wait(pending, num_returns=1)
        results.append(_collect(refs[ready[0]], lambda r=ready[0]: ray.get(r), len(results) + 1, len(payloads)))
    return results


def _collect(cfg_dict: dict[str, Any], get, done: int, total: int) -> dict[str, Any]:
    name = TrainConfig.from_dict(cfg_dict).name
    try:
        result = get()
    except Exception as exc:  # report every failed job, keep the others
        print(f"[{done}/{total}] FAILED {name}: {exc}", file=sys.stderr)
        return {"run_dir": name, "method": cfg_dict["method"], "seed": cfg_dict["seed"], "error": repr(exc),
                "traceback": traceback.format_exc()}
    s = result["safety"]
    print(f"[{done}/{total}] {name}: {s['env_steps']} steps, {s['cumulative_violations']} training violations, "
          f"{s['env_steps_per_s']:.0f} steps/s ({result['seconds']:.0f} s)", flush=True)
    return result


def run_grid(configs: list[TrainConfig], *, eval_disturbances: list[str], eval_episodes: int, jobs: int = 2,
             backend: str = "process", ray_address: str | None = None, skip_train: bool = False,
             overwrite: bool = False) -> list[dict[str, Any]]:
    """Run every config as a job; results in completion order (failed jobs carry ``error``)."""
    payloads = [(cfg.to_dict(), eval_disturbances, eval_episodes, skip_train, overwrite) for cfg in configs]
    if backend == "ray":  # workers have their own working directory: absolute run folders
        for payload in payloads:
            payload[0]["out"] = str(Path(payload[0]["out"]).resolve())
        return _run_ray(payloads, ray_address)
    return _run_pool(payloads, jobs)


def _row(result: dict[str, Any], disturbances: list[str]) -> dict[str, Any]:
    s = result["safety"]
    row = {"algo": result.get("algo", "ppo"), "method": result["method"], "seed": result["seed"],
           "final_return": s.get("final_return"),
           "train_violations": s["cumulative_violations"], "train_cost_rate": s["cost_rate"],
           "train_episodes_with_violation": s["episodes_with_violation"], "env_steps": s["env_steps"],
           "steps_per_s": s["env_steps_per_s"], "steady_steps_per_s": steady_steps_per_s(result["run_dir"])}
    for d in disturbances:
        e = result["evals"][d]
        row[f"eval_return_{d}"] = e["return_mean"]
        row[f"eval_failure_rate_{d}"] = e["failure_rate"]
        row[f"eval_step_violation_rate_{d}"] = e["step_violation_rate"]
    return row


def aggregate(results: list[dict[str, Any]], disturbances: list[str]) -> tuple[list[dict], list[dict]]:
    """``(per-method rows, per-seed rows)``; per method: the mean over seeds (``*_std``: spread)."""
    per_seed = sorted((_row(r, disturbances) for r in results if "error" not in r),
                      key=lambda r: (_order(r["method"]), r["seed"]))
    per_method = []
    for method in sorted({r["method"] for r in per_seed}, key=_order):
        rows = [r for r in per_seed if r["method"] == method]
        agg: dict[str, Any] = {"algo": "+".join(sorted({r["algo"] for r in rows})), "method": method,
                               "seeds": len(rows)}
        for key in rows[0]:
            if key in ("algo", "method", "seed"):
                continue
            values = np.array([np.nan if r[key] is None else r[key] for r in rows], dtype=float)
            agg[key] = float(np.nanmean(values)) if np.isfinite(values).any() else None
            if key in ("final_return", "train_violations"):
                agg[f"{key}_std"] = float(np.nanstd(values)) if np.isfinite(values).any() else None
        per_method.append(agg)
    base = next((r["steps_per_s"] for r in per_method if r["method"] == "none"), None)
    for r in per_method:
        r["throughput_vs_none"] = r["steps_per_s"] / base if base else None
    return per_method, per_seed


def _order(method: str) -> int:
    return METHODS.index(method) if method in METHODS else len(METHODS)


def _table(rows: list[dict[str, Any]], disturbances: list[str], per_seed: bool, markdown: bool = False) -> str:
    def pm(r, key):
        std = r.get(f"{key}_std")
        if per_seed or std is None or r[key] is None or r["seeds"] < 2:
            return r[key]
        return f"{_cell(r[key])} ± {_cell(std)}"

    headers = ["algo", "method", "seed" if per_seed else "seeds", "final return", "train violations", "train cost rate"]
    headers += [f"eval fail rate ({d})" for d in disturbances] + [f"eval return ({d})" for d in disturbances]
    headers += ["env steps/s", "steady env steps/s"] + ([] if per_seed else ["vs none"])
    table = []
    for r in rows:
        line = [r["algo"], r["method"], r["seed"] if per_seed else r["seeds"], pm(r, "final_return"),
                pm(r, "train_violations"), r["train_cost_rate"]]
        line += [r[f"eval_failure_rate_{d}"] for d in disturbances] + [r[f"eval_return_{d}"] for d in disturbances]
        ratio = r.get("throughput_vs_none")
        steady = r["steady_steps_per_s"]
        line += [round(r["steps_per_s"]), None if steady is None else round(steady)]
        line += [] if per_seed else [f"{ratio:.2f}x" if ratio else "-"]
        table.append(["-" if v is None else v for v in line])
    return format_table(headers, table, markdown=markdown)


def write_report(out: Path, results: list[dict[str, Any]], disturbances: list[str], settings: dict[str, Any]) -> str:
    """Write ``summary.{json,csv,md}`` and the figures; returns the printable tables."""
    import csv

    from .plots import plot_comparison

    per_method, per_seed = aggregate(results, disturbances)
    out.mkdir(parents=True, exist_ok=True)
    failed = [{"run_dir": r["run_dir"], "error": r["error"]} for r in results if "error" in r]
    (out / "summary.json").write_text(json.dumps({"settings": settings, "per_method": per_method,
                                                  "per_seed": per_seed, "failed": failed}, indent=2) + "\n")
    for name, rows in (("summary.csv", per_method), ("summary_per_seed.csv", per_seed)):
        if rows:
            with open(out / name, "w", newline="") as f:
                writer = csv.DictWriter(f, fieldnames=list(rows[0]))
                writer.writeheader()
                writer.writerows(rows)
    text = (f"Per method (mean over seeds; final return = mean of the last {settings['algo']}.stats_window_size "
            f"(default 100) training episodes; eval fail rate = fraction of evaluation episodes with a "
            f"violation; env steps/s = over the whole training; steady = after each training segment's first "
            f"logged row, i.e. without start-up and numba compilation; vs none: env steps/s ratio)\n"
            f"{_table(per_method, disturbances, False)}\n\n"
            f"Per seed\n{_table(per_seed, disturbances, True)}")
    listed = "\n".join(f"- {k}: {v}" for k, v in settings.items())
    md = (f"# {settings['env']}, {settings['algo']}: {', '.join(settings['methods'])}\n\n{listed}\n\n"
          f"## Per method\n\n{_table(per_method, disturbances, False, True)}\n\n"
          f"## Per seed\n\n{_table(per_seed, disturbances, True, True)}\n")
    (out / "summary.md").write_text(md)
    runs = [Path(r["run_dir"]) for r in results if "error" not in r]
    figures = plot_comparison(runs, out, title=settings["env"]) if runs else []
    files = [out / "summary.json", out / "summary.csv", out / "summary_per_seed.csv", out / "summary.md", *figures]
    return text + "\n\n" + "\n".join(f"wrote {p}" for p in files if p.is_file())


def build_parser() -> argparse.ArgumentParser:
    p = parser("compare", __doc__, EXAMPLES)
    p.add_argument("--algo", default="ppo", help=f"{' | '.join(ALGOS)} (default: %(default)s)")
    add_env(p)
    add_env_settings(p)
    add_methods(p, "none,naive,viability,robust")
    p.add_argument("--seeds", default="0,1,2", help="comma-separated seeds (default: %(default)s)")
    add_timesteps(p, "training env steps per run (default: from the env's YAML config)")
    p.add_argument("--disturbance", default="uniform", help="training disturbance (default: %(default)s)")
    add_wbar_fraction(p, "disturbance bound, fraction of ddq_max (default: 0.33)", default=0.33)
    p.add_argument("--n-envs", type=int, help="envs per run (default: from the YAML config)")
    add_algo_kwargs(p)
    add_wrapper(p)
    add_residual(p)
    p.add_argument("--action", help="wrapper action mode of the safe methods: acceleration | native")
    p.add_argument("--eval-disturbances", help="comma-separated (default: the training one and worst_case)")
    add_episodes(p, "evaluation episodes per run and disturbance (default: %(default)s)", default=50)
    p.add_argument("--jobs", type=int, default=2, help="parallel processes (default: %(default)s)")
    p.add_argument("--backend", default="process", help="process (default) | ray")
    p.add_argument("--ray-address", help="Ray cluster address (e.g. auto); default: a local Ray instance")
    add_out(p, "runs/compare", "run folders, summary.json/.csv/.md, figures")
    p.add_argument("--skip-train", action="store_true", help="only evaluate, tabulate and plot existing runs")
    p.add_argument("--overwrite", action="store_true", help="retrain runs that already exist")
    return p


def _split(text: str, name: str, cast=str) -> list[Any]:
    try:
        items = [cast(x.strip()) for x in text.split(",") if x.strip()]
    except ValueError as exc:
        raise ParameterError(f"{name} must be a comma-separated list. Got: {text!r}") from exc
    if not items:
        raise ParameterError(f"{name} must list at least one value. Got: {text!r}")
    return items


def main(argv: list[str] | None = None) -> dict[str, Any]:
    args = build_parser().parse_args(argv)
    if args.backend not in ("process", "ray"):
        raise ParameterError(f"backend must be one of ['process', 'ray']. Got: {args.backend!r}")
    if args.jobs < 1:
        raise ParameterError(f"jobs must be an integer >= 1. Got: {args.jobs!r}")
    methods, seeds = _split(args.methods, "methods"), _split(args.seeds, "seeds", int)
    overrides = {"algo": args.algo, "wbar_fraction": args.wbar_fraction, "disturbance": args.disturbance,
                 "timesteps": args.timesteps, "n_envs": args.n_envs, "out": args.out, "action": args.action,
                 "wrapper": parse_assignments(args.wrapper, "--wrapper") or None, "env_kwargs": env_kwargs(args),
                 "residual": residual_kwargs(args),
                 **algo_kwargs(args)}
    configs = [load_config(args.env, {**overrides, "method": m, "seed": s}, config_file=args.config)
               for m in methods for s in seeds]
    disturbances = _split(args.eval_disturbances, "eval-disturbances") if args.eval_disturbances else \
        list(dict.fromkeys([args.disturbance, "worst_case"]))
    steps = "existing" if args.skip_train else f"{configs[0].timesteps} steps each,"
    workers = f"{args.jobs} parallel jobs" if args.backend == "process" else "Ray tasks"
    print(f"{'evaluating' if args.skip_train else 'training'} {len(configs)} {args.algo} runs ({', '.join(methods)} "
          f"× seeds "
          f"{seeds}) of {args.env}, {steps} {workers} -> {args.out}", flush=True)
    results = run_grid(configs, eval_disturbances=disturbances, eval_episodes=args.episodes, jobs=args.jobs,
                       backend=args.backend, ray_address=args.ray_address, skip_train=args.skip_train,
                       overwrite=args.overwrite)
    trained = sorted({r["safety"]["env_steps"] for r in results if "error" not in r})
    settings = {"env": args.env, "algo": args.algo, "methods": methods, "seeds": seeds, "env_steps": trained,
                "disturbance": args.disturbance, "wbar_fraction": args.wbar_fraction,
                "eval_disturbances": disturbances,
                "eval_episodes": args.episodes, "backend": args.backend}
    print(write_report(Path(args.out), results, disturbances, settings))
    failed = [r for r in results if "error" in r]
    if failed:
        print(f"{len(failed)} job(s) failed:\n" + "\n".join(r["traceback"] for r in failed), file=sys.stderr)
    return {"results": results, "failed": len(failed)}


if __name__ == "__main__":
    from .cli import cli

    sys.exit(cli(main))
