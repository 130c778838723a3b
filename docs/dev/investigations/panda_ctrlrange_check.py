"""Why the robust method violates on PandaReach-v0 under the adversarial disturbance: servo control range.

Runs ``--steps`` random steps of ``SafeJointsWrapper(DisturbanceWrapper(PandaReach-v0, adversarial
|w| = 0.9 max_wbar), method="robust")`` three times, on the model as shipped, with every servo's
ctrlrange widened by 1 rad on each side, and with forcerange removed (each change made to the model
before wrapping). Prints violating (substep, joint) entries, recounted after every physics substep
by a hook of this script against jnt_range and dq_max, and the number of saturated steps.

One-off investigation (docs/notes/panda.md, docs/notes/actuators.md), kept to rerun it, not part of the
benchmark suite. Run from the repository root with the project installed (``pip install -e .``)::

    python docs/dev/investigations/panda_ctrlrange_check.py             # 2500 steps per row
"""

from __future__ import annotations

import argparse
import sys
import warnings

import gymnasium as gym
import numpy as np

import envs
from safe_joints import SafeJointsWrapper, SubstepHook, SubstepLoop, actuated_joint_ids, max_wbar

TOL = 1e-9


class Recount(SubstepHook):
    """Counts (substep, joint) entries outside jnt_range or |dq| > dq_max after every substep."""

    def __init__(self, env: gym.Env, dq_max: np.ndarray) -> None:
        m = SubstepLoop.attach(env).model
        joints = np.array(actuated_joint_ids(m))
        self.qadr, self.dadr = m.jnt_qposadr[joints], m.jnt_dofadr[joints]
        self.lo, self.hi, self.dq_max = m.jnt_range[joints, 0], m.jnt_range[joints, 1], dq_max
        self.count = 0
        SubstepLoop.attach(env).add(self)

    def end_substep(self, model, data, substep):
        q, dq = data.qpos[self.qadr], data.qvel[self.dadr]
        self.count += int(np.sum((q > self.hi + TOL) | (q < self.lo - TOL) | (np.abs(dq) > self.dq_max + TOL)))


def widen_ctrlrange(model) -> None:
    model.actuator_ctrlrange[:, 0] -= 1.0
    model.actuator_ctrlrange[:, 1] += 1.0


def remove_forcerange(model) -> None:
    model.actuator_forcelimited[:] = 0


def run(modify, steps: int, seed: int = 0) -> tuple[int, int]:
    """``(violating entries, saturated steps)`` over ``steps`` random steps."""
    probe_env = gym.make("SafeJoints/PandaReach-v0")
    modify(probe_env.unwrapped.model)
    probe = SafeJointsWrapper(probe_env)
    wbar = 0.9 * max_wbar(probe.bound_limits, probe.dt)
    env = gym.make("SafeJoints/PandaReach-v0")
    modify(env.unwrapped.model)
    wrapped = SafeJointsWrapper(envs.DisturbanceWrapper(env, envs.make_disturbance("adversarial", wbar=wbar)),
                                wbar=wbar, ddq_max=probe.joint_limits.ddq_max)
    rec = Recount(env, probe.joint_limits.dq_max)
    rng = np.random.default_rng(seed)
    wrapped.reset(seed=seed)
    saturated = 0
    for _ in range(steps):
        _, _, terminated, truncated, info = wrapped.step(rng.uniform(-1, 1, wrapped.action_space.shape))
        saturated += info["saturated"]
        if terminated or truncated:
            wrapped.reset()
    return rec.count, saturated


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=2500)
    args = parser.parse_args(argv)
    warnings.filterwarnings("ignore", message="Cannot cache compiled function")
    print(f"# command: python docs/dev/investigations/panda_ctrlrange_check.py --steps {args.steps}")
    print(f"{'model change':<28} {'violating entries':>18} {'saturated steps':>16}")
    for name, modify in (("none", lambda m: None), ("ctrlrange +-1 rad", widen_ctrlrange),
                         ("no forcerange", remove_forcerange)):
        count, saturated = run(modify, args.steps)
        print(f"{name:<28} {count:>18} {saturated:>16}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
