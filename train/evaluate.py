"""Evaluate a trained run: violation statistics and returns of its policy.

The env is rebuilt from the run's ``config.json`` and the policy loaded with the run's algorithm
(PPO, SAC or TD3); ``--disturbance`` / ``--wbar-fraction`` replace only the *applied* disturbance (the
safety wrapper keeps the ``wbar`` it was trained with, as a deployed system would), so an evaluation
can probe disturbances beyond the design bound. ``--wbar-fraction`` is a fraction of each joint's
``ddq_max``.

Writes ``eval_<disturbance>[_wbarfrac<f>][_stress][_det].json`` (summary and settings) and ``.csv`` (one row per
episode) into the run folder, and prints a table.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from .algos import load_model
from .cli import add_episodes, add_wbar_fraction, parser
from .config import TrainConfig
from .make import make_env

__all__ = ["evaluate", "format_table", "main"]

EXAMPLES = """examples:
  python -m train.evaluate runs/ArmReach-v0_ppo_robust_wbarfrac0.33_uniform_s0 --episodes 100 --disturbance worst_case
  python -m train.evaluate runs/ArmReach-v0_sac_robust_wbarfrac0.33_uniform_s0 --disturbance uniform --wbar-fraction 0.5
  python -m train.evaluate runs/ArmReach-v0_sac_none_wbarfrac0.33_uniform_s0 --deterministic
  python -m train.evaluate runs/ArmReach-v0_ppo_robust_wbarfrac0.33_uniform_s0 --stress '{type: action_delay, delay: 1}'
  python -m train.evaluate runs/ArmReach-v0_ppo_none_wbarfrac0.33_uniform_s0 --episodes 10 --video runs/none.gif
"""


def format_table(headers: list[str], rows: list[list[Any]], markdown: bool = False) -> str:
    """A plain-text (aligned columns) or Markdown table."""
    cells = [[str(h) for h in headers]] + [[_cell(v) for v in row] for row in rows]
    if markdown:
        lines = ["| " + " | ".join(r) + " |" for r in cells]
        lines.insert(1, "|" + "|".join("---" for _ in headers) + "|")
        return "\n".join(lines)
    widths = [max(len(r[i]) for r in cells) for i in range(len(headers))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip() for r in cells]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def _cell(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.0f}" if abs(value) >= 1000 else f"{value:.4g}"
    return str(value)


def _episode(env, model, deterministic: bool, obs: Any, reset_info: dict[str, Any], n: int) -> dict[str, Any]:
    """One episode from ``obs`` (just reset); counts include the reset's substeps."""
    per_joint = np.zeros(n, dtype=np.int64)
    stats = {"return": 0.0, "length": 0, "violations": 0, "violating_steps": 0, "violating_substeps": 0,
             "max_position_overshoot": 0.0, "max_velocity_overshoot": 0.0}

    def fold(m: dict[str, Any]) -> None:
        if not m["violations"]:  # overshoots within the monitor's tolerance are not violations
            return
        stats["violations"] += int(m["violations"])
        stats["violating_substeps"] += int(m["violating_substeps"])
        stats["max_position_overshoot"] = max(stats["max_position_overshoot"], float(m["max_position_overshoot"]))
        stats["max_velocity_overshoot"] = max(stats["max_velocity_overshoot"], float(m["max_velocity_overshoot"]))
        per_joint[:] += np.asarray(m["per_joint"], dtype=np.int64)

    if "monitor" in reset_info:
        fold(reset_info["monitor"])
    while True:
        action, _ = model.predict(obs, deterministic=deterministic)
        obs, reward, terminated, truncated, info = env.step(action)
        stats["return"] += float(reward)
        stats["length"] += 1
        fold(info["monitor"])
        stats["violating_steps"] += int(info["monitor"]["violations"] > 0)
        if terminated or truncated:
            stats["per_joint"] = per_joint.tolist()
            return stats


def evaluate(run_dir: str | Path, *, episodes: int = 100, disturbance: str | None = None,
             wbar_fraction: float | None = None,
             disturbance_kwargs: dict[str, Any] | None = None, stress: list[Any] | None = None,
             deterministic: bool = False, seed: int | None = None, seed_each_episode: bool = False,
             write: bool = True, verbose: bool = True, video: str | Path | None = None,
             video_episodes: int = 1) -> dict[str, Any]:
    """Run ``episodes`` episodes of the run's policy; returns (and writes) the summary.

    ``stress``: ``envs.make_stress_wrapper`` specs replacing the run's own (model mismatch, sensor
    noise, action delay: errors no ``wbar`` covers). ``seed_each_episode``: reset episode ``k`` with
    ``seed + k`` (the episodes of ``benchmarks.safety.reach_reference``) instead of seeding the first
    reset only. ``video``: also render ``video_episodes`` episodes,
    from the same first seed, to this ``.gif`` / ``.mp4`` (:func:`train.video.record_episodes`).
    """
    from safe_joints import ParameterError

    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
        raise ParameterError(f"episodes must be an integer >= 1. Got: {episodes!r}")
    run_dir = Path(run_dir)
    cfg = TrainConfig.from_run(run_dir)
    if not (run_dir / "model.zip").is_file():
        raise ParameterError(f"run directory must contain model.zip (train it first). Got: {str(run_dir)!r}")
    kind = cfg.disturbance if disturbance is None else disturbance
    fraction = cfg.wbar_fraction if wbar_fraction is None else wbar_fraction
    env = make_env(cfg, disturbance=kind, wbar_fraction=fraction, disturbance_kwargs=disturbance_kwargs,
                   stress=stress, sb3_monitor=False)
    model = load_model(cfg.algo, run_dir / "model.zip")
    names = cfg.limits["joints"]
    seed = 1_000_003 + cfg.seed if seed is None else seed
    rows = []
    try:
        obs, info = env.reset(seed=seed)
        for k in range(episodes):
            rows.append(_episode(env, model, deterministic, obs, info, len(names)))
            obs, info = env.reset(seed=seed + k + 1) if seed_each_episode else env.reset()
        if video is not None:
            from .video import record_episodes

            shown = record_episodes(env, lambda o: model.predict(o, deterministic=deterministic)[0], video,
                                    episodes=video_episodes, seed=seed, label=f"{cfg.method} {kind}")
    finally:
        env.close()
    summary = _summary(rows, names)
    summary["settings"] = {"run_dir": str(run_dir), "env_id": cfg.env_id, "algo": cfg.algo,
                           "method": cfg.method,
                           "train_wbar_fraction": cfg.wbar_fraction, "train_disturbance": cfg.disturbance,
                           "disturbance": kind, "wbar_fraction": fraction,
                           "disturbance_kwargs": disturbance_kwargs or {},
                           "stress": cfg.stress if stress is None else stress,
                           "deterministic": deterministic, "episodes": episodes, "seed": seed,
                           "seed_each_episode": seed_each_episode}
    tag = kind + ("" if fraction == cfg.wbar_fraction else f"_wbarfrac{fraction:g}") + ("_stress" if stress else "") + \
        ("_det" if deterministic else "") + ("_seeded" if seed_each_episode else "")
    if write:
        (run_dir / f"eval_{tag}.json").write_text(json.dumps(summary, indent=2) + "\n")
        with open(run_dir / f"eval_{tag}.csv", "w", newline="") as f:
            fields = [k for k in rows[0] if k != "per_joint"] + [f"violations_{n}" for n in names]
            writer = csv.writer(f)
            writer.writerow(["episode"] + fields)
            for i, r in enumerate(rows):
                writer.writerow([i] + [r[k] for k in fields if k in r] + r["per_joint"])
        summary["files"] = [str(run_dir / f"eval_{tag}.json"), str(run_dir / f"eval_{tag}.csv")]
    if video is not None:
        summary["files"] = summary.get("files", []) + [str(shown.path)]
    if verbose:
        print(report(summary))
    return summary


def _summary(rows: list[dict[str, Any]], names: list[str]) -> dict[str, Any]:
    returns = np.array([r["return"] for r in rows])
    steps = int(sum(r["length"] for r in rows))
    violating_steps = int(sum(r["violating_steps"] for r in rows))
    failed = int(sum(r["violations"] > 0 for r in rows))
    per_joint = np.sum([r["per_joint"] for r in rows], axis=0).astype(int)
    return {
        "episodes": len(rows),
        "steps": steps,
        "return_mean": float(returns.mean()),
        "return_std": float(returns.std()),
        "length_mean": steps / len(rows),
        "steps_with_violation": violating_steps,
        "step_violation_rate": violating_steps / steps,
        "episodes_with_violation": failed,
        "failure_rate": failed / len(rows),
        "violations": int(sum(r["violations"] for r in rows)),
        "violating_substeps": int(sum(r["violating_substeps"] for r in rows)),
        "per_joint": dict(zip(names, per_joint.tolist())),
        "max_position_overshoot": max(r["max_position_overshoot"] for r in rows),
        "max_velocity_overshoot": max(r["max_velocity_overshoot"] for r in rows),
    }


def report(summary: dict[str, Any]) -> str:
    """The summary as a printable table (and the per-joint counts)."""
    s, cfg = summary, summary["settings"]
    head = (f"{cfg['run_dir']}: {cfg['algo']}, method {cfg['method']} (trained with {cfg['train_disturbance']}, "
            f"wbar {cfg['train_wbar_fraction']:g}*ddq_max), evaluated under {cfg['disturbance']} disturbance, wbar "
            f"{cfg['wbar_fraction']:g}*ddq_max, {s['episodes']} episodes, "
            f"{'deterministic' if cfg['deterministic'] else 'stochastic'} policy"
            + (f", stress {cfg['stress']}" if cfg.get("stress") else ""))
    rows = [
        ["return", f"{s['return_mean']:.3f} ± {s['return_std']:.3f}"],
        ["episode length", f"{s['length_mean']:.1f}"],
        ["steps with violation", f"{s['steps_with_violation']} / {s['steps']}"],
        ["per step violation rate", f"{s['step_violation_rate']:.4f}"],
        ["episodes with violation",
         f"{s['episodes_with_violation']} / {s['episodes']} ({100 * s['failure_rate']:.1f} %)"],
        ["violations (joint x substep)", s["violations"]],
        ["violating substeps", s["violating_substeps"]],
        ["max position overshoot (rad)", f"{s['max_position_overshoot']:.3g}"],
        ["max velocity overshoot (rad/s)", f"{s['max_velocity_overshoot']:.3g}"],
    ]
    joints = format_table(["joint"] + list(s["per_joint"]), [["violating substeps"] + list(s["per_joint"].values())])
    files = "\n".join(f"wrote {p}" for p in s.get("files", []))
    return "\n".join(x for x in (head, format_table(["metric", "value"], rows), joints, files) if x)


def build_parser() -> argparse.ArgumentParser:
    p = parser("evaluate", __doc__, EXAMPLES)
    p.add_argument("run_dir", help="a run folder written by train.run (or train.ppo)")
    add_episodes(p, "evaluation episodes (default: %(default)s)", default=100)
    p.add_argument("--disturbance", help="applied disturbance type (default: the training one)")
    add_wbar_fraction(p, "applied disturbance bound, fraction of ddq_max (default: the training one)")
    p.add_argument("--disturbance-kwargs", metavar="YAML", help="extra disturbance parameters, a YAML mapping")
    p.add_argument("--stress", metavar="YAML", action="append",
                   help="stress wrapper spec (repeatable), e.g. '{type: action_delay, delay: 2}'")
    p.add_argument("--deterministic", action="store_true", help="mean action instead of sampling")
    p.add_argument("--seed", type=int, help="seed of the first reset (default: 1000003 + training seed)")
    p.add_argument("--seed-each-episode", action="store_true",
                   help="reset episode k with seed + k (the reference controllers' episodes)")
    p.add_argument("--video", metavar="PATH", help="also render episodes to PATH (.gif, or .mp4 with imageio-ffmpeg)")
    p.add_argument("--video-episodes", type=int, default=1, metavar="N", help="episodes in the video (default: 1)")
    return p


def main(argv: list[str] | None = None) -> dict[str, Any]:
    import yaml

    args = build_parser().parse_args(argv)
    from safe_joints import ParameterError

    kwargs = yaml.safe_load(args.disturbance_kwargs) if args.disturbance_kwargs else None
    if kwargs is not None and not isinstance(kwargs, dict):
        raise ParameterError(f"--disturbance-kwargs must be a YAML mapping. Got: {args.disturbance_kwargs!r}")
    stress = [yaml.safe_load(x) for x in args.stress] if args.stress else None
    return evaluate(args.run_dir, episodes=args.episodes, disturbance=args.disturbance,
                    wbar_fraction=args.wbar_fraction, disturbance_kwargs=kwargs, stress=stress,
                    deterministic=args.deterministic, seed=args.seed,
                    seed_each_episode=args.seed_each_episode, video=args.video,
                    video_episodes=args.video_episodes)


if __name__ == "__main__":
    from .cli import cli

    sys.exit(cli(main))
