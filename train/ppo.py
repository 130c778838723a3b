"""Train PPO (Stable-Baselines3) with or without the joint-limit safety wrapper.

Everything goes to ``<out>/<run name>/``: ``config.json`` (all resolved settings), ``progress.csv``
and TensorBoard events (SB3's metrics and ``safety/*``), ``checkpoints/``, ``model.zip`` and
``safety.json`` (exact violation totals of the whole training).

``--wbar`` is the disturbance bound as a FRACTION of each joint's acceleration limit ``ddq_max``
(the paper's alpha): the applied disturbance and the robust wrapper's bound are both
``wbar * ddq_max`` rad/s².
"""

from __future__ import annotations

import argparse
import json
import re
import shutil
import sys
from pathlib import Path
from typing import Any

from safe_joints.errors import ParameterError, SafeJointsError

from .calibrate import wbar_from_calibration
from .config import TrainConfig, load_config, parse_assignments
from .make import EnvWrapper, make_vec, prepare

__all__ = ["build_parser", "config_from_args", "find_resume_point", "main", "train"]

EXAMPLES = """examples:
  python -m train.ppo --env SafeJoints/ArmReach-v0 --method robust --wbar 0.33 --disturbance uniform \\
      --timesteps 300000 --n-envs 4 --seed 0 --out runs/
  python -m train.ppo --env SafeJoints/ArmReach-v0 --method none --wbar 0.33 --disturbance uniform
  python -m train.ppo --env Pusher-v5 --method robust --action native --wbar 0.2
  python -m train.ppo --env SafeJoints/ArmReach-v0 --method robust --resume --timesteps 600000
  python -m train.ppo --resume runs/ArmReach-v0_robust_wbar0.33_uniform_s0
  python -m train.ppo --env SafeJoints/SingleJoint-v0 --ppo n_steps=64 --ppo batch_size=32 --n-envs 2
"""


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m train.ppo", description=__doc__, epilog=EXAMPLES,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--env", default="SafeJoints/ArmReach-v0", help="Gymnasium id (default: %(default)s)")
    p.add_argument("--method", help="none | naive | viability | robust (default: robust)")
    p.add_argument("--wbar", type=float,
                   help="disturbance bound as a fraction of each joint's ddq_max, in [0, 1) (default: 0.33)")
    p.add_argument("--wbar-from", metavar="JSON", help="the robust wrapper's absolute per-joint wbar: recommended_wbar "
                   "of a python -m train.calibrate result (the applied disturbance keeps --wbar)")
    p.add_argument("--disturbance", help="uniform | worst_case | adversarial | impulse | periodic | gaussian | "
                                         "constant | none (default: uniform)")
    p.add_argument("--disturbance-kwargs", metavar="YAML", type=_yaml_mapping,
                   help="extra disturbance parameters, e.g. '{probability: 0.1}'")
    p.add_argument("--action", help="wrapper action mode: acceleration | native (default: acceleration)")
    p.add_argument("--projection", help="wrapper projection: clip | scale (default: clip)")
    p.add_argument("--timesteps", type=int, help="total env steps (default: from the env's YAML config)")
    p.add_argument("--n-envs", type=int, help="parallel envs (default: 4)")
    p.add_argument("--vec", help="vectorised env: dummy | subproc (default: dummy)")
    p.add_argument("--seed", type=int, help="seed (default: 0)")
    p.add_argument("--out", help="folder of run folders (default: runs)")
    p.add_argument("--run-name", help="run folder name (default: <env>_<method>_wbar<w>_<disturbance>_s<seed>)")
    p.add_argument("--config", metavar="YAML", help="extra YAML settings file, applied after train/configs/")
    p.add_argument("--ppo", action="append", metavar="KEY=VALUE", help="PPO keyword argument (repeatable)")
    p.add_argument("--wrapper", action="append", metavar="KEY=VALUE",
                   help="SafeJointsWrapper keyword argument, e.g. dq_max=1.0 (repeatable)")
    p.add_argument("--env-kwargs", action="append", metavar="KEY=VALUE", help="gymnasium.make keyword argument")
    p.add_argument("--checkpoint-every", type=int, help="env steps between checkpoints (default: 50000)")
    p.add_argument("--torch-threads", type=int, help="torch threads (default: 1)")
    p.add_argument("--resume", nargs="?", const=True, default=False, metavar="RUN_DIR",
                   help="continue the run (given, or named by the other flags) from its last checkpoint")
    p.add_argument("--overwrite", action="store_true", help="delete an existing run of the same name first")
    p.add_argument("--no-progress", action="store_true", help="no progress bar (default: on in a terminal)")
    p.add_argument("--quiet", action="store_true", help="no SB3 table on stdout")
    return p


def _yaml_mapping(text: str) -> dict[str, Any]:
    import yaml

    value = yaml.safe_load(text)
    if not isinstance(value, dict):
        raise argparse.ArgumentTypeError(f"must be a YAML mapping. Got: {text!r}")
    return value


def config_from_args(args: argparse.Namespace) -> TrainConfig:
    overrides = {
        "method": args.method, "wbar": args.wbar, "disturbance": args.disturbance,
        "disturbance_kwargs": args.disturbance_kwargs, "action": args.action, "projection": args.projection,
        "timesteps": args.timesteps, "n_envs": args.n_envs, "vec": args.vec, "seed": args.seed, "out": args.out,
        "run_name": args.run_name, "checkpoint_every": args.checkpoint_every, "torch_threads": args.torch_threads,
        "ppo": parse_assignments(args.ppo, "--ppo") or None,
        "wrapper": parse_assignments(args.wrapper, "--wrapper") or None,
        "env_kwargs": parse_assignments(args.env_kwargs, "--env-kwargs") or None,
        "wrapper_wbar": wbar_from_calibration(args.wbar_from) if args.wbar_from else None,
    }
    return load_config(args.env, overrides, config_file=args.config)


def find_resume_point(run_dir: str | Path) -> tuple[Path, dict[str, Any]] | None:
    """``(model path, safety state)`` of the latest of ``model.zip`` and ``checkpoints/`` (None if none)."""
    run_dir = Path(run_dir)
    points: list[tuple[int, Path, Path]] = []
    final, final_safety = run_dir / "model.zip", run_dir / "safety.json"
    if final.is_file() and final_safety.is_file():
        points.append((int(json.loads(final_safety.read_text()).get("num_timesteps", 0)), final, final_safety))
    for path in (run_dir / "checkpoints").glob("rl_model_*_steps.zip"):
        match = re.fullmatch(r"rl_model_(\d+)_steps\.zip", path.name)
        safety = path.with_name(f"rl_model_safety_{match.group(1)}_steps.json") if match else None
        if safety is not None and safety.is_file():
            points.append((int(match.group(1)), path, safety))
    if not points:
        return None
    _, model, safety = max(points, key=lambda p: (p[0], p[1].name == "model.zip"))
    return model, json.loads(safety.read_text())


def train(cfg: TrainConfig | dict[str, Any], *, resume: bool = False, overwrite: bool = False,
          progress_bar: bool = False, stdout: bool = False, extra_wrapper: EnvWrapper | None = None) -> dict[str, Any]:
    """Train (or, with ``resume``, continue) one run; returns its ``safety.json`` summary plus ``run_dir``.

    ``extra_wrapper`` (programmatic use only, not saved) wraps every training env just inside SB3's
    ``Monitor``, e.g. to recount what the training saw.
    """
    import torch
    from stable_baselines3 import PPO

    from .callbacks import SafetyCallback, SafetyCheckpointCallback, make_logger

    if isinstance(cfg, dict):
        cfg = TrainConfig.from_dict(cfg)
    run_dir = cfg.run_dir
    point = None
    if resume:
        if not (run_dir / "config.json").is_file():
            raise ParameterError(
                f"--resume must name an existing run (a folder with config.json). Got: {str(run_dir)!r}")
        point = find_resume_point(run_dir)
        done = int(point[1].get("num_timesteps", 0)) if point else 0
        if done >= cfg.timesteps:
            if stdout:
                print(f"{run_dir} already has {done} >= {cfg.timesteps} timesteps; nothing to do")
            return {**point[1], "run_dir": str(run_dir), "method": cfg.method, "seed": cfg.seed}
    elif (run_dir / "config.json").is_file():
        if not overwrite:
            raise ParameterError(f"the run folder must be new (use --resume to continue or --overwrite to restart). "
                                 f"Got: existing run {str(run_dir)!r}")
        shutil.rmtree(run_dir)
    cfg = prepare(cfg)
    cfg.save(run_dir)
    torch.set_num_threads(cfg.torch_threads)
    vec = make_vec(cfg, extra_wrapper=extra_wrapper)
    state = None
    if point is not None:
        model = PPO.load(point[0], env=vec, device="cpu")
        state = point[1]
        model.set_random_seed(cfg.seed + model.num_timesteps)
    else:
        model = PPO(cfg.policy, vec, seed=cfg.seed, device="cpu", verbose=0, **cfg.ppo)
    logger = make_logger(run_dir, stdout=stdout, resume_at=model.num_timesteps if point else None)
    model.set_logger(logger)
    safety = SafetyCallback(run_dir / "safety.json", state=state, joint_names=cfg.limits["joints"])
    checkpoints = SafetyCheckpointCallback(max(cfg.checkpoint_every // cfg.n_envs, 1), run_dir / "checkpoints", safety)
    try:
        model.learn(cfg.timesteps - model.num_timesteps, callback=[safety, checkpoints], log_interval=1,
                    progress_bar=progress_bar, reset_num_timesteps=point is None)
        model.save(run_dir / "model.zip")
    finally:
        vec.close()
        logger.close()
    summary = safety.write(run_dir / "safety.json")
    return {**summary, "run_dir": str(run_dir), "method": cfg.method, "seed": cfg.seed}


def main(argv: list[str] | None = None) -> dict[str, Any]:
    args = build_parser().parse_args(argv)
    if args.resume:
        run_dir = Path(args.resume) if isinstance(args.resume, str) else config_from_args(args).run_dir
        if not (run_dir / "config.json").is_file():
            raise ParameterError(f"--resume must name an existing run (a folder with config.json). "
                                 f"Got: {str(run_dir)!r}")
        cfg = TrainConfig.from_run(run_dir).replace(out=str(run_dir.parent), run_name=run_dir.name)
    else:
        cfg = config_from_args(args)
    if args.resume and args.timesteps is not None:
        cfg = cfg.replace(timesteps=args.timesteps)
    progress = sys.stdout.isatty() and not args.no_progress
    print(f"{'resuming' if args.resume else 'training'} {cfg.env_id} method={cfg.method} wbar={cfg.wbar:g}*ddq_max "
          f"disturbance={cfg.disturbance} "
          f"seed={cfg.seed} -> {cfg.run_dir}")
    summary = train(cfg, resume=bool(args.resume), overwrite=args.overwrite, progress_bar=progress,
                    stdout=not args.quiet)
    print(f"done: {summary['env_steps']} env steps, {summary['cumulative_violations']} violations "
          f"(cost rate {summary['cost_rate']:.4f}), {summary['env_steps_per_s']:.0f} env steps/s; "
          f"files in {summary['run_dir']}")
    return summary


def cli(entry, argv: list[str] | None = None) -> int:
    """Exit status of ``entry(argv)``: 2 (and a one-line message) for a :class:`SafeJointsError`, 1 when it
    returns a dict with a non-zero ``failed``, else 0."""
    try:
        result = entry(argv)
    except SafeJointsError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 1 if isinstance(result, dict) and result.get("failed") else 0


if __name__ == "__main__":
    sys.exit(cli(main))
