"""Small MJCF models for the actuator tests: a 2-link arm under gravity in a vertical plane, with
the actuator type, joint features, integrator and extra bodies chosen per test.

``arm_xml(...)`` returns the XML; the joints are ``shoulder`` and ``elbow`` (ranges ±1.5, ±2 rad).
Imported by ``test_actuators.py`` and ``test_servo_wrapper.py``.
"""

from __future__ import annotations

import mujoco

ACTUATORS = {
    # joint torque = gear * force; every one reaches well over the load of the arm under gravity
    "motor": '<motor name="a_{j}" joint="{j}" gear="2" ctrlrange="-15 15"/>',
    "position": '<position name="a_{j}" joint="{j}" kp="400" kv="12" ctrlrange="-3 3" forcerange="-40 40"/>',
    "position_gear": '<position name="a_{j}" joint="{j}" kp="200" kv="6" gear="1.5" ctrlrange="-3.5 3.5"/>',
    "dampratio": '<position name="a_{j}" joint="{j}" kp="400" dampratio="1" ctrlrange="-3 3" forcerange="-40 40"/>',
    "velocity": '<velocity name="a_{j}" joint="{j}" kv="30" ctrlrange="-4 4"/>',
    "general": '<general name="a_{j}" joint="{j}" gainprm="60" biasprm="0.5 -10 -3" gear="1.2" ctrlrange="-1 1"/>',
}

JOINTS = ("shoulder", "elbow")
ARM_DQ_MAX = 3.0


def arm_xml(integrator: str = "implicitfast", actuator: str = "position", joint: str = "", body: str = "",
            child: str = "", extra_actuators: str = "", tendons: str = "", option: str = "",
            flag: str = "", timestep: float = 0.002) -> str:
    """The arm. ``joint``: attributes of both joints (``armature="0.05" damping="2"`` ...);
    ``body``: attributes of both bodies (``gravcomp="1"``); ``child``: MJCF inside the forearm body
    (fingers, a pendulum); ``extra_actuators``/``tendons``: MJCF appended to those sections;
    ``option``/``flag``: attributes of ``<option>`` and of its ``<flag>`` (``eulerdamp="disable"``)."""
    acts = "\n    ".join(ACTUATORS[actuator].format(j=j) for j in JOINTS)
    return f"""<mujoco model="arm">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{timestep}" integrator="{integrator}" gravity="0 0 -9.81" {option}><flag {flag}/></option>
  <worldbody>
    <body name="upper" {body}>
      <joint name="shoulder" type="hinge" axis="0 1 0" range="-1.5 1.5" {joint}/>
      <geom type="capsule" fromto="0 0 0 0.3 0 0" size="0.03" mass="1.0" contype="0" conaffinity="0"/>
      <body name="fore" pos="0.3 0 0" {body}>
        <joint name="elbow" type="hinge" axis="0 1 0" range="-2 2" {joint}/>
        <geom type="capsule" fromto="0 0 0 0.25 0 0" size="0.025" mass="0.6" contype="0" conaffinity="0"/>
        {child}
      </body>
    </body>
  </worldbody>
  <tendon>{tendons}</tendon>
  <actuator>
    {acts}
    {extra_actuators}
  </actuator>
</mujoco>"""


# Two fingers at the end of the forearm, slide joints, for the pass-through tests.
FINGERS = """<body name="palm" pos="0.25 0 0">
          <geom type="box" size="0.02 0.04 0.02" mass="0.1" contype="0" conaffinity="0"/>
          <body name="left" pos="0.03 0.02 0">
            <joint name="left" type="slide" axis="0 1 0" range="0 0.04" damping="0.5"/>
            <geom type="box" size="0.02 0.005 0.01" mass="0.05" contype="0" conaffinity="0"/>
          </body>
          <body name="right" pos="0.03 -0.02 0">
            <joint name="right" type="slide" axis="0 -1 0" range="0 0.04" damping="0.5"/>
            <geom type="box" size="0.02 0.005 0.01" mass="0.05" contype="0" conaffinity="0"/>
          </body>
        </body>"""
# A tendon coupling the fingers and one motor on it (like a parallel gripper's single control).
GRASP_TENDON = '<fixed name="grasp"><joint joint="left" coef="1"/><joint joint="right" coef="1"/></fixed>'
GRASP_MOTOR = '<motor name="grasp" tendon="grasp" gear="5" ctrlrange="-1 1"/>'
# Position servos on each finger instead.
FINGER_SERVOS = ('<position name="s_left" joint="left" kp="50" kv="2" ctrlrange="0 0.04"/>'
                 '<position name="s_right" joint="right" kp="50" kv="2" ctrlrange="0 0.04"/>')
# An unactuated pendulum hanging from the forearm's tip.
PENDULUM = """<body name="bob" pos="0.25 0 0">
          <joint name="swing" type="hinge" axis="0 1 0" damping="0.05"/>
          <geom type="capsule" fromto="0 0 0 0 0 -0.15" size="0.02" mass="0.2" contype="0" conaffinity="0"/>
        </body>"""


def model(xml: str) -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_string(xml)
