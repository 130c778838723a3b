"""Arm models through ``SafeJoints/JointReach-v0``, each substep checked by an independent ``mjcb_control`` recorder.

For each MJCF given (MuJoCo Menagerie's arms reduced to their dynamics, e.g. ``../shared/menagerie/``: not
project files, so nothing here reads them by default) the env is built at the datasheet velocity limits
(``benchmarks.safety.menagerie_arms.DATASHEET``, times ``--scale``) or, where its actuators cannot hold them, at
:func:`safe_joints.suggest_limits`'s ``dq_max`` and ``ddq_max``. ``SafeJointsWrapper`` (``wbar = 0``) in
acceleration and native mode then runs ``--steps`` random-policy steps. The recorder of
``benchmarks.safety.callback_recorder``, installed as a C ``mjcb_control`` callback (so the wrapper's step
stays compiled) and sharing nothing with ``safe_joints``, checks the state at every substep against the
nominal limits (and keeps the largest excess); the steps and substeps in which an actuator saturated come
from the wrapper's ``info``. ``--tolerance`` sets MuJoCo's constraint solver tolerance: where constraints act on
the arm's trees at every substep (a gripper linkage's equalities), the acceleration MuJoCo realises is the
exact one the wrapper's inverse dynamics asks for only up to that tolerance.

    python -m benchmarks.safety.recorded_arms --xml ../shared/menagerie/{panda,xarm7}.xml --steps 20000
    python -m benchmarks.safety.recorded_arms --xml ../shared/menagerie/xarm7.xml --scale 0.1 --steps 20000
    python -m benchmarks.safety.recorded_arms --xml ../shared/menagerie/xarm7.xml --scale 0.1 --tolerance 1e-14
"""

from __future__ import annotations

import argparse
import time
import warnings
from pathlib import Path

import gymnasium as gym
import mujoco
import numpy as np

import envs  # noqa: F401  (registers SafeJoints/JointReach-v0)
from benchmarks.safety.callback_recorder import Recorder, Recorders
from benchmarks.safety.menagerie_arms import DATASHEET
from safe_joints import SafeJointsError, SafeJointsWrapper, suggest_limits


def env_kwargs(xml: Path, scale: float) -> dict | None:
    """``gym.make`` arguments of the arm: the datasheet limits times ``scale``, or suggest_limits' where
    those are refused (None when it finds a joint that can hold no velocity at all)."""
    make = dict(xml_file=str(xml.resolve()), **DATASHEET.get(xml.stem, {}))
    if "dq_max" not in make:
        print(f"{xml.stem}: no datasheet entry, skipped")
        return None
    make["dq_max"] = [scale * v for v in make["dq_max"]]
    try:
        gym.make("SafeJoints/JointReach-v0", **make)
        print(f"{xml.stem}: built at {scale:g} x the datasheet dq_max {make['dq_max']}")
        return make
    except SafeJointsError as exc:
        print(f"{xml.stem}: refused at {scale:g} x the datasheet dq_max ({type(exc).__name__})")
    probe = gym.make("SafeJoints/JointReach-v0", **dict(make, dq_max=0.01, ddq_max=1.0))
    suggested = suggest_limits(probe, make["dq_max"])
    if not np.all(suggested.ddq_max > 0):
        print(f"  suggest_limits: dq_max {suggested.dq_max.tolist()} ddq_max {suggested.ddq_max.tolist()}: skipped")
        return None
    make["dq_max"], make["ddq_max"] = suggested.dq_max.tolist(), suggested.ddq_max.tolist()
    print(f"  built at suggest_limits: dq_max {np.round(suggested.dq_max, 3).tolist()} ddq_max "
          f"{np.round(suggested.ddq_max, 3).tolist()} ({', '.join(dict.fromkeys(suggested.reason))})")
    return make


class WorstRecorder(Recorder):
    """The recorder, also keeping the largest excess over the nominal limits it saw (rad or rad/s)."""

    worst = 0.0

    def check_state(self):
        q, dq = self.data.qpos[self.qadr], self.data.qvel[self.dofs]
        excess = np.concatenate([q - self.hi, self.lo - q, np.abs(dq) - self.dq_max])
        self.worst = max(self.worst, float(excess.max()))
        super().check_state()


def run(make: dict, action: str, steps: int, seed: int, tolerance: float | None) -> dict:
    """``steps`` random steps of the wrapped arm under the recorder; its counts. ``tolerance``: MuJoCo's
    constraint solver tolerance set on the model before wrapping (and 1,000 iterations), or the model's own."""
    env = gym.make("SafeJoints/JointReach-v0", **make)
    if tolerance is not None:
        env.unwrapped.model.opt.tolerance, env.unwrapped.model.opt.iterations = tolerance, 1000
    wrapped = SafeJointsWrapper(env, action=action)
    recorders = Recorders()  # built before the callback is installed (MuJoCo's compiler calls mjcb_control)
    rec = recorders.add(WorstRecorder(wrapped.unwrapped, wrapped.selection.names, wrapped.joint_limits.dq_max, 0.0))
    recorders.install(as_c_function=True)
    saturated = saturated_substeps = reported = 0
    start = time.perf_counter()
    try:
        wrapped.reset(seed=seed)
        wrapped.action_space.seed(seed)
        rec.episode_start()
        for _ in range(steps):
            rec.active = True
            try:
                _, _, terminated, truncated, info = wrapped.step(wrapped.action_space.sample())
            finally:
                rec.active = False
            saturated += bool(info["saturated"])
            saturated_substeps += int(info["saturated_substeps"])
            reported += int(info["violations"])
            if terminated or truncated:
                rec.check_state()
                wrapped.reset()
                rec.episode_start()
        rec.check_state()
    finally:
        mujoco.set_mjcb_control(None)
    return dict(substeps=rec.substeps, violating_substeps=rec.violating_substeps, violations=rec.violations,
                worst=rec.worst,
                saturated_steps=saturated, saturated_substeps=saturated_substeps, wrapper_violations=reported,
                compiled_steps=wrapped.loop.compiled_steps, integrator=wrapped.loop.integrator,
                seconds=time.perf_counter() - start)


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--xml", nargs="+", required=True, type=Path, help="arm MJCF files (named as in DATASHEET)")
    p.add_argument("--steps", type=int, default=20000)
    p.add_argument("--scale", type=float, default=1.0, help="the datasheet dq_max times this (default 1)")
    p.add_argument("--tolerance", type=float, default=None,
                   help="MuJoCo's constraint solver tolerance to set (default: the model's own)")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    warnings.simplefilter("ignore")  # the servo target-range warnings are not what is measured here
    for xml in args.xml:
        make = env_kwargs(xml, args.scale)
        if make is None:
            continue
        for action in ("acceleration", "native"):
            r = run(make, action, args.steps, args.seed, args.tolerance)
            print(f"  {action} ({r['integrator']}): {args.steps} steps, {r['substeps']} substeps: violating substeps "
                  f"{r['violating_substeps']} (joint x substeps {r['violations']}, the wrapper's own count "
                  f"{r['wrapper_violations']}, largest excess {max(r['worst'], 0.0):.2g}), saturated steps "
                  f"{r['saturated_steps']} (substeps "
                  f"{r['saturated_substeps']}), compiled steps {r['compiled_steps']}, {r['seconds']:.0f} s", flush=True)


if __name__ == "__main__":
    main()
