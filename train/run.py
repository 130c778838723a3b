"""Train an RL agent (Stable-Baselines3 PPO, SAC or TD3) with or without the joint-limit safety wrapper.

Everything goes to ``<out>/<run name>/``: ``config.json`` (all resolved settings), ``progress.csv``
and TensorBoard events (SB3's metrics and ``safety/*``), ``checkpoints/``, ``model.zip``,
``replay_buffer.pkl`` (off-policy algorithms) and ``safety.json`` (exact violation totals of the
whole training, counted at every physics substep of every env step, exploration included).

``--wbar-fraction`` is the disturbance bound as a FRACTION of each joint's acceleration limit
``ddq_max`` (the paper's alpha): the applied disturbance and the robust wrapper's bound are both
``wbar = wbar_fraction * ddq_max`` rad/s².
"""

from __future__ import annotations

import argparse
import json
import re
import shutil
import sys
from pathlib import Path
from typing import Any, NamedTuple

from safe_joints import ParameterError

from .algos import ALGOS, get_algo, load_model, new_model
from .calibrate import wbar_from_calibration
from .cli import (
    add_algo_kwargs,
    add_env,
    add_env_settings,
    add_method,
    add_out,
    add_residual,
    add_timesteps,
    add_wbar_fraction,
    add_wrapper,
    algo_kwargs,
    cli,
    env_kwargs,
    parser,
    residual_kwargs,
    yaml_mapping,
)
from .config import TrainConfig, load_config, parse_assignments
from .make import EnvWrapper, make_vec, prepare

__all__ = ["ResumePoint", "build_parser", "cli", "config_from_args", "find_resume_point", "main", "train"]

EXAMPLES = """examples:
  python -m train.run --algo sac --env SafeJoints/ArmReach-v0 --method robust --wbar-fraction 0.33 \\
      --disturbance uniform --timesteps 100000 --seed 0 --out runs/
  python -m train.run --algo td3 --env SafeJoints/ArmReach-v0 --method none --td3 learning_starts=5000
  python -m train.run --algo ppo --env Pusher-v5 --method robust --action native --wbar-fraction 0.2
  python -m train.run --algo sac --env SafeJoints/ArmReach-v0 --method robust --resume --timesteps 200000
  python -m train.run --resume runs/ArmReach-v0_sac_robust_wbarfrac0.33_uniform_s0
  python -m train.run --env SafeJoints/SingleJoint-v0 --ppo n_steps=64 --ppo batch_size=32 --n-envs 2
"""
_REPLAY_BUFFER = "replay_buffer.pkl"


def build_parser(algo: str | None = None) -> argparse.ArgumentParser:
    """The training CLI; with ``algo`` fixed (``python -m train.ppo``) there is no ``--algo`` flag."""
    p = parser("train" if algo is None else f"train --algo {algo}", __doc__, EXAMPLES)
    if algo is None:
        p.add_argument("--algo", help=f"{' | '.join(ALGOS)} (default: ppo)")
    add_env(p)
    add_method(p, "none | naive | viability | robust (default: robust)")
    add_wbar_fraction(p, "disturbance bound as a fraction of each joint's ddq_max, in [0, 1) (default: 0.33)")
    p.add_argument("--wbar-from", metavar="PATH", help="the robust wrapper's absolute per-joint wbar (rad/s^2): "
                   "recommended_wbar of a safe-joints calibrate result, its --out folder or its calibration.json "
                   "(the applied disturbance keeps --wbar-fraction)")
    p.add_argument("--disturbance", help="uniform | worst_case | adversarial | impulse | periodic | gaussian | "
                                         "constant | none (default: uniform)")
    p.add_argument("--disturbance-kwargs", metavar="YAML", type=yaml_mapping,
                   help="extra disturbance parameters, e.g. '{probability: 0.1}'")
    p.add_argument("--action", help="wrapper action mode: acceleration | native (default: acceleration)")
    p.add_argument("--projection", help="wrapper projection: clip | scale (default: clip)")
    add_timesteps(p, "total training env steps (default: from the env's YAML config)")
    p.add_argument("--n-envs", type=int, help="parallel envs (default: the algorithm section's n_envs)")
    p.add_argument("--vec", help="vectorised env: dummy | subproc (default: dummy)")
    p.add_argument("--seed", type=int, help="seed (default: 0)")
    add_out(p, None, "the run folder goes inside; default: runs")
    p.add_argument("--run-name", help="run folder name (default: "
                                      "<env>_<algo>_<method>_wbarfrac<f>_<disturbance>_s<seed>)")
    add_env_settings(p)
    add_algo_kwargs(p, None if algo is None else [algo])
    add_wrapper(p)
    add_residual(p)
    p.add_argument("--checkpoint-every", type=int, help="env steps between checkpoints (default: 50000)")
    p.add_argument("--torch-threads", type=int, help="torch threads (default: 1)")
    p.add_argument("--resume", nargs="?", const=True, default=False, metavar="RUN_DIR",
                   help="continue the run (given, or named by the other flags) from its last checkpoint")
    p.add_argument("--overwrite", action="store_true", help="delete an existing run of the same name first")
    p.add_argument("--no-progress", action="store_true", help="no progress bar (default: on in a terminal)")
    p.add_argument("--quiet", action="store_true", help="no SB3 table on stdout")
    return p


def config_from_args(args: argparse.Namespace, algo: str | None = None) -> TrainConfig:
    overrides = {
        "algo": algo or getattr(args, "algo", None),
        "method": args.method, "wbar_fraction": args.wbar_fraction, "disturbance": args.disturbance,
        "disturbance_kwargs": args.disturbance_kwargs, "action": args.action, "projection": args.projection,
        "timesteps": args.timesteps, "n_envs": args.n_envs, "vec": args.vec, "seed": args.seed, "out": args.out,
        "run_name": args.run_name, "checkpoint_every": args.checkpoint_every, "torch_threads": args.torch_threads,
        "wrapper": parse_assignments(args.wrapper, "--wrapper") or None,
        "residual": residual_kwargs(args),
        "env_kwargs": env_kwargs(args),
        "wbar": wbar_from_calibration(args.wbar_from) if getattr(args, "wbar_from", None) else None,
        **algo_kwargs(args),
    }
    return load_config(args.env, overrides, config_file=args.config)


class ResumePoint(NamedTuple):
    """Where a run continues: ``steps`` done, the ``model`` file, the ``safety`` totals saved with it and
    (off-policy) its ``replay_buffer`` file (None when there is none)."""

    steps: int
    model: Path
    safety: dict[str, Any]
    replay_buffer: Path | None


def find_resume_point(run_dir: str | Path) -> ResumePoint | None:
    """The latest of ``model.zip`` and ``checkpoints/`` (None if none)."""
    run_dir = Path(run_dir)
    points: list[tuple[int, Path, Path, Path]] = []
    final, final_safety = run_dir / "model.zip", run_dir / "safety.json"
    if final.is_file() and final_safety.is_file():
        steps = int(json.loads(final_safety.read_text()).get("num_timesteps", 0))
        points.append((steps, final, final_safety, run_dir / _REPLAY_BUFFER))
    for path in (run_dir / "checkpoints").glob("rl_model_*_steps.zip"):
        match = re.fullmatch(r"rl_model_(\d+)_steps\.zip", path.name)
        safety = path.with_name(f"rl_model_safety_{match.group(1)}_steps.json") if match else None
        if safety is not None and safety.is_file():
            buffer = path.with_name(f"rl_model_replay_buffer_{match.group(1)}_steps.pkl")
            points.append((int(match.group(1)), path, safety, buffer))
    if not points:
        return None
    steps, model, safety, buffer = max(points, key=lambda p: (p[0], p[1].name == "model.zip"))
    return ResumePoint(steps, model, json.loads(safety.read_text()), buffer if buffer.is_file() else None)


def _load(cfg: TrainConfig, point: ResumePoint, vec):
    if get_algo(cfg.algo).off_policy and point.replay_buffer is None:
        print(f"warning: no replay buffer beside {point.model}; {cfg.algo} resumes with an empty one",
              file=sys.stderr)
    model = load_model(cfg.algo, point.model, env=vec, replay_buffer=point.replay_buffer)
    model.set_random_seed(cfg.seed + model.num_timesteps)
    return model


def train(cfg: TrainConfig | dict[str, Any], *, resume: bool = False, overwrite: bool = False,
          progress_bar: bool = False, stdout: bool = False, extra_wrapper: EnvWrapper | None = None) -> dict[str, Any]:
    """Train (or, with ``resume``, continue) one run; returns its ``safety.json`` summary plus ``run_dir``.

    ``extra_wrapper`` (programmatic use only, not saved) wraps every training env just inside SB3's
    ``Monitor``, e.g. to recount what the training saw.
    """
    import torch

    from .callbacks import SafetyCallback, SafetyCheckpointCallback, make_logger

    if isinstance(cfg, dict):
        cfg = TrainConfig.from_dict(cfg)
    algo = get_algo(cfg.algo)
    run_dir = cfg.run_dir
    point = None
    if resume:
        if not (run_dir / "config.json").is_file():
            raise ParameterError(
                f"--resume must name an existing run (a folder with config.json). Got: {str(run_dir)!r}")
        point = find_resume_point(run_dir)
        done = int(point.safety.get("num_timesteps", 0)) if point else 0
        if done >= cfg.timesteps:
            if stdout:
                print(f"{run_dir} already has {done} >= {cfg.timesteps} timesteps; nothing to do")
            return {**point.safety, "run_dir": str(run_dir), "algo": cfg.algo, "method": cfg.method, "seed": cfg.seed}
    elif (run_dir / "config.json").is_file():
        if not overwrite:
            raise ParameterError(f"the run folder must be new (use --resume to continue or --overwrite to restart). "
                                 f"Got: existing run {str(run_dir)!r}")
        shutil.rmtree(run_dir)
    cfg = prepare(cfg)
    cfg.save(run_dir)
    torch.set_num_threads(cfg.torch_threads)
    vec = make_vec(cfg, extra_wrapper=extra_wrapper)
    if point is not None:
        model = _load(cfg, point, vec)
    else:
        model = new_model(cfg.algo, cfg.algo_kwargs, vec, policy=cfg.policy, seed=cfg.seed)
    logger = make_logger(run_dir, stdout=stdout, resume_at=model.num_timesteps if point else None)
    model.set_logger(logger)
    safety = SafetyCallback(run_dir / "safety.json", state=point.safety if point else None,
                            joint_names=cfg.limits["joints"])
    checkpoints = SafetyCheckpointCallback(max(cfg.checkpoint_every // cfg.n_envs, 1), run_dir / "checkpoints",
                                           safety, save_replay_buffer=algo.off_policy)
    try:
        model.learn(cfg.timesteps - model.num_timesteps, callback=[safety, checkpoints],
                    log_interval=algo.log_interval(cfg.n_envs), progress_bar=progress_bar,
                    reset_num_timesteps=point is None)
        model.save(run_dir / "model.zip")
        if algo.off_policy:
            model.save_replay_buffer(run_dir / _REPLAY_BUFFER)
            for old in (run_dir / "checkpoints").glob("rl_model_replay_buffer_*_steps.pkl"):
                old.unlink()  # model.zip is newer than every checkpoint: its buffer is the one to resume with
    finally:
        vec.close()
        logger.close()
    summary = safety.write(run_dir / "safety.json")
    return {**summary, "run_dir": str(run_dir), "algo": cfg.algo, "method": cfg.method, "seed": cfg.seed}


def main(argv: list[str] | None = None, *, algo: str | None = None) -> dict[str, Any]:
    """``python -m train.run``; ``algo`` fixes the algorithm (``python -m train.ppo``)."""
    args = build_parser(algo).parse_args(argv)
    if args.resume:
        run_dir = Path(args.resume) if isinstance(args.resume, str) else config_from_args(args, algo).run_dir
        if not (run_dir / "config.json").is_file():
            raise ParameterError(f"--resume must name an existing run (a folder with config.json). "
                                 f"Got: {str(run_dir)!r}")
        cfg = TrainConfig.from_run(run_dir).replace(out=str(run_dir.parent), run_name=run_dir.name)
        wanted = algo or args.algo
        if wanted is not None and wanted != cfg.algo:
            raise ParameterError(f"--resume must continue with the run's own algorithm {cfg.algo!r}. Got: {wanted!r}")
    else:
        cfg = config_from_args(args, algo)
    if args.resume and args.timesteps is not None:
        cfg = cfg.replace(timesteps=args.timesteps)
    progress = sys.stdout.isatty() and not args.no_progress
    print(f"{'resuming' if args.resume else 'training'} {cfg.algo} on {cfg.env_id} method={cfg.method} "
          f"wbar={cfg.wbar_fraction:g}*ddq_max disturbance={cfg.disturbance} n_envs={cfg.n_envs} "
          f"seed={cfg.seed} -> {cfg.run_dir}")
    summary = train(cfg, resume=bool(args.resume), overwrite=args.overwrite, progress_bar=progress,
                    stdout=not args.quiet)
    print(f"done: {summary['env_steps']} env steps, {summary['cumulative_violations']} violations "
          f"(cost rate {summary['cost_rate']:.4f}), {summary['env_steps_per_s']:.0f} env steps/s; "
          f"files in {summary['run_dir']}")
    return summary


if __name__ == "__main__":
    sys.exit(cli(main))
