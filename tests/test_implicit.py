"""The integrator's implicit term beyond its diagonal (safe_joints.engine.implicit): MuJoCo's ``implicit``
integrator (Coriolis terms in ``qDeriv``) and a tendon gripper whose force depends on velocity on the arm's
tree (``implicit`` and ``implicitfast``).

* ``velocity_matrix`` is what ``mj_step`` applies: ``(qvel' - qvel) / h = (M + velocity_matrix)^-1 f``;
* the wrapper realises the commanded acceleration exactly (1e-9 rad/s²) on every substep where no actuator
  limit binds, for motors and position servos, with and without the gripper (and with the gripper's fingers
  coupled by an equality and held by dof friction, the constrained path; and an xArm7-like finger linkage),
  on the wholly compiled step and on the Python path, in acceleration and native mode;
* what was refused is supported, and what still cannot be is a typed error.

The realised accelerations are the controller's own per-substep state log (compiled path: written by the
compiled loop; Python path: by its ``end_substep``), differenced; native mode is checked against MuJoCo's
``mj_step`` on a copy. The models are written here.
"""

from __future__ import annotations

import copy

import mujoco
import numpy as np
import pytest
from wrapped_envs import NoOpHook, write_env

from safe_joints import SafeJointsWrapper, UnsupportedEnvError, select_joints
from safe_joints.engine.actuators import implicit_diagonal
from safe_joints.engine.implicit import velocity_matrix

ACCEL_TOL = 1e-9  # rad/s²
DQ_MAX = 2.0
JOINTS = ["yaw", "shoulder", "elbow"]
ACTUATORS = {
    "motor": '<motor name="a_{j}" joint="{j}" gear="2" ctrlrange="-20 20"/>',
    # Panda-like affine servos (<general> with kp, kv), forcerange the torque limit
    "position": '<general name="a_{j}" joint="{j}" biastype="affine" gainprm="600" biasprm="0 -600 -60" '
                'ctrlrange="-3 3" forcerange="-45 45"/>',
}
# Two slide fingers coupled by a fixed tendon, one gripper actuator on it whose force depends on the
# tendon's velocity (Panda's and xArm7's kind). The tendon pulls the fingers unequally (coefficients 0.5 and
# 0.3): a symmetric tendon's forces on the two fingers cancel on the palm, and its velocity term would not reach
# the arm at all; optionally the fingers coupled by an equality and held by
# dof friction (Panda couples them so), which puts the tree dofs under constraints at every substep.
GRIPPER = dict(
    child="""<body name="palm" pos="0.25 0 0">
          <geom type="box" size="0.02 0.04 0.02" mass="0.2" contype="0" conaffinity="0"/>
          <body name="left" pos="0.03 0.02 0">
            <joint name="left" type="slide" axis="0 1 0" range="0 0.04" damping="0.3" {finger}/>
            <geom type="box" size="0.02 0.005 0.01" mass="0.03" contype="0" conaffinity="0"/>
          </body>
          <body name="right" pos="0.03 -0.02 0">
            <joint name="right" type="slide" axis="0 -1 0" range="0 0.04" damping="0.3" {finger}/>
            <geom type="box" size="0.02 0.005 0.01" mass="0.08" contype="0" conaffinity="0"/>
          </body>
        </body>""",
    tendon='<fixed name="split"><joint joint="left" coef="0.5"/><joint joint="right" coef="0.3"/></fixed>',
    actuator='<general name="gripper" tendon="split" biastype="affine" gainprm="100" biasprm="0 -100 -10" '
             'ctrlrange="0.005 0.035" forcerange="-8 8"/>',
)
# MuJoCo quirk: its constraint solver stops at opt.tolerance (1e-8 by default, relative), and the acceleration it
# realises then differs from the exact solution that the inverse dynamics cancels by up to ~1e-4 rad/s² here (in
# about one substep of 1,500); a tight tolerance makes the forward solution exact.
LINKED = dict(finger='frictionloss="0.2"', option='tolerance="1e-14" iterations="1000" ls_tolerance="1e-8"',
              equality='<joint joint1="left" joint2="right" solimp="0.95 0.99 0.001" solref="0.005 1"/>')


def arm_xml(integrator="implicit", actuator="position", gripper=False, linked=False, option=""):
    """A 3-joint spatial arm (base yaw, shoulder and elbow pitch) under gravity, damped, with armature."""
    acts = "\n    ".join(ACTUATORS[actuator].format(j=j) for j in JOINTS)
    extra = LINKED if linked else dict(finger="", equality="", option="")
    child = GRIPPER["child"].format(finger=extra["finger"]) if gripper else ""
    return f"""<mujoco model="spatial_arm">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" integrator="{integrator}" gravity="0 0 -9.81" {option} {extra["option"]}/>
  <worldbody>
    <body name="base" pos="0 0 0.1">
      <joint name="yaw" type="hinge" axis="0 0 1" range="-2.5 2.5" damping="1" armature="0.05"/>
      <geom type="cylinder" size="0.04 0.05" mass="2" contype="0" conaffinity="0"/>
      <body name="upper" pos="0 0 0.05">
        <joint name="shoulder" type="hinge" axis="0 1 0" range="-1.5 1.5" damping="1" armature="0.05"/>
        <geom type="capsule" fromto="0 0 0 0.3 0 0.05" size="0.03" mass="1.5" contype="0" conaffinity="0"/>
        <body name="fore" pos="0.3 0 0.05">
          <joint name="elbow" type="hinge" axis="0 1 0" range="-2 2" damping="0.5" armature="0.02"/>
          <geom type="capsule" fromto="0 0 0 0.25 0.03 0" size="0.025" mass="0.8" contype="0" conaffinity="0"/>
          {child}
        </body>
      </body>
    </body>
  </worldbody>
  <tendon>{GRIPPER["tendon"] if gripper else ""}</tendon>
  <equality>{extra["equality"]}</equality>
  <actuator>
    {acts}
    {GRIPPER["actuator"] if gripper else ""}
  </actuator>
</mujoco>"""


def _random_state(m, d, rng):
    """Positions in the joint ranges, velocities up to ``DQ_MAX`` (the fingers' up to 0.1 m/s, at which the
    gripper's force stays inside its forcerange most of the time), controls in their ranges."""
    d.qpos[:] = rng.uniform(m.jnt_range[:, 0], m.jnt_range[:, 1])
    d.qvel[:] = rng.uniform(-1.0, 1.0, m.nv) * np.where(m.jnt_type == mujoco.mjtJoint.mjJNT_SLIDE, 0.1, DQ_MAX)
    d.ctrl[:] = rng.uniform(m.actuator_ctrlrange[:, 0], m.actuator_ctrlrange[:, 1])


# ------------------------------ the implicit term, measured from mj_step
FLUID = 'density="1000" viscosity="1"'


@pytest.mark.parametrize(("integrator", "gripper", "option"), [
    ("implicit", False, ""), ("implicit", True, ""), ("implicitfast", True, ""), ("implicitfast", True, FLUID)])
def test_velocity_matrix_is_what_mj_step_applies(integrator, gripper, option):
    """At 100 random states: (qvel' - qvel) / h of one mj_step = (M + velocity_matrix)^-1 (qfrc_smooth +
    qfrc_constraint) to 1e-9. Where the term has more than implicit_diagonal (implicit's Coriolis terms, fluid
    forces) it changes the acceleration by far more than that: what the diagonal alone would get wrong."""
    m = mujoco.MjModel.from_xml_string(arm_xml(integrator, gripper=gripper, option=option))
    d = mujoco.MjData(m)
    full = np.zeros((m.nv, m.nv))
    rng = np.random.default_rng(0)
    beyond = 0.0
    for _ in range(100):
        _random_state(m, d, rng)
        d.ctrl[:3] = d.qpos[:3] + 0.1 * d.qvel[:3]  # servo forces near 0, inside forcerange (kv 60 not dropped)
        mujoco.mj_forward(m, d)
        f = d.qfrc_smooth + d.qfrc_constraint
        mujoco.mj_fullM(m, d, full)
        V = velocity_matrix(m, d)
        diagonal = np.linalg.solve(full + np.diag(implicit_diagonal(m)), f)
        qvel = d.qvel.copy()
        mujoco.mj_step(m, d)
        realised = (d.qvel - qvel) / m.opt.timestep
        np.testing.assert_allclose(realised, np.linalg.solve(full + V, f), rtol=0, atol=1e-9)
        beyond = max(beyond, float(np.abs(realised - diagonal).max()))
    # MuJoCo quirk (4.2, measured): tendon actuators' velocity terms (and tendon damping) are integrated
    # explicitly, not in qDeriv, so under implicitfast the tendon gripper leaves the term diagonal
    assert (beyond > 1e-4) == (integrator == "implicit" or option == FLUID)


# ------------------------------ realised acceleration through the wrapper
def _rollout(wrapped, steps, seed, action="acceleration"):
    """Per-step ``(error, saturated)``: max |realised - info["acceleration"]| over the step's substeps, the
    realised ones from the controller's state log."""
    m, d = wrapped.loop.model, wrapped.loop.data
    dofs, h, log = wrapped.selection.dof_adr, m.opt.timestep, wrapped.controller
    rng = np.random.default_rng(seed)
    wrapped.reset(seed=seed)
    errors, saturated = [], []
    for _ in range(steps):
        dq0 = d.qvel[dofs].copy()
        _, _, terminated, truncated, info = wrapped.step(rng.uniform(wrapped.action_space.low,
                                                                     wrapped.action_space.high))
        realised = np.diff(np.vstack([dq0, log.dq_log]), axis=0) / h
        errors.append(float(np.abs(realised - info["acceleration"]).max()))
        saturated.append(info["saturated"])
        if terminated or truncated:
            wrapped.reset()
    return np.array(errors), np.array(saturated)


CASES = [("implicit", "motor", "none"), ("implicit", "position", "none"), ("implicit", "motor", "gripper"),
         ("implicit", "position", "gripper"), ("implicit", "position", "linked"),
         ("implicitfast", "position", "gripper"), ("implicitfast", "motor", "linked")]


@pytest.mark.parametrize("path", ["compiled", "python"])
@pytest.mark.parametrize(("integrator", "actuator", "gripper"), CASES)
def test_realised_acceleration_is_the_command(tmp_path, integrator, actuator, gripper, path):
    """300 random steps (the gripper's control random too): on every substep of every step where no actuator
    limit bound, the realised acceleration of the arm's joints is the commanded one to 1e-9 rad/s²."""
    xml = arm_xml(integrator, actuator, gripper != "none", gripper == "linked")
    wrapped = SafeJointsWrapper(write_env(tmp_path, xml, frame_skip=5), dq_max=DQ_MAX, joints=JOINTS)
    assert wrapped.loop.integrator == integrator and wrapped.selection.velocity_coupled
    if path == "python":
        wrapped.loop.add(NoOpHook())
    errors, saturated = _rollout(wrapped, 300, seed=1)
    assert (~saturated).mean() > 0.9
    assert errors[~saturated].max() < ACCEL_TOL
    assert wrapped.loop.compiled_steps == (300 if path == "compiled" else 0)


def _mj_step_accel(env, ctrl):
    """MuJoCo's own realised acceleration of every dof for controls ``ctrl`` at the env's state: one
    ``mj_step`` of a copy (limits disabled: the free-space acceleration the native conversion predicts)."""
    m = copy.deepcopy(env.unwrapped.model)
    m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_LIMIT)
    d = mujoco.MjData(m)
    src = env.unwrapped.data
    d.qpos[:], d.qvel[:], d.ctrl[:] = src.qpos, src.qvel, ctrl
    mujoco.mj_step(m, d)
    return (d.qvel - src.qvel) / m.opt.timestep


def _holding_controls(env, actuator, rng):
    """Controls of the arm's actuators near those that hold it at its state (small accelerations, inside the
    bounds): ``load / gear`` for the motors (gear 2), ``q + (kv dq + load) / kp`` for the servos (kp 600, kv 60),
    ``load = qfrc_bias - qfrc_passive`` of a copy of the state."""
    m, d = env.unwrapped.model, mujoco.MjData(env.unwrapped.model)
    d.qpos[:], d.qvel[:] = env.unwrapped.data.qpos, env.unwrapped.data.qvel
    mujoco.mj_forward(m, d)
    load = (d.qfrc_bias - d.qfrc_passive)[:3]
    if actuator == "motor":
        return load / 2.0 + rng.uniform(-0.02, 0.02, 3)
    return d.qpos[:3] + (60.0 * d.qvel[:3] + load) / 600.0 + rng.uniform(-2e-4, 2e-4, 3)


@pytest.mark.parametrize(("integrator", "actuator"), [("implicit", "position"), ("implicit", "motor"),
                                                     ("implicitfast", "position")])
def test_native_accelerations_are_mujocos_own(tmp_path, integrator, actuator):
    """action="native" with the tendon gripper: for controls the bounds leave unchanged, info["acceleration"]
    (the compiled native conversion) equals MuJoCo's realised acceleration of the arm for those controls
    (1e-9), and the step then realises it."""
    env = write_env(tmp_path, arm_xml(integrator, actuator, gripper=True), frame_skip=5)
    wrapped = SafeJointsWrapper(env, dq_max=DQ_MAX, joints=JOINTS, action="native")
    m, d = env.unwrapped.model, env.unwrapped.data
    wrapped.reset(seed=2)
    rng = np.random.default_rng(2)
    dofs, acts = wrapped.selection.dof_adr, wrapped.selection.actuator_ids
    compared = 0
    for _ in range(100):
        ctrl = rng.uniform(m.actuator_ctrlrange[:, 0], m.actuator_ctrlrange[:, 1])
        ctrl[acts] = _holding_controls(env, actuator, rng)
        expected = _mj_step_accel(env, ctrl)[dofs]
        dq0 = d.qvel[dofs].copy()
        _, _, _, _, info = wrapped.step(ctrl)
        if info["intervention"] == 0.0 and not info["saturated"]:
            compared += 1
            np.testing.assert_allclose(info["acceleration"], expected, rtol=0, atol=ACCEL_TOL)
            realised = np.diff(np.vstack([dq0, wrapped.controller.dq_log]), axis=0) / m.opt.timestep
            np.testing.assert_allclose(realised, np.broadcast_to(expected, realised.shape), rtol=0, atol=ACCEL_TOL)
    assert compared > 30 and wrapped.loop.compiled_steps == 100


def test_compiled_step_matches_the_python_path(tmp_path):
    """implicit, servos, the linked gripper: the wholly compiled step and the Python path (``loop.compiled =
    False``) give the same trajectory and info over 200 steps, in native mode (to 1e-12)."""
    xml = arm_xml("implicit", "position", gripper=True, linked=True)
    fast = SafeJointsWrapper(write_env(tmp_path, xml, "fast.xml", frame_skip=5), dq_max=DQ_MAX, joints=JOINTS,
                             action="native")
    slow = SafeJointsWrapper(write_env(tmp_path, xml, "slow.xml", frame_skip=5), dq_max=DQ_MAX, joints=JOINTS,
                             action="native")
    slow.loop.compiled = False
    rng = np.random.default_rng(4)
    fast.reset(seed=4)
    slow.reset(seed=4)
    for _ in range(200):
        action = rng.uniform(fast.action_space.low, fast.action_space.high)
        out_f, out_s = fast.step(action), slow.step(action)
        np.testing.assert_allclose(out_f[0], out_s[0], rtol=0, atol=1e-12)
        for key in ("acceleration", "acc_bounds", "intervention"):
            np.testing.assert_allclose(out_f[4][key], out_s[4][key], rtol=0, atol=1e-12, err_msg=key)
        assert out_f[4]["saturated"] == out_s[4]["saturated"]
    assert fast.loop.compiled_steps == 200 and slow.loop.compiled_steps == 0


# A gripper linkage like xArm7's (the published inertias of its knuckles and fingers): on each side a driver
# joint, a follower finger on it and an inner knuckle closing the loop through a connect equality, every joint
# with frictionloss 1 N m on inertias of 1e-5 kg m². Newton's steps on the tree dofs' equations stall at the
# friction's kinks against the stiff equalities there (without the restart from a forward solve, the arm's
# acceleration was off by up to 3.8 rad/s² in 4 of these 300 steps). The solver's tolerance is tight (see LINKED).
_SIDE = """<body name="{s}_outer" pos="0 {y} 0.03">
            <inertial pos="0 {y2} 0.015" mass="0.034" diaginertia="1.9e-05 1.8e-05 1.9e-06"/>
            <joint name="{s}_driver" axis="{ax} 0 0" range="0 0.85" armature="0.005" damping="0.1" frictionloss="1"/>
            <body name="{s}_finger" pos="0 {y} 0.042">
              <inertial pos="0 {y4} 0.029" mass="0.048" diaginertia="1.9e-05 1.7e-05 3.6e-06"/>
              <joint name="{s}_follower" axis="{axm} 0 0" range="0 0.85" frictionloss="1"/>
            </body>
          </body>
          <body name="{s}_inner" pos="0 {yi} 0.045">
            <inertial pos="0 {y2} 0.026" mass="0.023" diaginertia="8.3e-06 6.1e-06 2.8e-06"/>
            <joint name="{s}_spring" axis="{ax} 0 0" range="0 0.85" stiffness="0.05" springref="2.62" damping="0.00125"
              frictionloss="1"/>
          </body>"""
_SIDES = (_SIDE.format(s="l", y="0.035", y2="0.02", y4="-0.016", ax="1", axm="-1", yi="0.02")
          + _SIDE.format(s="r", y="-0.035", y2="-0.02", y4="0.016", ax="-1", axm="1", yi="-0.02"))


def linkage_xml(integrator):
    servo = '<general name="a_{j}" joint="{j}" biastype="affine" gainprm="1000" biasprm="0 -1000 -100" ' \
            'ctrlrange="{r}" forcerange="-50 50"/>'
    ranges = (("yaw", "-2.5 2.5"), ("shoulder", "-1.5 1.5"), ("wrist", "-2 2"))
    servos = "".join(servo.format(j=j, r=r) for j, r in ranges)
    return f"""<mujoco><compiler angle="radian" autolimits="true"/>
<option timestep="0.002" integrator="{integrator}" {LINKED["option"]}/>
<default><joint type="hinge"/></default>
<worldbody><body name="base" pos="0 0 0.1">
  <joint name="yaw" axis="0 0 1" range="-2.5 2.5" damping="5" armature="0.1" frictionloss="1"/>
  <geom type="cylinder" size="0.04 0.05" mass="2" contype="0" conaffinity="0"/>
  <body name="upper" pos="0 0 0.05">
    <joint name="shoulder" axis="0 1 0" range="-1.5 1.5" damping="5" armature="0.1" frictionloss="1"/>
    <geom type="capsule" fromto="0 0 0 0.3 0 0.05" size="0.03" mass="1.5" contype="0" conaffinity="0"/>
    <body name="hand" pos="0.3 0 0.05">
      <joint name="wrist" axis="1 0 0" range="-2 2" damping="2" armature="0.1" frictionloss="1"/>
      <geom type="box" size="0.03 0.03 0.02" mass="0.5" contype="0" conaffinity="0"/>
      {_SIDES}
    </body>
  </body>
</body></worldbody>
<tendon><fixed name="split"><joint joint="l_driver" coef="0.5"/><joint joint="r_driver" coef="0.5"/></fixed></tendon>
<equality>
  <connect anchor="0 -0.015 0.015" body1="l_finger" body2="l_inner" solref="0.005 1"/>
  <connect anchor="0 0.015 0.015" body1="r_finger" body2="r_inner" solref="0.005 1"/>
</equality>
<actuator>{servos}
  <general name="gripper" tendon="split" biastype="affine" gainprm="0.333" biasprm="0 -100 -10" ctrlrange="0 255"
    forcerange="-50 50"/>
</actuator></mujoco>"""


@pytest.mark.parametrize("integrator", ["implicitfast", "implicit"])
def test_a_gripper_linkage_under_constraints_is_exact(tmp_path, integrator):
    """The xArm7-like linkage under its equalities and dof friction at every substep, the gripper's control
    random: 300 steps, the arm's realised acceleration is the commanded one to 1e-9 on every one."""
    wrapped = SafeJointsWrapper(write_env(tmp_path, linkage_xml(integrator), frame_skip=5), dq_max=0.5,
                                joints=["yaw", "shoulder", "wrist"])
    assert wrapped.selection.tree_dofs.size == 6
    errors, saturated = _rollout(wrapped, 300, seed=0)
    assert not saturated.any()
    assert errors.max() < ACCEL_TOL


# ------------------------------ what is supported, what is refused
def test_the_diagonal_stays_where_it_is_all():
    """implicitfast without the gripper: nothing beyond the diagonal, the inverse dynamics' fast path."""
    m = mujoco.MjModel.from_xml_string(arm_xml("implicitfast"))
    assert not select_joints(m).velocity_coupled
    assert select_joints(mujoco.MjModel.from_xml_string(arm_xml("implicit"))).velocity_coupled


def test_fluid_forces_under_implicitfast_are_evaluated(tmp_path):
    """Fluid forces (refused under implicitfast before): their velocity derivative is evaluated too."""
    xml = arm_xml("implicitfast", option='density="1.2" viscosity="0.00002"')
    assert select_joints(mujoco.MjModel.from_xml_string(xml)).velocity_coupled
    wrapped = SafeJointsWrapper(write_env(tmp_path, xml, frame_skip=5), dq_max=DQ_MAX)
    errors, saturated = _rollout(wrapped, 100, seed=3)
    assert errors[~saturated].max() < ACCEL_TOL


def test_a_velocity_dependent_tendon_to_another_tree_is_refused():
    """A damped tendon from a finger to a free-standing slider (another kinematic tree) would couple the two
    trees through the implicit term: a typed error naming the tendon."""
    xml = arm_xml("implicitfast", gripper=True).replace(
        "</worldbody>", '<body name="slider" pos="1 0 0"><joint name="slider" type="slide" axis="1 0 0"/>'
        '<geom type="box" size="0.05 0.05 0.05" mass="1" contype="0" conaffinity="0"/></body></worldbody>').replace(
        "<tendon>", '<tendon><fixed name="tie" damping="1"><joint joint="left" coef="1"/>'
        '<joint joint="slider" coef="1"/></fixed>')
    with pytest.raises(UnsupportedEnvError, match=r"velocity-dependent forces on the controlled joints' trees must "
                       r"act within those trees .* Got: tendon 'tie' also moves dof 5"):
        select_joints(mujoco.MjModel.from_xml_string(xml), JOINTS)


FINGERS = """<body name="palm" pos="0.25 0 0">
  <geom type="box" size="0.02 0.04 0.02" mass="0.1" contype="0" conaffinity="0"/>
  <body name="left" pos="0.03 0 0.02"><joint name="left" type="slide" axis="0 0 1" range="-0.04 0.04" damping="0.5"/>
  <geom type="box" size="0.02 0.005 0.01" mass="0.05" contype="0" conaffinity="0"/></body>
  <body name="right" pos="0.03 0 -0.02"><joint name="right" type="slide" axis="1 0 0" range="-0.04 0.04" damping="0.5"/>
  <geom type="box" size="0.02 0.005 0.01" mass="0.05" contype="0" conaffinity="0"/></body></body>"""
FINGER_SERVOS = ('<position name="s_left" joint="left" kp="50" kv="5" ctrlrange="-0.04 0.04" forcerange="-0.3 0.3"/>'
                 '<position name="s_right" joint="right" kp="50" kv="5" ctrlrange="-0.04 0.04" forcerange="-0.3 0.3"/>')


@pytest.mark.parametrize("integrator", ["implicitfast", "implicit"])
def test_clamped_finger_servos_on_the_tree_are_exact(tmp_path, integrator):
    """Pass-through joint servos with kv whose forcerange clamps (fingers on the forearm): MuJoCo drops their
    kv from qDeriv while clamped, so under implicitfast too the implicit term is evaluated at every substep
    (before, it was held constant: commands missed by up to 4 rad/s², 127 violating substeps pushing to
    the limits with no saturation counted)."""
    from servo_models import arm_xml as servo_arm_xml
    from wrapped_envs import SubstepRecorder

    xml = servo_arm_xml(integrator=integrator, actuator="position", child=FINGERS, extra_actuators=FINGER_SERVOS)
    env = write_env(tmp_path, xml, frame_skip=10)
    wrapped = SafeJointsWrapper(env, dq_max=3.0, joints=["shoulder", "elbow"])
    assert wrapped.selection.velocity_coupled
    recorder = SubstepRecorder(env, ("shoulder", "elbow"), 3.0)
    rng = np.random.default_rng(0)
    wrapped.reset(seed=0)
    worst = 0.0
    for step in range(300):
        recorder.clear()
        # the first 100 steps random, then both arm joints pushed toward their upper limits
        arm = rng.uniform(-1, 1, 2) if step < 100 else np.ones(2)
        _, _, terminated, truncated, info = wrapped.step(np.concatenate([arm, rng.uniform(-1, 1, 2)]))
        assert not info["saturated"] and info["unrealised_substeps"] == 0
        worst = max(worst, float(np.abs(np.array(recorder.accel) - info["acceleration"]).max()))
        if terminated or truncated:
            wrapped.reset()
    assert worst < 1e-9
    assert recorder.violations() == 0
