"""Safety sweep: every env × bounded disturbance × policy × method, violations counted per substep.

For each registered env (and optionally Pusher-v5), each bounded disturbance model with bound
``wbar = wbar_fraction * ddq_max`` (rad/s²) and each policy (uniform random; adversarial: full acceleration
toward a limit chosen at random, re-chosen every few steps; impact: full-speed slams into contact from
direction after direction, :class:`train.policies.ImpactSeekingPolicy`), ``steps`` env steps run through
``SafeJointsWrapper(method=..., wbar=wbar)``; an independent :class:`envs.SubstepViolationMonitor`
counts the physics substeps with a joint outside its nominal position or velocity limits; every cell also
counts the impacts (contact onsets on the controlled joints, :class:`train.policies.ContactTracker`), the
substeps whose controls saturated (``info["saturated_substeps"]``: what the motors could not cancel), those
whose acceleration left the command by more than ``wbar`` (``info["unrealised_substeps"]``), and the
violating steps none of those explains (:class:`train.policies.ViolationCauses`: silent failures). The rows
are written to ``<--out>/safety_sweep.json`` (default ``runs/safety_sweep``).

Usage::

    safe-joints sweep --steps 1000000 --jobs 2      # the full experiment (hours)
    safe-joints sweep --steps 20000 --jobs 2        # a shorter one
"""

from __future__ import annotations

import itertools
import json
import time
from concurrent.futures import ProcessPoolExecutor
from typing import Any

import gymnasium as gym
import numpy as np

import envs
from safe_joints import ParameterError, SafeJointsWrapper

from .cli import (
    add_envs,
    add_methods,
    add_out,
    add_steps,
    add_wbar_fraction,
    add_wrapper,
    out_file,
    parser,
    wrapper_kwargs,
)
from .config import load_config
from .policies import ContactTracker, ImpactSeekingPolicy, ViolationCauses

BOUNDED = ("uniform", "constant", "worst_case", "adversarial", "impulse", "periodic", "gaussian")
POLICIES = ("random", "adversarial")
KNOWN_POLICIES = (*POLICIES, "impact")  # the default grid keeps the two whose published cells it reproduces
METHODS = ("robust", "viability")
IMPACT_SPEED = 0.9  # an impact "at speed": some joint entered it at >= 90 % of the velocity the bounds allow
FILE = "safety_sweep.json"


def _disturbance(name: str, wbar_fraction: float, limits) -> envs.Disturbance:
    wbar = wbar_fraction * limits.ddq_max
    if name == "constant":
        return envs.make_disturbance("constant", value=wbar)
    if name == "gaussian":
        return envs.make_disturbance("gaussian", wbar=wbar, sigma=0.5 * wbar)
    return envs.make_disturbance(name, wbar=wbar)


def make_env(env_id: str, disturbance: str, method: str, wbar_fraction: float,
             wrapper: dict[str, Any] | None = None):
    """``gym.make`` → DisturbanceWrapper → SafeJointsWrapper → SubstepViolationMonitor.

    The wrapper gets the ``wrapper`` settings of ``train/configs/<env>.yaml`` (Pusher-v5: ``dq_max``
    and the margins that give its table contacts room), as in training, updated with ``wrapper``.
    """
    kwargs = {**load_config(env_id).wrapper, **(wrapper or {})}
    probe = SafeJointsWrapper(gym.make(env_id), **kwargs)
    limits = probe.joint_limits
    probe.close()
    env = gym.make(env_id)
    env = envs.DisturbanceWrapper(env, _disturbance(disturbance, wbar_fraction, limits))
    env = SafeJointsWrapper(env, method=method, wbar=wbar_fraction * limits.ddq_max, **kwargs)
    return envs.SubstepViolationMonitor(env, dq_max=limits.dq_max)


def run_cell(env_id: str, disturbance: str, policy: str, method: str, steps: int, wbar_fraction: float,
             seed: int, wrapper: dict[str, Any] | None = None) -> dict:
    """Run one cell of the sweep (disturbance bound ``wbar_fraction * ddq_max``; ``wrapper``: settings over
    the env's config); returns its counts (independent monitor) and timing."""
    if policy not in KNOWN_POLICIES:
        raise ParameterError(f"policy must be one of {list(KNOWN_POLICIES)}. Got: {policy!r}")
    env = make_env(env_id, disturbance, method, wbar_fraction, wrapper)
    rng = np.random.default_rng(seed)
    n = env.action_space.shape[0]
    env.reset(seed=seed)
    target = rng.choice([-1.0, 1.0], n)  # (drawn for every policy: the earlier cells' random streams)
    contacts = ContactTracker(env, env.get_wrapper_attr("bound_limits").dq_max)
    slams = ImpactSeekingPolicy(contacts, n, rng) if policy == "impact" else None
    causes = ViolationCauses()
    start = time.perf_counter()
    saturated = saturated_substeps = unrealised = 0
    for k in range(steps):
        if policy == "random":
            action = rng.uniform(-1.0, 1.0, n)
        elif slams is not None:
            action = slams()
        else:
            if k % 25 == 0:
                target = rng.choice([-1.0, 1.0], n)
            action = target
        _, _, terminated, truncated, info = env.step(action.astype(np.float32))
        contacts.update()
        causes.update(info, info["monitor"]["violating_substeps"])
        saturated += bool(info["saturated"])
        saturated_substeps += int(info["saturated_substeps"])  # what the motors could not cancel
        unrealised += int(info["unrealised_substeps"])  # substeps outside wbar of the command, whatever the cause
        if terminated or truncated:
            env.reset()
            contacts.reset()
            causes.reset()
    elapsed = time.perf_counter() - start
    summary = env.summary()
    env.close()
    return {
        "env": env_id, "disturbance": disturbance, "policy": policy, "method": method, "steps": steps,
        "wrapper": dict(wrapper or {}),
        "violating_substeps": int(summary["violating_substeps"]),
        "violations": int(summary["violations"]),
        "max_position_overshoot": float(summary["max_position_overshoot"]),
        "max_velocity_overshoot": float(summary["max_velocity_overshoot"]),
        "saturated_steps": saturated, "saturated_substeps": saturated_substeps, "unrealised_substeps": unrealised,
        "unexplained_steps": causes.unexplained, "impacts": contacts.onsets,
        "impacts_at_speed": sum(s >= IMPACT_SPEED for s in contacts.speeds), "steps_per_s": steps / elapsed,
    }


def _run(args: tuple) -> dict:
    return run_cell(*args)


def format_table(rows: list[dict]) -> str:
    header = ["env", "disturbance", "policy", "method", "steps", "violating substeps", "max pos. over [rad]",
              "max vel. over [rad/s]", "saturated steps", "saturated substeps", "unrealised substeps", "unexplained",
              "impacts", "at speed"]
    keys = ["env", "disturbance", "policy", "method", "steps", "violating_substeps", "max_position_overshoot",
            "max_velocity_overshoot", "saturated_steps", "saturated_substeps", "unrealised_substeps",
            "unexplained_steps", "impacts", "impacts_at_speed"]
    cells = [[f"{r[k]:.4g}" if isinstance(r[k], float) else str(r[k]) for k in keys] for r in rows]
    widths = [max(len(x) for x in col) for col in zip(header, *cells)]
    lines = ["  ".join(h.ljust(w) for h, w in zip(header, widths))]
    lines.append("-" * len(lines[0]))
    lines += ["  ".join(c.ljust(w) for c, w in zip(row, widths)) for row in cells]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = parser("sweep", __doc__.split("\n\n")[0])
    add_envs(p, "SafeJoints/SingleJoint-v0,SafeJoints/ArmReach-v0", "comma-separated Gymnasium ids (Pusher-v5 "
             "works too)")
    p.add_argument("--disturbances", default=",".join(BOUNDED), help="comma-separated (default: %(default)s)")
    p.add_argument("--policies", default=",".join(POLICIES),
                   help=f"comma-separated, of {', '.join(KNOWN_POLICIES)} (default: %(default)s)")
    add_methods(p, ",".join(METHODS))
    add_steps(p, "env steps per cell (default: %(default)s)", default=1_000_000)
    add_wbar_fraction(p, "disturbance bound as a fraction of ddq_max (default: 0.33)", default=0.33)
    p.add_argument("--seed", type=int, default=0, help="seed of every cell (default: 0)")
    p.add_argument("--jobs", type=int, default=2, help="parallel processes (default: 2)")
    add_wrapper(p)
    add_out(p, "runs/safety_sweep", f"writes {FILE}")
    args = p.parse_args(argv)
    wrapper = wrapper_kwargs(args)
    grid = list(itertools.product(args.envs.split(","), args.disturbances.split(","), args.policies.split(","),
                                  args.methods.split(",")))
    print(f"{len(grid)} cells × {args.steps} steps, wbar = {args.wbar_fraction} ddq_max, {args.jobs} processes",
          flush=True)
    jobs = [(e, d, p, m, args.steps, args.wbar_fraction, args.seed, wrapper) for e, d, p, m in grid]
    rows, start = [], time.perf_counter()
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        for row in pool.map(_run, jobs):
            rows.append(row)
            print(f"[{len(rows)}/{len(jobs)} {time.perf_counter() - start:.0f} s] {row['env']} {row['disturbance']} "
                  f"{row['policy']} {row['method']}: {row['violating_substeps']} violating substeps", flush=True)
    print()
    print(format_table(rows))
    path = out_file(args.out, FILE)
    path.write_text(json.dumps(rows, indent=2))
    print(f"\nwrote {path}")
    robust_bad = [r for r in rows if r["method"] == "robust" and r["violating_substeps"]]
    return 1 if robust_bad else 0


if __name__ == "__main__":
    from .cli import cli

    raise SystemExit(cli(main))
