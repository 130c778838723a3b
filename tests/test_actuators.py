"""safe_joints.engine.actuators against MuJoCo itself: the force law, its torque interval and inverse at random
states, the implicit term each integrator applies (measured from mj_step), and the typed refusals of
actuators that cannot be inverted per substep.

Everything is compared with what MuJoCo computes (``qfrc_actuator`` after ``mj_forward``, the velocity
change of ``mj_step``), not with a second copy of the formulas.
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from helpers import esc
from servo_models import ACTUATORS, FINGER_SERVOS, FINGERS, GRASP_MOTOR, GRASP_TENDON, arm_xml, model

from safe_joints import UnsupportedEnvError, select_joints
from safe_joints.engine.actuators import control_for_torque, implicit_diagonal, joint_torque, torque_interval

KINDS = sorted(ACTUATORS)
# Joint features that change the actuator torque: actuatorfrcrange clamps it, actuatorgravcomp adds to it.
FEATURES = {
    "plain": dict(),
    "actfrcrange": dict(joint='actuatorfrcrange="-9 9"'),
    "actgravcomp": dict(joint='actuatorgravcomp="true"', body='gravcomp="1"'),
}


def _random_state(m, d, rng):
    d.qpos[:] = rng.uniform(-1.4, 1.4, m.nq)
    d.qvel[:] = rng.uniform(-3, 3, m.nv)
    d.ctrl[:] = rng.uniform(m.actuator_ctrlrange[:, 0] - 0.5, m.actuator_ctrlrange[:, 1] + 0.5)


@pytest.mark.parametrize("feature", sorted(FEATURES))
@pytest.mark.parametrize("kind", KINDS)
def test_joint_torque_is_qfrc_actuator(kind, feature):
    """joint_torque(ctrl, q, dq) equals MuJoCo's qfrc_actuator at 300 random states and controls (inside
    and beyond ctrlrange, so every clamp is exercised)."""
    m = model(arm_xml(actuator=kind, **FEATURES[feature]))
    d = mujoco.MjData(m)
    am = select_joints(m).actuators
    rng = np.random.default_rng(0)
    for _ in range(300):
        _random_state(m, d, rng)
        mujoco.mj_forward(m, d)
        for i in range(am.n):
            dof = am.dofs[i]
            tau = joint_torque(am, i, d.ctrl[am.ids[i]], d.qpos[dof], d.qvel[dof], d.qfrc_gravcomp[dof])
            assert tau == pytest.approx(d.qfrc_actuator[dof], rel=1e-12, abs=1e-12)


@pytest.mark.parametrize("feature", sorted(FEATURES))
@pytest.mark.parametrize("kind", KINDS)
def test_torque_interval_and_inverse(kind, feature):
    """At 100 random states: the torques MuJoCo produces over a fine grid of the control range span
    exactly torque_interval; control_for_torque of a torque inside it gives a control that MuJoCo
    turns into that torque (1e-9), and of a torque outside it the nearest end, flagged saturated."""
    m = model(arm_xml(actuator=kind, **FEATURES[feature]))
    d = mujoco.MjData(m)
    am = select_joints(m).actuators
    rng = np.random.default_rng(1)
    grid = np.linspace(0.0, 1.0, 201)
    for _ in range(100):
        _random_state(m, d, rng)
        for i in range(am.n):
            a, dof = am.ids[i], am.dofs[i]
            lo_c, hi_c = m.actuator_ctrlrange[a]
            seen = []
            for u in lo_c + grid * (hi_c - lo_c):
                d.ctrl[a] = u
                mujoco.mj_forward(m, d)
                seen.append(d.qfrc_actuator[dof])
            q, dq, gc = d.qpos[dof], d.qvel[dof], d.qfrc_gravcomp[dof]
            lo, hi = torque_interval(am, i, q, dq, gc)
            assert lo == pytest.approx(min(seen), abs=1e-9) and hi == pytest.approx(max(seen), abs=1e-9)
            for tau in (lo + rng.uniform() * (hi - lo), lo - 1.0, hi + 1.0):
                u, saturated = control_for_torque(am, i, tau, q, dq, gc)
                assert saturated == (not lo <= tau <= hi)
                d.ctrl[a] = u
                mujoco.mj_forward(m, d)
                assert d.qfrc_actuator[dof] == pytest.approx(min(max(tau, lo), hi), abs=1e-9)


def test_dampratio_is_compiled_into_kv():
    """MuJoCo's compiler turns <position dampratio=...> into a negative biasprm[2] (= -kv), so the
    actuator model needs no dampratio case: kv = dampratio * 2 sqrt(kp * inertia at qpos0)."""
    m = model(arm_xml(actuator="dampratio"))
    assert np.all(m.actuator_biasprm[:, 2] < 0)
    am = select_joints(m).actuators
    np.testing.assert_array_equal(am.bias_dq, m.actuator_biasprm[:, 2])


# ------------------------------ the implicit term, measured from mj_step
IMPLICIT_CASES = [
    ("Euler", "position", 'damping="2" armature="0.05"', ""),
    ("Euler", "position", 'damping="2"', 'eulerdamp="disable"'),
    ("implicitfast", "position", 'damping="2" armature="0.05"', ""),
    ("implicitfast", "velocity", 'damping="1"', ""),
    ("implicitfast", "general", "", ""),
    ("implicitfast", "position", 'damping="2"', 'damper="disable"'),
    ("implicitfast", "position", 'damping="2"', 'actuation="disable"'),
    ("implicitfast", "position", 'damping="2" actuatorfrcrange="-30 30"', ""),
    ("RK4", "position", 'damping="2"', ""),
]


@pytest.mark.parametrize(("integrator", "kind", "joint", "flag"), IMPLICIT_CASES)
def test_implicit_diagonal_is_what_mj_step_applies(integrator, kind, joint, flag):
    """(dq_after - dq_before) / h of one Euler/implicitfast mj_step equals (M + diag(implicit))^-1 f
    with f = qfrc_smooth + qfrc_constraint of that state, to 1e-9, at 100 random states whose servo
    forces are inside forcerange; when forcerange clamps a servo, its kv share (implicit_kv) drops out,
    as in MuJoCo's mjd_actuator_vel, and (MuJoCo 4.2) so does it when the joint's actuatorfrcrange clamps the
    joint torque. Under RK4 the diagonal is zero (not checked against mj_step)."""
    m = model(arm_xml(integrator=integrator, actuator=kind, joint=joint, flag=flag))
    diag = implicit_diagonal(m)
    if integrator == "RK4":
        assert not diag.any()
        return
    d = mujoco.MjData(m)
    am = select_joints(m).actuators
    full = np.zeros((m.nv, m.nv))
    rng = np.random.default_rng(2)
    clamped_seen = joint_clamped_seen = 0
    for _ in range(100):
        _random_state(m, d, rng)
        mujoco.mj_forward(m, d)
        f = d.qfrc_smooth + d.qfrc_constraint
        mujoco.mj_fullM(m, d, full)
        expected_diag = diag.copy()
        for i in range(am.n):
            force, torque = d.actuator_force[am.ids[i]], d.qfrc_actuator[am.dofs[i]]
            if force <= am.force_low[i] or force >= am.force_high[i]:
                expected_diag[am.dofs[i]] -= am.implicit_kv[i]
                clamped_seen += 1
            elif torque <= am.torque_low[i] or torque >= am.torque_high[i]:
                expected_diag[am.dofs[i]] -= am.implicit_kv[i]
                joint_clamped_seen += 1
        dq0 = d.qvel.copy()
        mujoco.mj_step(m, d)
        realised = (d.qvel - dq0) / m.opt.timestep
        np.testing.assert_allclose(realised, np.linalg.solve(full + np.diag(expected_diag), f), rtol=0, atol=1e-9)
    if kind == "position" and integrator == "implicitfast" and not flag:
        assert clamped_seen > 0  # the clamped case was exercised
    assert (joint_clamped_seen > 0) == ("actuatorfrcrange" in joint)
    h = m.opt.timestep
    if integrator == "Euler":
        assert diag == pytest.approx(0.0 if flag else h * m.dof_damping)


# ------------------------------ refusals
def _selection_error(xml, joints=None):
    with pytest.raises(UnsupportedEnvError) as info:
        select_joints(model(xml), joints)
    return str(info.value)


@pytest.mark.parametrize(("actuator", "message"), [
    ('<intvelocity name="iv" joint="shoulder" kp="50" actrange="-1 1"/>',
     "actuator 'iv' of a controlled joint must have no activation state (dyntype none). Got: dyntype mjDYN_INTEGRATOR"),
    ('<cylinder name="cyl" joint="shoulder"/>',
     "actuator 'cyl' of a controlled joint must have no activation state (dyntype none). Got: dyntype mjDYN_FILTER"),
    ('<general name="fx" joint="shoulder" dyntype="filterexact" dynprm="0.05" ctrlrange="-1 1"/>',
     "actuator 'fx' of a controlled joint must have no activation state (dyntype none). "
     "Got: dyntype mjDYN_FILTEREXACT"),
    ('<muscle name="mus" joint="shoulder" lengthrange="-1 1"/>',
     "actuator 'mus' of a controlled joint must be affine in its control (gaintype fixed, biastype none or "
     "affine). Got: mjGAIN_MUSCLE, mjBIAS_MUSCLE"),
    ('<general name="usr" joint="shoulder" gaintype="user" ctrlrange="-1 1"/>',
     "actuator 'usr' of a controlled joint must be affine in its control (gaintype fixed, biastype none or "
     "affine). Got: mjGAIN_USER, mjBIAS_NONE"),
    ('<general name="aff" joint="shoulder" gaintype="affine" gainprm="1 0 0.5" ctrlrange="-1 1"/>',
     "actuator 'aff' of a controlled joint must be affine in its control (gaintype fixed, biastype none or "
     "affine). Got: mjGAIN_AFFINE, mjBIAS_NONE"),
])
def test_unsupported_actuator_on_a_controlled_joint(actuator, message):
    xml = arm_xml().replace(ACTUATORS["position"].format(j="shoulder"), actuator)
    assert _selection_error(xml) == message


def test_tendon_actuator_on_a_controlled_joint():
    """A tendon motor that also pulls on the arm's joints would fight the inverse dynamics."""
    tendon = '<fixed name="both"><joint joint="shoulder" coef="1"/><joint joint="elbow" coef="-1"/></fixed>'
    xml = arm_xml(tendons=tendon, extra_actuators='<motor name="pull" tendon="both" ctrlrange="-1 1"/>')
    assert _selection_error(xml) == ("actuator 'pull' must not move a controlled joint (each is driven by its own "
                                     "joint actuator alone). Got: its mjTRN_TENDON transmission moves joint "
                                     "'shoulder'")


def test_two_actuators_on_a_controlled_joint():
    xml = arm_xml(extra_actuators='<motor name="extra" joint="elbow" ctrlrange="-1 1"/>')
    assert _selection_error(xml) == "each controlled joint must have one actuator. Got: several on joint 'elbow'"


def test_implicitfast_with_fluid_forces_evaluates_the_implicit_term():
    """Refused before (not diagonal): the inverse dynamics now evaluates the term at every substep
    (tests/test_implicit.py checks the accelerations)."""
    assert select_joints(model(arm_xml(option='density="1.2" viscosity="0.00002"'))).velocity_coupled
    assert not select_joints(model(arm_xml())).velocity_coupled


@pytest.mark.parametrize("integrator", ["implicitfast", "implicit"])
def test_a_velocity_dependent_tendon_actuator_on_the_tree_is_supported(integrator):
    """A tendon gripper whose force depends on velocity (refused before under implicitfast) passes through."""
    xml = arm_xml(integrator=integrator, child=FINGERS, tendons=GRASP_TENDON,
                  extra_actuators='<general name="g" tendon="grasp" biastype="affine" biasprm="0 -10 -1"/>')
    sel = select_joints(model(xml), ["shoulder", "elbow"])
    assert sel.velocity_coupled and sel.pass_through.tolist() == [2]


def test_pass_through_actuators_are_found():
    """Fingers below the arm: with joints= the arm, the finger servos (or the tendon motor) pass
    through, the finger dofs are tree dofs; by default the finger servos' joints are controlled too."""
    m = model(arm_xml(child=FINGERS, extra_actuators=FINGER_SERVOS))
    sel = select_joints(m, ["shoulder", "elbow"])
    assert sel.pass_through.tolist() == [2, 3] and sel.tree_dofs.tolist() == [2, 3]
    np.testing.assert_array_equal(sel.pass_low, [0, 0])
    assert select_joints(m).names == ("shoulder", "elbow", "left", "right")
    m = model(arm_xml(child=FINGERS, tendons=GRASP_TENDON, extra_actuators=GRASP_MOTOR))
    sel = select_joints(m)
    assert sel.names == ("shoulder", "elbow") and sel.pass_through.tolist() == [2]


# ------------------------------ estimate_ddq_max from any supported actuator
def _estimate(actuator, joint=""):
    from safe_joints import estimate_ddq_max

    xml = arm_xml(integrator="Euler", joint=joint).replace(ACTUATORS["position"].format(j="shoulder"),
                                                           actuator.format(j="shoulder"))
    xml = xml.replace(ACTUATORS["position"].format(j="elbow"), actuator.format(j="elbow"))
    return estimate_ddq_max(model(xml), dq_max=2.0)


def test_estimate_ddq_max_is_the_same_for_equal_torque_ranges():
    """The estimate depends on what the actuator can deliver, not on its type: a stiff position servo
    whose forcerange binds everywhere in the joint range, a motor with that ctrlrange, and a motor
    with a wider ctrlrange but that actuatorfrcrange on the joint give the same ddq_max."""
    motor = _estimate('<motor name="a_{j}" joint="{j}" ctrlrange="-20 20"/>')
    servo = _estimate('<position name="a_{j}" joint="{j}" kp="100000" ctrlrange="-10 10" forcerange="-20 20"/>')
    joint_limited = _estimate('<motor name="a_{j}" joint="{j}" ctrlrange="-50 50"/>', joint='actuatorfrcrange="-20 20"')
    np.testing.assert_allclose(servo, motor, rtol=1e-12)
    np.testing.assert_allclose(joint_limited, motor, rtol=1e-12)
    half = _estimate('<motor name="a_{j}" joint="{j}" gear="0.5" ctrlrange="-20 20"/>')
    assert np.all(half < motor)  # half the torque: a smaller estimate


def test_estimate_ddq_max_needs_a_torque_limit():
    from safe_joints import estimate_ddq_max

    xml = arm_xml(actuator="motor").replace('ctrlrange="-15 15"', 'ctrllimited="false"')
    with pytest.raises(UnsupportedEnvError, match=esc(
            "the actuator of joint 'shoulder' must have a torque limit to estimate ddq_max: it has none in the model "
            "(actuator forcerange, joint actuatorfrcrange or control range); pass torque_limits=[...] (N m per "
            "joint, e.g. the datasheet's) or ddq_max. Got: tau_max [inf inf] N m at qpos0")):
        estimate_ddq_max(model(xml))
