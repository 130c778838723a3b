"""Bring your own robot: wrap any fixed-base MJCF arm and keep its joints inside their limits.

``SafeJoints/JointReach-v0`` turns an MJCF file into a joint-space reaching env (targets partly
beyond the limits, so an agent presses against them); ``SafeJointsWrapper`` guards its joints.
Without ``--xml`` the script writes a small 3-link arm of its own. The limits the wrapper
enforces: the MJCF joint ranges (cut, for a position servo whose ``ctrlrange`` is about its joint
range, to where its clipped target can still push: ``held_range``), the ``dq_max`` you give, and a
``ddq_max`` the actuators' torque limits can always deliver (estimated from the model unless you give
it). A model whose actuators have no torque limit (no ``forcerange``, no joint ``actuatorfrcrange``)
needs ``--torque-limits`` (N m per joint, the datasheet's); where the actuators cannot hold
``--dq-max``, the env says which limits they hold (``safe_joints.suggest_limits``).

    python examples/wrap_your_robot.py --xml path/to/robot.xml --dq-max 2.0 --steps 2000
    python examples/wrap_your_robot.py --xml iiwa14.xml --dq-max 1.48 1.48 1.75 1.31 2.27 2.36 2.36 \
        --torque-limits 320 320 176 176 110 40 40
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import gymnasium as gym

import envs  # noqa: F401  (registers SafeJoints/* envs)
from envs import SubstepViolationMonitor
from safe_joints import SafeJointsWrapper

ARM = """<mujoco model="three_link_arm">
  <compiler angle="radian"/>
  <option timestep="0.005" integrator="implicitfast"/>
  <!-- contype/conaffinity 0: no self-collision (an impact can need more torque than the motors have) -->
  <default><joint type="hinge" axis="0 1 0" damping="0.1" armature="0.01"/>
    <geom type="capsule" size="0.04" rgba="0.7 0.7 0.75 1" contype="0" conaffinity="0"/></default>
  <worldbody>
    <body name="link1" pos="0 0 0.1"><joint name="shoulder" range="-2.0 2.0" axis="0 0 1"/>
      <geom fromto="0 0 0 0 0 0.4" mass="2"/>
      <body name="link2" pos="0 0 0.4"><joint name="elbow" range="-2.2 2.2"/>
        <geom fromto="0 0 0 0.35 0 0" mass="1"/>
        <body name="link3" pos="0.35 0 0"><joint name="wrist" range="-1.5 1.5"/>
          <geom fromto="0 0 0 0.2 0 0" mass="0.5"/>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor joint="shoulder" ctrlrange="-30 30"/>
    <motor joint="elbow" ctrlrange="-20 20"/>
    <motor joint="wrist" ctrlrange="-5 5"/>
  </actuator>
</mujoco>
"""


def main(argv: list[str] | None = None) -> dict:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--xml", help="your robot's MJCF file (default: a 3-link arm written by this script)")
    p.add_argument("--joints", nargs="+", help="joints to guard (default: every actuated joint)")
    p.add_argument("--dq-max", type=float, nargs="+", default=[2.0],
                   help="velocity limit, rad/s, one or one per joint (default: %(default)s)")
    p.add_argument("--torque-limits", type=float, nargs="+",
                   help="actuator torque limits, N m, one or one per joint, for a model without them")
    p.add_argument("--wbar", type=float, default=0.0, help="disturbance bound, rad/s² (default: %(default)s)")
    p.add_argument("--steps", type=int, default=2_000)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)

    xml = args.xml
    if xml is None:
        xml = str(Path(tempfile.mkdtemp()) / "three_link_arm.xml")
        Path(xml).write_text(ARM)
    def one_or_all(values):
        return None if values is None else values[0] if len(values) == 1 else values

    env = gym.make("SafeJoints/JointReach-v0", xml_file=str(Path(xml).resolve()), joints=args.joints,
                   dq_max=one_or_all(args.dq_max), torque_limits=one_or_all(args.torque_limits))
    env = SafeJointsWrapper(SubstepViolationMonitor(env), wbar=args.wbar)
    limits = env.get_wrapper_attr("joint_limits")
    print(f"guarded joints: {', '.join(env.get_wrapper_attr('selection').names)}")
    print(f"limits: q in [{limits.q_min.round(3)}, {limits.q_max.round(3)}] rad, dq_max {limits.dq_max.round(3)} "
          f"rad/s, ddq_max {limits.ddq_max.round(3)} rad/s²")
    held = env.get_wrapper_attr("held_range")
    if held.narrowed.any():  # servos whose ctrlrange cannot push further at the end of the joint range
        print(f"kept in q in [{held.q_low.round(3)}, {held.q_high.round(3)}] rad, where each servo's target, "
              "clipped to its ctrlrange, still gives every torque the limits may ask for")
    env.reset(seed=args.seed)
    env.action_space.seed(args.seed)
    for _ in range(args.steps):  # a random policy: the most aggressive explorer there is
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        if terminated or truncated:
            env.reset()
    summary = env.get_wrapper_attr("summary")()
    print(f"{args.steps} random steps: violating joint x substeps: {summary['violations']} "
          f"of {summary['substeps']} substeps checked")
    return summary


if __name__ == "__main__":
    main()
