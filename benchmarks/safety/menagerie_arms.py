"""Which arm models build through ``SafeJoints/JointReach-v0``, at which limits, and do they hold them?

For each MJCF given (MuJoCo Menagerie's arms reduced to their dynamics, e.g. ``../shared/menagerie/``:
not project files, so nothing here reads them by default) the env is built at the datasheet velocity
limits (``DATASHEET``, from that folder's README; the iiwa's torque limits from KUKA's datasheet, as
``torque_limits=``, since its model has none). Where the actuators cannot hold them, the env's refusal
is printed and the env is built at :func:`safe_joints.suggest_limits`'s ``dq_max`` and ``ddq_max``
instead. Then
``SafeJointsWrapper`` (``wbar = 0``) in acceleration and native mode runs ``--steps`` random-policy
steps; an independent ``SubstepViolationMonitor`` counts violating (joint, substep) pairs, and the
steps with a saturated actuator are counted too.

    python -m benchmarks.safety.menagerie_arms --xml ../shared/menagerie/{panda,fr3,ur5e,iiwa14,xarm7,gen3}.xml
"""

from __future__ import annotations

import argparse
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np

import envs  # noqa: F401  (registers SafeJoints/JointReach-v0)
from envs import SubstepViolationMonitor
from safe_joints import SafeJointsError, SafeJointsWrapper, suggest_limits

DATASHEET = {  # rad/s (velocity), N m (torque where the model has none)
    "panda": dict(dq_max=[2.175] * 4 + [2.61] * 3),
    "fr3": dict(dq_max=[2.62] * 4 + [5.26, 4.18, 5.26]),
    "ur5e": dict(dq_max=[3.14] * 6),
    "iiwa14": dict(dq_max=[1.48, 1.48, 1.75, 1.31, 2.27, 2.36, 2.36], torque_limits=[320, 320, 176, 176, 110, 40, 40]),
    "xarm7": dict(dq_max=[3.14] * 7),
    "gen3": dict(dq_max=[1.39] * 4 + [1.22] * 3),
}


def _short(exc: Exception) -> str:
    text = str(exc)
    return text if len(text) < 400 else text[:400] + " ..."


def run(xml: Path, steps: int, seed: int) -> None:
    name = xml.stem
    kwargs = dict(DATASHEET.get(name, {}))
    if "dq_max" not in kwargs:
        print(f"{name}: no datasheet entry, skipped")
        return
    make = dict(xml_file=str(xml.resolve()), **kwargs)
    try:
        env = gym.make("SafeJoints/JointReach-v0", **make)
        print(f"{name}: builds at the datasheet dq_max {kwargs['dq_max']}")
    except SafeJointsError as exc:
        print(f"{name}: refused at the datasheet dq_max: {type(exc).__name__}: {_short(exc)}")
        try:
            probe = gym.make("SafeJoints/JointReach-v0", **dict(make, dq_max=0.01, ddq_max=1.0))
            suggested = suggest_limits(probe, kwargs["dq_max"])
            make["dq_max"], make["ddq_max"] = suggested.dq_max.tolist(), suggested.ddq_max.tolist()
            print(f"  suggest_limits: dq_max {suggested.dq_max.tolist()} ddq_max {suggested.ddq_max.round(3).tolist()} "
                  f"max_wbar {suggested.max_wbar.round(3).tolist()} reasons {list(suggested.reason)}")
            env = gym.make("SafeJoints/JointReach-v0", **make)
        except SafeJointsError as exc2:
            print(f"  still refused: {type(exc2).__name__}: {_short(exc2)}")
            return
    print(f"  env ddq_max {np.round(env.unwrapped.joint_limits.ddq_max, 3).tolist()}")
    for action in ("acceleration", "native"):
        try:
            base = gym.make("SafeJoints/JointReach-v0", **make)
            wrapped = SafeJointsWrapper(SubstepViolationMonitor(base), action=action)
        except SafeJointsError as exc:
            print(f"  {action}: wrapper refused: {type(exc).__name__}: {_short(exc)}")
            continue
        wrapped.reset(seed=seed)
        wrapped.action_space.seed(seed)
        saturated = 0
        for _ in range(steps):
            _, _, terminated, truncated, info = wrapped.step(wrapped.action_space.sample())
            saturated += int(info["saturated"])
            if terminated or truncated:
                wrapped.reset()
        summary = wrapped.get_wrapper_attr("summary")()
        print(f"  {action}: {steps} steps, violating joint x substeps {summary['violations']} of "
              f"{summary['substeps']} substeps, saturated steps {saturated}")


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--xml", nargs="+", required=True, type=Path, help="arm MJCF files (named as in DATASHEET)")
    p.add_argument("--steps", type=int, default=1000)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    warnings.simplefilter("ignore")  # the servo target-range warnings (issue 22, item 5) are not measured here
    for xml in args.xml:
        run(xml, args.steps, args.seed)


if __name__ == "__main__":
    main()
