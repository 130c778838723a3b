"""Measure the disturbance an env puts on the robust wrapper and recommend its ``wbar``.

The env is built as training builds it (``gymnasium.make`` with the env's YAML settings, an
optional bounded ``envs`` disturbance, then the stress wrappers), probed with uniform random
actions through ``safe_joints.SafeJointsWrapper(method="robust", wbar=0)`` by
:func:`safe_joints.calibrate_wbar`, and the result is printed as a table and written as
``<--out>/calibration.json`` (default ``runs/calibrate``; ``wbar`` in rad/s²). Train with it:
``safe-joints train ... --wbar-from runs/calibrate``.

``--stress`` takes ``envs.make_stress_wrapper`` specs as YAML (``'{type: model_mismatch,
mass_scale: 1.2}'``) or a shorthand: ``mismatch=X`` (true link masses and joint damping ×
``1 + X``), ``gear=X`` (gears × ``1 + X``), ``noise=SIGMA``, ``delay=K``. Observation noise and
action delay act on what the policy sees and sends, not on how the joints accelerate, so they
do not change the measured ``wbar``.

Exit status 1 with ``--strict`` when the recommendation exceeds what the limits admit.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import yaml

import envs
from safe_joints import ParameterError, SafeJointsError, WbarCalibration, calibrate_wbar

from .cli import add_env, add_out, add_steps, add_wbar_fraction, add_wrapper, cli, out_file, parser
from .config import load_config, parse_assignments
from .make import disturbance_spec, resolve_limits

__all__ = ["build_env", "main", "parse_stress", "wbar_from_calibration"]

EXAMPLES = """examples:
  safe-joints calibrate --env SafeJoints/ArmReach-v0 --stress mismatch=0.2 --steps 10000 --out runs/calibrate
  safe-joints calibrate --env Reacher-v5 --disturbance uniform --wbar-fraction 0.2 --out runs/calibrate_reacher
  safe-joints train --algo ppo --env SafeJoints/ArmReach-v0 --config mismatch.yaml --wbar-from runs/calibrate
    (mismatch.yaml: "stress: [{type: model_mismatch, mass_scale: 1.2, damping_scale: 1.2}]"; safe-joints train
    takes stress wrappers from a settings file)
"""
FILE = "calibration.json"

_SHORTHANDS = {
    "mismatch": lambda x: {"type": "model_mismatch", "mass_scale": 1.0 + x, "damping_scale": 1.0 + x},
    "gear": lambda x: {"type": "model_mismatch", "gear_scale": 1.0 + x},
    "noise": lambda x: {"type": "sensor_noise", "sigma": x},
    "delay": lambda x: {"type": "action_delay", "delay": int(x)},
}


def wbar_from_calibration(path: str | Path) -> dict[str, float]:
    """``{joint name: recommended_wbar}`` (rad/s²) of a calibration JSON file, or of the
    ``calibration.json`` inside a ``safe-joints calibrate --out`` folder.

    Raises :class:`ParameterError` for an unreadable or malformed file, or one whose
    recommendation is not admissible for the limits it was measured with.
    """
    file = Path(path) / FILE if Path(path).is_dir() else Path(path)
    cal = WbarCalibration.from_json(file)
    if not cal.all_admissible:
        raise ParameterError(f"--wbar-from must name an admissible calibration. Got: {path}: "
                             + "; ".join(cal.problems()))
    return {name: float(w) for name, w in zip(cal.joints, cal.recommended_wbar, strict=True)}


def parse_stress(item: str) -> dict[str, Any]:
    """A ``--stress`` value (shorthand ``NAME=X`` or a YAML mapping) as a stress-wrapper spec."""
    name, sep, value = item.partition("=")
    if sep and name.strip() in _SHORTHANDS and not item.lstrip().startswith("{"):
        try:
            return _SHORTHANDS[name.strip()](float(value))
        except ValueError as exc:
            raise ParameterError(f"--stress {name.strip()}= must be a number. Got: {item!r}") from exc
    try:
        spec = yaml.safe_load(item)
    except yaml.YAMLError:
        spec = None
    if not isinstance(spec, dict):
        raise ParameterError(f"--stress must be NAME=X ({sorted(_SHORTHANDS)}) or a YAML mapping. Got: {item!r}")
    return spec


def build_env(env_id: str, *, disturbance: str = "none", wbar_fraction: float = 0.0, stress: list[dict] | None = None,
              wrapper: dict[str, Any] | None = None, env_kwargs: dict[str, Any] | None = None):
    """``(env, wrapper kwargs)``: the env as training builds it, without the safety wrapper; the applied
    disturbance's bound is ``wbar_fraction * ddq_max`` (rad/s²)."""
    cfg = load_config(env_id, {"disturbance": disturbance, "wbar_fraction": wbar_fraction, "wrapper": wrapper or None,
                               "env_kwargs": env_kwargs or None})
    cfg = cfg.replace(limits=resolve_limits(cfg))
    env = gym.make(cfg.env_id, **cfg.env_kwargs)
    spec = disturbance_spec(cfg)
    if spec is not None:
        env = envs.DisturbanceWrapper(env, spec, joints=cfg.wrapper.get("joints"))
    for item in stress or []:
        env = envs.make_stress_wrapper(env, item)
    kwargs = dict(cfg.wrapper)
    kwargs["dq_max"] = np.asarray(cfg.limits["dq_max"])
    return env, kwargs


def build_parser() -> argparse.ArgumentParser:
    p = parser("calibrate", __doc__.split("\n")[0], EXAMPLES)
    add_env(p)
    p.add_argument("--stress", action="append", default=[], metavar="SPEC",
                   help="stress wrapper (repeatable): mismatch=X | gear=X | noise=SIGMA | delay=K | a YAML mapping")
    p.add_argument("--disturbance", default="none", help="envs disturbance type applied to the env (default: none)")
    add_wbar_fraction(p, "its bound as a fraction of ddq_max (default: 0)", default=0.0)
    add_steps(p, "env steps of the probe (default: %(default)s)", default=10_000)
    p.add_argument("--seed", type=int, default=0, help="seed of the resets and the random actions (default: 0)")
    p.add_argument("--margin", type=float, default=1.25, help="recommended = margin * max |w| (default: 1.25)")
    add_wrapper(p)
    p.add_argument("--env-kwargs", action="append", metavar="KEY=VALUE", help="gymnasium.make keyword argument")
    add_out(p, "runs/calibrate", f"writes {FILE}")
    p.add_argument("--strict", action="store_true", help="exit 1 when the recommendation is not admissible")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        stress = [parse_stress(s) for s in args.stress]
        env, kwargs = build_env(args.env, disturbance=args.disturbance, wbar_fraction=args.wbar_fraction,
                                stress=stress, wrapper=parse_assignments(args.wrapper, "--wrapper"),
                                env_kwargs=parse_assignments(args.env_kwargs, "--env-kwargs"))
        cal = calibrate_wbar(env, steps=args.steps, seed=args.seed, margin=args.margin, **kwargs)
    except SafeJointsError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"{args.env}, stress {stress or 'none'}, disturbance {args.disturbance} "
          f"(wbar_fraction {args.wbar_fraction:g})")
    print(cal.table())
    path = cal.save(out_file(args.out, FILE))
    print(f"wrote {path}")
    if not cal.all_admissible:
        for line in cal.problems():
            print(line, file=sys.stderr)
        if args.strict:
            return 1
    return 0


if __name__ == "__main__":
    sys.exit(cli(main))
