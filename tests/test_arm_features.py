"""Features of the arm models users download (MuJoCo Menagerie's FR3, iiwa 14, Kinova Gen3), on small
MJCFs of this file that mimic them: torque limits wherever they are (actuator ``forcerange``, joint
``actuatorfrcrange``, both, or the user's ``torque_limits=``), continuous joints, and one joint
selection shared by the env, the wrapper and the monitors (an arm with a gripper).
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from helpers import esc
from wrapped_envs import SubstepRecorder, write_env

import envs  # noqa: F401  (registers SafeJoints/JointReach-v0)
from envs import SubstepViolationMonitor
from safe_joints import (
    ParameterError,
    SafeJointsWrapper,
    SubstepHook,
    SubstepLoop,
    UnsupportedEnvError,
    declared_joints,
    limits_of_selection,
    select_joints,
    suggest_limits,
)
from safe_joints.engine.actuators import torque_limit

ARM = """<mujoco model="arm3">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" integrator="implicitfast"/>
  <worldbody>
    <body name="l1" pos="0 0 0.1">
      <joint name="j1" axis="0 0 1" armature="0.1" {j1}/>
      <geom type="capsule" fromto="0 0 0 0 0 0.3" size="0.04" mass="2" contype="0" conaffinity="0"/>
      <body name="l2" pos="0 0 0.3">
        <joint name="j2" axis="0 1 0" armature="0.1" {j2}/>
        <geom type="capsule" fromto="0 0 0 0.3 0 0" size="0.03" mass="1.5" contype="0" conaffinity="0"/>
        <body name="l3" pos="0.3 0 0">
          <joint name="j3" axis="0 1 0" armature="0.05" {j3}/>
          <geom type="capsule" fromto="0 0 0 0.25 0 0" size="0.025" mass="0.5" contype="0" conaffinity="0"/>
          {gripper}
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    {actuators}
  </actuator>
</mujoco>
"""
ARM_JOINTS = ["j1", "j2", "j3"]
DQ_MAX = 2.0
# FR3: position servos whose control range comes from the joint range (inheritrange; FR3's 1, here
# 1.3, so that the targets reach the torque limit at the joint limits) and no forcerange; the torque
# limit is the joint's actuatorfrcrange
FR3_JOINTS = dict(j1='range="-2.7 2.7" actuatorfrcrange="-40 40"', j2='range="-1.8 1.8" actuatorfrcrange="-40 40"',
                  j3='range="-2.9 2.9" actuatorfrcrange="-20 20"')
FR3_SERVOS = "\n    ".join(f'<position name="a_{j}" joint="{j}" kp="{kp}" kv="{kv}" inheritrange="1.3"/>'
                           for j, kp, kv in (("j1", 600, 20), ("j2", 600, 20), ("j3", 300, 10)))
# iiwa 14: affine <general> servos with no force limit at all (iiwa's control ranges are the joint
# ranges; here 0.5 rad wider, so that the targets reach the torque limits at the joint limits)
IIWA_JOINTS = dict(j1='range="-2.9 2.9"', j2='range="-2 2"', j3='range="-3 3"')
IIWA_SERVOS = "\n    ".join(f'<general name="a_{j}" joint="{j}" gaintype="fixed" biastype="affine" gainprm="500" '
                           f'biasprm="0 -500 -20" ctrlrange="{lo} {hi}"/>'
                           for j, lo, hi in (("j1", -3.4, 3.4), ("j2", -2.5, 2.5), ("j3", -3.5, 3.5)))
IIWA_TORQUES = [50.0, 45.0, 15.0]
# Kinova Gen3: continuous joints (no range) between limited ones, servos with forceranges
GEN3_JOINTS = dict(j1="", j2='range="-2.2 2.2"', j3="")
GEN3_SERVOS = ('<position name="a_j1" joint="j1" kp="500" kv="20" forcerange="-50 50"/>\n'
               '<position name="a_j2" joint="j2" kp="500" kv="20" ctrlrange="-2.3 2.3" forcerange="-50 50"/>\n'
               '<position name="a_j3" joint="j3" kp="200" kv="8" forcerange="-20 20"/>')
MOTORS = "\n    ".join(f'<motor name="a_{j}" joint="{j}" ctrlrange="-{t} {t}"/>' for j, t in (("j1", 40), ("j2", 40),
                                                                                             ("j3", 15)))
# a finger at the end of the arm, driven by its own servo (joint transmission): an actuated joint the
# arm's env does not guard
FINGER = """<body name="finger" pos="0.25 0 0">
            <joint name="finger" type="slide" axis="0 0 1" range="0 0.04" damping="1"/>
            <geom type="box" size="0.01 0.01 0.02" mass="0.05" contype="0" conaffinity="0"/>
          </body>"""
FINGER_SERVO = '<position name="grip" joint="finger" kp="100" kv="5" ctrlrange="0 0.04"/>'


def arm(joints: dict, actuators: str, gripper: str = "") -> str:
    return ARM.format(**joints, actuators=actuators, gripper=gripper)


def reach(tmp_path, xml: str, **kwargs) -> gym.Env:
    path = tmp_path / "arm.xml"
    path.write_text(xml)
    return gym.make("SafeJoints/JointReach-v0", xml_file=str(path), **kwargs)


class TorqueRecorder(SubstepHook):
    """The largest ``|qfrc_actuator|`` of the given dofs over the substeps, N m, ``(n,)``."""

    def __init__(self, env: gym.Env, dofs: np.ndarray) -> None:
        self.loop = SubstepLoop.attach(env)
        self.dofs, self.peak = dofs, np.zeros(len(dofs))
        self.loop.add(self)

    def end_substep(self, model, data, substep):
        self.peak = np.maximum(self.peak, np.abs(data.qfrc_actuator[self.dofs]))


def rollout(wrapped: gym.Env, rec: SubstepRecorder, steps: int, seed: int = 0) -> tuple[int, int]:
    """``(violating substeps counted by rec, saturated steps)`` of a random policy."""
    wrapped.reset(seed=seed)
    wrapped.action_space.seed(seed)
    violations = saturated = 0
    for _ in range(steps):
        rec.clear()
        _, _, terminated, truncated, info = wrapped.step(wrapped.action_space.sample())
        violations += rec.violations()
        saturated += int(info["saturated"])
        if terminated or truncated:
            wrapped.reset()
    return violations, saturated


# ------------------------------ torque limits wherever they are
def test_torque_limit_is_the_tightest_of_forcerange_and_actuatorfrcrange(tmp_path):
    """After the gear: forcerange ±30 with gear 2 is 60 N m, cut to the joint's ±50; ±10 with gear 2
    is 20 N m, inside ±50; a motor's ctrlrange counts; a servo's target range does not."""
    joints = dict(j1='range="-2 2" actuatorfrcrange="-50 50"', j2='range="-2 2" actuatorfrcrange="-50 50"',
                  j3='range="-2 2"')
    acts = ('<position name="a_j1" joint="j1" kp="500" gear="2" ctrlrange="-5 5" forcerange="-30 30"/>\n'
            '<position name="a_j2" joint="j2" kp="500" gear="2" ctrlrange="-5 5" forcerange="-10 10"/>\n'
            '<motor name="a_j3" joint="j3" gear="3" ctrlrange="-2 2"/>')
    env = reach(tmp_path, arm(joints, acts), dq_max=DQ_MAX, ddq_max=5.0)
    np.testing.assert_array_equal(env.unwrapped.torque_limits(), [50.0, 20.0, 6.0])
    sel = select_joints(env.unwrapped.model)
    np.testing.assert_array_equal(torque_limit(sel.actuators), [50.0, 20.0, 6.0])
    iiwa = select_joints(write_env(tmp_path, arm(IIWA_JOINTS, IIWA_SERVOS), name="iiwa.xml").unwrapped.model)
    assert np.all(torque_limit(iiwa.actuators) == np.inf)


def test_servos_limited_by_the_joints_actuatorfrcrange_build_and_hold_the_limits(tmp_path):
    """FR3: refused before ("must have a forcerange"); now the env's torque check and the wrapper use
    the joint's actuatorfrcrange, and a random policy keeps every substep inside the limits."""
    env = reach(tmp_path, arm(FR3_JOINTS, FR3_SERVOS), dq_max=DQ_MAX)
    np.testing.assert_array_equal(env.unwrapped.torque_limits(), [40.0, 40.0, 20.0])
    assert np.all(env.unwrapped.joint_limits.ddq_max > 0)
    wrapped = SafeJointsWrapper(env)
    np.testing.assert_array_equal(wrapped.selection.actuators.torque_high, [40.0, 40.0, 20.0])
    rec = SubstepRecorder(env, ARM_JOINTS, DQ_MAX)
    violations, saturated = rollout(wrapped, rec, 300)
    assert (violations, saturated) == (0, 0)


def test_a_model_without_torque_limits_needs_torque_limits(tmp_path):
    xml = arm(IIWA_JOINTS, IIWA_SERVOS)
    with pytest.raises(ParameterError, match=esc(
            "the actuator of joint 'j1' must have a torque limit: it has none in the model (actuator forcerange or "
            "joint actuatorfrcrange); pass torque_limits=[...] (N m per joint, e.g. the datasheet's) or ddq_max. "
            "Got: torque_limits None")):
        reach(tmp_path, xml, dq_max=DQ_MAX)
    with pytest.raises(ParameterError, match=esc("torque_limits must be finite and positive (N m). Got: -1.0 at "
                                                 "joint 2")):
        reach(tmp_path, xml, dq_max=DQ_MAX, torque_limits=[10.0, 10.0, -1.0])
    with pytest.raises(ParameterError, match=esc("torque_limits must be a scalar or have shape (3,). Got: shape (2,)")):
        reach(tmp_path, xml, dq_max=DQ_MAX, torque_limits=[10.0, 10.0])
    with pytest.raises(ParameterError, match=esc("torque_limits must be a positive number (N m) or an array of "
                                                 "shape (3,). Got: 'big'")):
        reach(tmp_path, xml, dq_max=DQ_MAX, torque_limits="big")


def test_the_users_torque_limits_become_the_joints_actuatorfrcrange(tmp_path):
    """iiwa: the datasheet's torques given to the env limit the simulated actuators (MuJoCo enforces
    actuatorfrcrange), the torque check uses them, and the wrapper reads them from the model; where
    the model has a limit already, the tighter binds."""
    env = reach(tmp_path, arm(IIWA_JOINTS, IIWA_SERVOS), dq_max=DQ_MAX, torque_limits=IIWA_TORQUES)
    model = env.unwrapped.model
    np.testing.assert_array_equal(model.jnt_actfrcrange[:3], np.column_stack([-np.array(IIWA_TORQUES), IIWA_TORQUES]))
    assert model.jnt_actfrclimited[:3].tolist() == [1, 1, 1]
    np.testing.assert_array_equal(env.unwrapped.torque_limits(), IIWA_TORQUES)
    wrapped = SafeJointsWrapper(env)
    rec = SubstepRecorder(env, ARM_JOINTS, DQ_MAX)
    assert rollout(wrapped, rec, 300) == (0, 0)
    tighter = dict(IIWA_JOINTS, j2='range="-2 2" actuatorfrcrange="-30 30"')
    env = reach(tmp_path, arm(tighter, IIWA_SERVOS), dq_max=DQ_MAX, torque_limits=40.0)
    np.testing.assert_array_equal(env.unwrapped.torque_limits(), [40.0, 30.0, 40.0])


def test_the_wrapper_takes_torque_limits_for_a_model_without_them(tmp_path):
    """On a plain env of motors without a control range the wrapper refuses to estimate ddq_max, naming
    torque_limits=; on the iiwa-like model, given them, it estimates from them and never asks for more
    torque (MuJoCo would deliver more: the model has no limit)."""
    unlimited = MOTORS.replace('ctrlrange="-15 15"', 'ctrllimited="false"')
    env = write_env(tmp_path, arm(IIWA_JOINTS, unlimited), name="motors.xml", frame_skip=25)
    with pytest.raises(UnsupportedEnvError, match=esc(
            "the actuator of joint 'j3' must have a torque limit to estimate ddq_max: it has none in the model "
            "(actuator forcerange, joint actuatorfrcrange or control range); pass torque_limits=[...] (N m per "
            "joint, e.g. the datasheet's) or ddq_max. Got: tau_max [40. 40. inf] N m at qpos0")):
        SafeJointsWrapper(env, dq_max=DQ_MAX)
    with pytest.raises(ParameterError, match=esc("torque_limits must be finite and positive (N m). Got: inf at "
                                                 "joint 0")):
        SafeJointsWrapper(env, dq_max=DQ_MAX, torque_limits=np.inf)
    assert SafeJointsWrapper(env, dq_max=DQ_MAX, torque_limits=15.0).joint_limits.ddq_max[2] > 0
    env = write_env(tmp_path, arm(IIWA_JOINTS, IIWA_SERVOS), frame_skip=25)
    wrapped = SafeJointsWrapper(env, dq_max=DQ_MAX, torque_limits=IIWA_TORQUES)
    np.testing.assert_array_equal(wrapped.selection.actuators.torque_high, IIWA_TORQUES)
    assert np.all(wrapped.joint_limits.ddq_max > 0)
    torques = TorqueRecorder(env, wrapped.selection.dof_adr)
    rec = SubstepRecorder(env, ARM_JOINTS, DQ_MAX)
    violations, _ = rollout(wrapped, rec, 200)
    assert violations == 0
    assert np.all(torques.peak <= np.array(IIWA_TORQUES) * (1 + 1e-9))
    assert wrapped._saved_kwargs["torque_limits"] == IIWA_TORQUES  # recorded for Gymnasium's copies


# ------------------------------ continuous joints
@pytest.mark.parametrize("action", ["acceleration", "native"])
def test_continuous_joints_are_guarded_in_velocity(tmp_path, action):
    """Gen3: refused before ("7 distinct limited joints"); now the joints without a range are guarded
    for velocity (and acceleration) only, and a random policy keeps every substep inside the limits."""
    env = reach(tmp_path, arm(GEN3_JOINTS, GEN3_SERVOS), dq_max=DQ_MAX)
    limits = env.unwrapped.joint_limits
    assert limits.limited.tolist() == [False, True, False]
    assert limits.q_min[0] == -np.inf and limits.q_max[2] == np.inf
    # servos without a ctrlrange (Gen3's on its continuous joints): their targets span a revolution
    np.testing.assert_allclose(env.action_space.low[[0, 2]], [-np.pi, -np.pi], rtol=1e-6)
    wrapped = SafeJointsWrapper(env, action=action)
    assert wrapped.selection.limited.tolist() == [False, True, False]
    rec = SubstepRecorder(env, ARM_JOINTS, DQ_MAX)
    assert rollout(wrapped, rec, 300) == (0, 0)


# ------------------------------ one joint selection
def test_the_wrapper_and_monitor_guard_the_joints_the_env_declares(tmp_path):
    """An arm env (joints=) on a model with a gripper actuator: the wrapper guards the arm joints the
    env declares (the gripper passes through), without naming them again; so does the monitor."""
    xml = arm(dict(j1='range="-2 2"', j2='range="-2 2"', j3='range="-2 2"'), MOTORS + FINGER_SERVO, gripper=FINGER)
    env = reach(tmp_path, xml, joints=ARM_JOINTS, dq_max=DQ_MAX, ddq_max=4.0)
    assert declared_joints(env) == tuple(ARM_JOINTS)
    wrapped = SafeJointsWrapper(SubstepViolationMonitor(env))
    assert wrapped.selection.names == tuple(ARM_JOINTS)
    assert wrapped.selection.pass_through.tolist() == [3] and wrapped.action_space.shape == (4,)
    assert wrapped.get_wrapper_attr("joint_names") == tuple(ARM_JOINTS)  # the monitor's joints
    rec = SubstepRecorder(env, ARM_JOINTS, DQ_MAX)
    assert rollout(wrapped, rec, 100) == (0, 0)
    sub = SafeJointsWrapper(reach(tmp_path, xml, joints=ARM_JOINTS, dq_max=[1.0, 2.0, 3.0], ddq_max=4.0),
                            joints=["j3", "j2"])
    assert sub.selection.names == ("j2", "j3")  # actuator order
    np.testing.assert_array_equal(sub.joint_limits.dq_max, [2.0, 3.0])  # the env's rows, by name
    from safe_joints import JointIndices

    indices = JointIndices.from_model(env.unwrapped.model, ["j3"])
    np.testing.assert_array_equal(limits_of_selection(env, indices).dq_max, [DQ_MAX])


def test_malformed_joint_names_are_refused(tmp_path):
    env = write_env(tmp_path, arm(dict(j1='range="-2 2"', j2='range="-2 2"', j3='range="-2 2"'), MOTORS))
    env.unwrapped.joint_names = "j1"
    with pytest.raises(ParameterError, match=esc("env.unwrapped.joint_names must be a sequence of joint names. "
                                                 "Got: 'j1'")):
        SafeJointsWrapper(env, dq_max=DQ_MAX, ddq_max=4.0)


# ------------------------------ what limits can the robot hold
# UR5e (the older Menagerie revision): Euler, joint damping 200 / 15 N m s/rad, servos with forcerange
# ±150 / ±28 N m: its datasheet 3.14 rad/s takes more torque than the servos have
UR5E_JOINTS = dict(j1='range="-6.28 6.28" damping="200"', j2='range="-3.14 3.14" damping="200"',
                   j3='range="-3.14 3.14" damping="15"')
UR5E_SERVOS = "\n    ".join(f'<position name="a_{j}" joint="{j}" kp="3500" ctrlrange="-7 7" forcerange="-{t} {t}"/>'
                           for j, t in (("j1", 150), ("j2", 150), ("j3", 28)))


def _ur5e_like() -> str:
    return arm(UR5E_JOINTS, UR5E_SERVOS).replace('integrator="implicitfast"', 'integrator="Euler"')


def _random_states(model, dq_max: np.ndarray, seed: int, count: int = 400):
    """``count`` random states of the 3-joint arm, each in the same (reused) MjData after ``mj_forward``:
    positions uniform over the joint ranges, velocities a random vertex of the ``dq_max`` box (where damping
    and Coriolis peak). Read each before taking the next."""
    import mujoco

    data = mujoco.MjData(model)
    rng = np.random.default_rng(seed)
    for _ in range(count):
        data.qpos[:3] = rng.uniform(model.jnt_range[:3, 0], model.jnt_range[:3, 1])
        data.qvel[:3] = dq_max * rng.choice([-1.0, 1.0], 3)
        mujoco.mj_forward(model, data)
        yield data


def test_suggest_limits_says_which_velocity_the_actuators_hold(tmp_path):
    """Each lowered dq_max leaves a quarter of the torque limit at every one of 400 fresh random states
    (an independent recount of |bias - passive| + frictionloss); j1 turns about the vertical, so only
    damping (and a little Coriolis) loads it: (0.75 * 150) / 200 = 0.5625 rad/s at most."""

    from safe_joints import max_wbar

    env = reach(tmp_path, _ur5e_like(), dq_max=0.01, ddq_max=0.1)
    s = suggest_limits(env, 3.14)
    assert s.names == tuple(ARM_JOINTS) and s.lowered.tolist() == [0, 1, 2]
    assert s.reason[0] == "damping"
    assert 0.45 <= s.dq_max[0] <= 0.5625
    np.testing.assert_array_equal(s.damping, [200.0, 200.0, 15.0])
    np.testing.assert_array_equal(s.torque_limit, [150.0, 150.0, 28.0])
    assert np.all(s.ddq_max > 0) and np.all(s.max_wbar > 0)
    limits = env.unwrapped.joint_limits.replace(dq_max=s.dq_max, ddq_max=s.ddq_max)
    np.testing.assert_allclose(s.max_wbar, max_wbar(limits, s.dt), rtol=1e-12)
    model = env.unwrapped.model
    worst = np.zeros(3)
    for data in _random_states(model, s.dq_max, seed=11):
        drift = np.abs(data.qfrc_bias[:3] - data.qfrc_passive[:3]) + model.dof_frictionloss[:3]
        worst = np.maximum(worst, drift / s.torque_limit)
    assert np.all(worst <= 0.75 * 1.02)
    assert "with damping 200 N·m·s/rad and torque limit ±150 N·m, j1 can hold at most dq_max = " in s.explain(0)


def _worst_need(model, s, seed: int) -> np.ndarray:
    """``(3,)``: over :func:`_random_states` at ``s.dq_max``, the largest torque the limits ``s`` (a
    SuggestedLimits) may ask for, ``|M + diag(c)| ddq_max + |bias - passive| + frictionloss``, as a
    fraction of each torque limit."""
    import mujoco

    from safe_joints import implicit_diagonal

    c = implicit_diagonal(model)[:3]
    worst = np.zeros(3)
    for data in _random_states(model, s.dq_max, seed=seed):
        full = np.zeros((model.nv, model.nv))
        mujoco.mj_fullM(model, data, full)
        need = np.abs(full[:3, :3] + np.diag(c)) @ s.ddq_max
        need += np.abs(data.qfrc_bias[:3] - data.qfrc_passive[:3]) + model.dof_frictionloss[:3]
        worst = np.maximum(worst, need / s.torque_limit)
    return worst


def test_suggested_accelerations_use_the_reserve_and_are_delivered(tmp_path):
    """The reserve is what the velocity limit leaves to accelerate with, not torque kept unused: where the
    torque limits (not the velocity cap) set ddq_max, the worst of 400 fresh states (an independent recount,
    |M + diag(c)| ddq_max + |bias - passive| + frictionloss) needs at least 85 % of a joint's torque limit
    (with the reserve kept unused, as before, at most 75 %) and never more than all of it; a random policy at
    those limits saturates nothing."""
    # dt = 8 ms: short enough that the torque limits, not the velocity cap 0.75 dq_max / dt, bound ddq_max
    probe = reach(tmp_path, arm(IIWA_JOINTS, IIWA_SERVOS), dq_max=DQ_MAX, ddq_max=1.0, torque_limits=IIWA_TORQUES,
                  frame_skip=4)
    s = suggest_limits(probe)
    assert s.reserve == 0.25 and s.reason == ("force limit",) * 3
    assert np.all(s.ddq_max < 0.75 * s.dq_max / s.dt)
    env = reach(tmp_path, arm(IIWA_JOINTS, IIWA_SERVOS), dq_max=s.dq_max, ddq_max=s.ddq_max,
                torque_limits=IIWA_TORQUES, frame_skip=4)
    worst = _worst_need(env.unwrapped.model, s, seed=5)
    # 10 % of the torque limit kept unused (SEARCH_RESERVE): on this arm the search finds the worst state
    assert 0.85 <= worst.max() <= 0.905 and np.all(worst <= 1.0)
    rec = SubstepRecorder(env, list(IIWA_JOINTS), s.dq_max)
    assert rollout(SafeJointsWrapper(env), rec, 200) == (0, 0)
    # a joint whose velocity the reserve (damping) binds accelerates with the rest of its reserve: at dt = 2 ms
    # the torque limits, not the velocity cap, bound the UR5e-like arm's ddq_max
    s = suggest_limits(reach(tmp_path, _ur5e_like(), dq_max=0.01, ddq_max=0.1, frame_skip=1), 3.14)
    assert s.reason == ("damping",) * 3 and np.all(s.ddq_max < 0.75 * s.dq_max / s.dt)
    env = reach(tmp_path, _ur5e_like(), dq_max=s.dq_max, ddq_max=s.ddq_max, frame_skip=1)
    worst = _worst_need(env.unwrapped.model, s, seed=6)
    assert worst.max() >= 0.85 and np.all(worst <= 1.0)  # (with the whole reserve unused: about 0.75)


def test_an_env_at_limits_its_actuators_cannot_hold_says_what_to_pass(tmp_path):
    """The refusal that said "tau_max[1] must exceed the drift ..." now names each joint's largest
    dq_max and why; at those limits the env builds and the wrapper holds them."""
    with pytest.raises(ParameterError, match=esc("dq_max must be at most what the actuators can hold: with damping 200 "
                                                 "N·m·s/rad and torque limit ±150 N·m, j1 can hold at most dq_max = ")):
        reach(tmp_path, _ur5e_like(), dq_max=3.14)
    s = suggest_limits(reach(tmp_path, _ur5e_like(), dq_max=0.01, ddq_max=0.1), 3.14)
    env = reach(tmp_path, _ur5e_like(), dq_max=s.dq_max)
    wrapped = SafeJointsWrapper(env)
    rec = SubstepRecorder(env, ARM_JOINTS, s.dq_max)
    assert rollout(wrapped, rec, 200) == (0, 0)


def test_suggest_limits_keeps_limits_that_hold_and_needs_torque_limits(tmp_path):
    env = reach(tmp_path, arm(GEN3_JOINTS, GEN3_SERVOS), dq_max=DQ_MAX)
    s = suggest_limits(env)  # the env's own dq_max
    np.testing.assert_array_equal(s.dq_max, [DQ_MAX] * 3)
    assert s.reason == ("force limit",) * 3 and s.lowered.size == 0
    assert "j1 holds dq_max = 2 rad/s" in s.explain(0)
    plain = write_env(tmp_path, arm(IIWA_JOINTS, IIWA_SERVOS), name="iiwa.xml")
    with pytest.raises(UnsupportedEnvError, match=esc("the actuator of joint 'j1' must have a torque limit to find the "
                                                      "velocities it can hold: it has none in the model")):
        suggest_limits(plain, DQ_MAX)
    assert suggest_limits(plain, DQ_MAX, torque_limits=IIWA_TORQUES).lowered.size == 0
    from safe_joints import LimitsError

    with pytest.raises(LimitsError, match=esc("dq_max must be given (rad/s, scalar or per joint) when the env provides "
                                              "no joint_limits. Got: None")):
        suggest_limits(plain)


def test_a_joint_that_cannot_hold_itself_at_rest_gets_0_and_leaves_the_others_theirs(tmp_path):
    """j2's ±5 N·m motor needs about 4.3 N·m for gravity alone (more than 75 % of it): it can hold no
    velocity with a quarter of its torque left, which slowing the other joints cannot change, so j1 and j3
    keep the velocities they hold on their own (they were dragged to about 0.5 % of the given dq_max), and
    the explanation names the reserve that would do. With a smaller reserve j2 holds a velocity too."""
    motors = MOTORS.replace('joint="j2" ctrlrange="-40 40"', 'joint="j2" ctrlrange="-5 5"')
    assert motors != MOTORS
    plain = write_env(tmp_path, arm(IIWA_JOINTS, motors), name="weak.xml")
    s = suggest_limits(plain, DQ_MAX)
    assert s.dq_max[1] == 0.0 and s.reason[1] == "gravity"
    assert s.dq_max[0] >= 0.5 * DQ_MAX and s.dq_max[2] >= 0.5 * DQ_MAX
    assert 0.75 * 5.0 < s.rest_load[1] < 5.0
    assert s.explain(1) == (f"j2 cannot hold itself even at rest with 25% of its torque left to accelerate: gravity "
                            f"and friction need up to {s.rest_load[1]:.4g} of its ±5 N·m; pass reserve < "
                            f"{(5.0 - s.rest_load[1]) / 5.0:.3f} (or a larger torque limit)")
    looser = suggest_limits(plain, DQ_MAX, reserve=0.5 * (5.0 - s.rest_load[1]) / 5.0)
    assert looser.dq_max[1] > 0.0
