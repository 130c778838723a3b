"""SafeJointsWrapper on servo-driven and partly actuated arms (tests/servo_models.py): the realised
acceleration equals the command for every supported actuator, joint feature and integrator; bounded
disturbances never push a joint out with method="robust" but do with "viability"/"naive"; pass-through
actuators (a tendon gripper, finger servos) follow their own action entries while the arm stays safe;
native mode keeps a servo env's position targets; the compiled loops agree with the Python hooks.

Realised accelerations and violations come from :class:`wrapped_envs.SubstepRecorder` (the test's own
hook, reading ``MjData`` after every substep), disturbances from :class:`envs.DisturbanceWrapper`.
"""

from __future__ import annotations

import copy

import numpy as np
import pytest
from servo_models import (
    ARM_DQ_MAX,
    FINGER_SERVOS,
    FINGERS,
    GRASP_MOTOR,
    GRASP_TENDON,
    JOINTS,
    PENDULUM,
    arm_xml,
)
from wrapped_envs import NoOpHook, SubstepRecorder, write_env

import envs
from safe_joints import SafeJointsWrapper, max_wbar

ACCEL_TOL = 1e-9  # rad/s²: realised minus commanded acceleration, free space, no limit binding
FRAME_SKIP = 5

FEATURES = {
    "plain": {},
    "armature_damping": dict(joint='armature="0.05" damping="2"'),
    "frictionloss": dict(joint='frictionloss="0.3"'),
    "stiffness": dict(joint='stiffness="4" springref="0.3"'),
    "gravcomp": dict(body='gravcomp="1"'),
    "actgravcomp": dict(body='gravcomp="1"', joint='actuatorgravcomp="true"'),
    "actfrcrange": dict(joint='actuatorfrcrange="-30 30"'),
}
CASES = [(kind, "plain") for kind in ("motor", "position", "position_gear", "dampratio", "velocity", "general")]
CASES += [("position", feature) for feature in FEATURES if feature != "plain"]
CASES += [("general", "armature_damping"), ("velocity", "frictionloss")]


def _env(tmp_path, xml, name="model.xml"):
    return write_env(tmp_path, xml, name=name, frame_skip=FRAME_SKIP)


def _rollout(wrapped, rec, steps, seed, policy=None):
    """Per-step ``(accel_error, saturated, recount)`` arrays; resets at episode ends."""
    rng = np.random.default_rng(seed)
    wrapped.reset(seed=seed)
    errors, saturated, recount = [], [], []
    for _ in range(steps):
        rec.clear()
        action = rng.uniform(-1, 1, wrapped.action_space.shape) if policy is None else policy(rng)
        _, _, terminated, truncated, info = wrapped.step(action)
        errors.append(float(np.abs(np.array(rec.accel) - info["acceleration"]).max()))
        saturated.append(info["saturated"])
        recount.append(rec.violations())
        if terminated or truncated:
            wrapped.reset()
    return np.array(errors), np.array(saturated), np.array(recount)


@pytest.mark.parametrize("integrator", ["implicitfast", "implicit", "Euler", "RK4"])
@pytest.mark.parametrize(("kind", "feature"), CASES)
def test_realised_acceleration_equals_the_command(tmp_path, integrator, kind, feature):
    """300 random steps: at every substep of every step where no actuator limit bound,
    (dq_after - dq_before) / h equals the commanded acceleration to 1e-9, and nothing violates."""
    env = _env(tmp_path, arm_xml(integrator=integrator, actuator=kind, **FEATURES[feature]))
    wrapped = SafeJointsWrapper(env, dq_max=ARM_DQ_MAX)
    rec = SubstepRecorder(env, JOINTS, ARM_DQ_MAX)
    errors, saturated, recount = _rollout(wrapped, rec, 300, seed=1)
    assert (~saturated).mean() > 0.95
    assert errors[~saturated].max() < ACCEL_TOL
    assert recount.sum() == 0


# ------------------------------ disturbances
def _disturbed(tmp_path, xml, kind, method, joints=JOINTS, frac=0.9):
    """SafeJointsWrapper(DisturbanceWrapper(env)) with wbar = frac * max_wbar of the wrapper's narrowed
    limits on ``joints``; ddq_max from a probe so every method shares it."""
    probe = SafeJointsWrapper(_env(tmp_path, xml, "probe.xml"), dq_max=ARM_DQ_MAX, joints=list(joints))
    wbar = frac * max_wbar(probe.bound_limits, probe.dt)
    env = _env(tmp_path, xml)
    disturbance = envs.DisturbanceWrapper(env, envs.make_disturbance(kind, wbar=wbar), joints=list(joints))
    wrapped = SafeJointsWrapper(disturbance, wbar=wbar, method=method, dq_max=ARM_DQ_MAX,
                                ddq_max=probe.joint_limits.ddq_max, joints=list(joints))
    return wrapped, SubstepRecorder(env, joints, ARM_DQ_MAX), wbar


DISTURBED_MODELS = {
    "position_implicitfast": arm_xml(actuator="position", joint='damping="1" armature="0.02"'),
    # no frictionloss here: dof friction is a constraint that reacts to the disturbance force itself
    # (docs/notes/actuators.md), so "realised = command + w" holds only without it
    "general_euler": arm_xml(integrator="Euler", actuator="general", joint='armature="0.05" damping="1"'),
    "velocity_rk4": arm_xml(integrator="RK4", actuator="velocity"),
}


@pytest.mark.parametrize("kind", ["uniform", "adversarial"])
@pytest.mark.parametrize("name", sorted(DISTURBED_MODELS))
def test_robust_never_violates_under_disturbance(tmp_path, name, kind):
    """|w| <= 0.9 max_wbar at every substep, method="robust" with that wbar: 0 violations over 400
    random steps, and the disturbance reaches the joints (realised = command + w, to 1e-9)."""
    wrapped, rec, wbar = _disturbed(tmp_path, DISTURBED_MODELS[name], kind, "robust")
    rng = np.random.default_rng(3)
    wrapped.reset(seed=3)
    worst, violations = 0.0, 0
    for _ in range(400):
        rec.clear()
        _, _, _, truncated, info = wrapped.step(rng.uniform(-1, 1, 2))
        violations += rec.violations()
        assert not info["saturated"]
        w = info["disturbance"]
        assert np.any(w != 0.0) and np.all(np.abs(w) <= wbar + 1e-12)
        worst = max(worst, float(np.abs(np.array(rec.accel) - info["acceleration"] - w).max()))
        if truncated:
            wrapped.reset()
    assert violations == 0
    assert worst < ACCEL_TOL


@pytest.mark.parametrize("kind", ["uniform", "adversarial"])
@pytest.mark.parametrize("method", ["viability", "naive"])
def test_non_robust_methods_violate_under_the_same_disturbance(tmp_path, method, kind):
    """Same stack and wbar on the position-servo arm, method="viability" or "naive": a random policy
    is pushed out of the limits (independent recount > 0), and the wrapper's count agrees."""
    wrapped, rec, _ = _disturbed(tmp_path, DISTURBED_MODELS["position_implicitfast"], kind, method)
    rng = np.random.default_rng(3)
    wrapped.reset(seed=3)
    recount = reported = 0
    for _ in range(1500):
        rec.clear()
        _, _, _, truncated, info = wrapped.step(rng.uniform(-1, 1, 2))
        recount += rec.violations()
        reported += info["violations"]
        if truncated:
            wrapped.reset()
    assert recount > 0
    assert reported == recount


# ------------------------------ pass-through actuators
PASS_THROUGH = {
    "tendon_gripper": dict(child=FINGERS, tendons=GRASP_TENDON, extra_actuators=GRASP_MOTOR),
    "finger_servos": dict(child=FINGERS, extra_actuators=FINGER_SERVOS),
    "pendulum": dict(child=PENDULUM),
}


@pytest.mark.parametrize("kind", ["uniform", "adversarial"])
@pytest.mark.parametrize("name", sorted(PASS_THROUGH))
def test_pass_through_actuators_follow_their_action_while_the_arm_stays_safe(tmp_path, name, kind):
    """A gripper below the arm (one tendon motor on both fingers, or a position servo per finger) or an
    unactuated pendulum hanging from it: the arm joints are controlled, the other actuators take
    their controls from the extra action entries (mapped from [-1, 1] onto their ctrlrange: checked
    against data.ctrl at every substep), the fingers hit their joint limits, and under |w| <= 0.9
    max_wbar the arm realises command + w (1e-9 off those limit contacts, 1e-6 on them) with 0
    violations over 400 random steps."""
    xml = arm_xml(actuator="position", joint='damping="1"', **PASS_THROUGH[name])
    wrapped, rec, wbar = _disturbed(tmp_path, xml, kind, "robust")
    sel = wrapped.selection
    p = sel.pass_through.shape[0]
    assert wrapped.action_space.shape == (2 + p,)
    rng = np.random.default_rng(4)
    wrapped.reset(seed=4)
    worst, violations = 0.0, 0
    for step in range(400):
        rec.clear()
        action = rng.uniform(-1, 1, 2 + p)
        if step % 50 < 25:  # hold the gripper shut for a while: fingers on their joint limits
            action[2:] = -1.0
        _, _, _, truncated, info = wrapped.step(action)
        mapped = sel.pass_low + 0.5 * (action[2:] + 1.0) * (sel.pass_high - sel.pass_low)
        for ctrl in rec.ctrl0:
            np.testing.assert_allclose(ctrl[sel.pass_through], mapped, rtol=0, atol=1e-12)
        assert not info["saturated"]
        violations += rec.violations()
        worst = max(worst, float(np.abs(np.array(rec.accel) - info["acceleration"] - info["disturbance"]).max()))
        if truncated:
            wrapped.reset()
    assert violations == 0
    assert worst < 1e-6


# ------------------------------ native mode
def _holding_targets(env, rng, spread):
    """Position targets near those that hold the arm still at its current state (kp = 400, kv = 12,
    gear 1: ``target = q + (kv dq + bias - passive) / kp``), from a copy of the state."""
    import mujoco

    m, d = env.unwrapped.model, mujoco.MjData(env.unwrapped.model)
    d.qpos[:], d.qvel[:] = env.unwrapped.data.qpos, env.unwrapped.data.qvel
    mujoco.mj_forward(m, d)
    load = d.qfrc_bias[:2] - d.qfrc_passive[:2]
    return d.qpos[:2] + (12.0 * d.qvel[:2] + load) / 400.0 + rng.uniform(-spread, spread, 2)


def test_native_mode_keeps_the_servo_targets(tmp_path):
    """action="native" on the position-servo arm: the action space is the env's (targets in ctrlrange).
    Targets whose acceleration is strictly inside the bounds pass unchanged: the first substep applies
    exactly those targets (1e-9); any targets give the acceleration they would produce, projected:
    realised = info["acceleration"] (1e-9) and no violation over 300 random target steps."""
    env = _env(tmp_path, arm_xml(actuator="position", joint='damping="1"'))
    wrapped = SafeJointsWrapper(env, dq_max=ARM_DQ_MAX, action="native")
    assert wrapped.action_space == env.action_space
    rec = SubstepRecorder(env, JOINTS, ARM_DQ_MAX)
    wrapped.reset(seed=0)
    rng = np.random.default_rng(0)
    inside = 0
    for _ in range(60):
        target = _holding_targets(env, rng, 0.002)
        rec.clear()
        _, _, _, _, info = wrapped.step(target)
        lower, upper = info["acc_bounds"]
        a = info["acceleration"]
        if np.all((lower < a) & (a < upper) & (np.abs(a) < wrapped.joint_limits.ddq_max)):
            inside += 1
            assert info["intervention"] == 0.0
            np.testing.assert_allclose(rec.ctrl0[0], target, rtol=0, atol=1e-9)
    assert inside > 40
    errors, saturated, recount = _rollout(wrapped, rec, 300, seed=5, policy=lambda r: r.uniform(-3, 3, 2))
    assert (~saturated).mean() > 0.95 and errors[~saturated].max() < ACCEL_TOL
    assert recount.sum() == 0


def test_native_mode_passes_the_gripper_controls_through(tmp_path):
    """action="native" with finger servos below the arm: the finger targets reach data.ctrl unchanged."""
    env = _env(tmp_path, arm_xml(actuator="position", child=FINGERS, extra_actuators=FINGER_SERVOS))
    wrapped = SafeJointsWrapper(env, dq_max=ARM_DQ_MAX, action="native", joints=list(JOINTS))
    rec = SubstepRecorder(env, JOINTS, ARM_DQ_MAX)
    wrapped.reset(seed=0)
    rng = np.random.default_rng(1)
    for _ in range(50):
        action = np.concatenate([rng.uniform(-3, 3, 2), rng.uniform(0, 0.04, 2)])
        rec.clear()
        _, _, _, _, info = wrapped.step(action)
        for ctrl in rec.ctrl0:
            np.testing.assert_array_equal(ctrl[2:], action[2:])
        assert rec.violations() == 0


def _free_space_accel(env, ctrl):
    """MuJoCo's own acceleration of every dof for controls ``ctrl`` at the env's current state, in free
    space (contacts and joint limits disabled on a copy of the model), as the integrator realises it:
    ``(qvel' - qvel) / h`` after one ``mj_step`` of a copy under Euler/implicitfast (implicit damping
    included), ``qacc`` of ``mj_forward`` under RK4."""
    import mujoco

    m = copy.deepcopy(env.unwrapped.model)
    m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT | mujoco.mjtDisableBit.mjDSBL_LIMIT)
    d = mujoco.MjData(m)
    src = env.unwrapped.data
    d.qpos[:], d.qvel[:], d.act[:], d.ctrl[:] = src.qpos, src.qvel, src.act, ctrl
    if m.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4:
        mujoco.mj_forward(m, d)
        return d.qacc.copy()
    mujoco.mj_step(m, d)
    return (d.qvel - src.qvel) / m.opt.timestep


@pytest.mark.parametrize("integrator", ["implicitfast", "implicit", "Euler", "RK4"])
@pytest.mark.parametrize("child", ["fingers", "pendulum"])
def test_native_accelerations_with_other_tree_dofs_match_mujocos_own(tmp_path, integrator, child):
    """action="native", position servos on an arm whose forearm carries other dofs (finger servos passing
    through, or an unactuated pendulum): for controls whose acceleration the bounds leave unchanged,
    info["acceleration"] (the compiled native conversion) equals MuJoCo's own free-space acceleration of
    the arm's joints for those controls (1e-9 rad/s², computed on a copy, sharing no code)."""
    extra = dict(child=FINGERS, extra_actuators=FINGER_SERVOS) if child == "fingers" else dict(child=PENDULUM)
    xml = arm_xml(integrator=integrator, actuator="position", joint='damping="1"', **extra)
    env = _env(tmp_path, xml)
    wrapped = SafeJointsWrapper(env, dq_max=ARM_DQ_MAX, joints=list(JOINTS), action="native")
    wrapped.reset(seed=3)
    rng = np.random.default_rng(3)
    dofs = wrapped.selection.dof_adr
    compared = 0
    for _ in range(80):
        action = np.concatenate([_holding_targets(env, rng, 0.002), rng.uniform(0, 0.04, env.unwrapped.model.nu - 2)])
        expected = _free_space_accel(env, action)[dofs]
        _, _, _, _, info = wrapped.step(action)
        if info["intervention"] == 0.0:
            compared += 1
            np.testing.assert_allclose(info["acceleration"], expected, rtol=0, atol=ACCEL_TOL)
    assert compared > 30 and wrapped.loop.compiled_steps == 80


# ------------------------------ compiled vs Python loops
@pytest.mark.parametrize("integrator", ["implicitfast", "implicit", "RK4"])
def test_compiled_loops_match_the_python_hooks(tmp_path, integrator):
    """The wrapper alone runs compiled (the whole Euler/implicitfast step, or the RK4 stage callback);
    with another hook the controller runs from Python. Servo arm with finger servos passing through,
    same seed and actions: same trajectory to 1e-12 over 200 steps."""
    xml = arm_xml(integrator=integrator, actuator="position", joint='frictionloss="0.1"', child=FINGERS,
                  extra_actuators=FINGER_SERVOS)
    fast = SafeJointsWrapper(_env(tmp_path, xml, "fast.xml"), dq_max=ARM_DQ_MAX, joints=list(JOINTS))
    slow = SafeJointsWrapper(_env(tmp_path, xml, "slow.xml"), dq_max=ARM_DQ_MAX, joints=list(JOINTS))
    slow.loop.add(NoOpHook())
    slow.loop.compiled = False  # the RK4 stages from Python too
    rng = np.random.default_rng(6)
    fast.reset(seed=6)
    slow.reset(seed=6)
    for _ in range(200):
        action = rng.uniform(-1, 1, 4)
        out_f, out_s = fast.step(action), slow.step(action)
        np.testing.assert_allclose(out_f[0], out_s[0], rtol=0, atol=1e-12)
        assert out_f[4]["saturated"] == out_s[4]["saturated"]
    assert fast.loop.compiled_steps == 200 and slow.loop.compiled_steps == 0


@pytest.mark.parametrize("integrator", ["implicitfast", "implicit", "Euler", "RK4"])
def test_native_servo_targets_compiled_match_the_python_path(tmp_path, integrator):
    """Native mode (servo targets, finger servos passing through): the wholly compiled step (its first
    substep reusing the forward stages of ``_mjc.project_native`` where the state is unchanged) and the
    Python loop (``loop.compiled = False``: every stage recomputed) give the same projected accelerations,
    bounds, interventions, recovery flags and trajectory over 100 steps."""
    xml = arm_xml(integrator=integrator, actuator="position", joint='frictionloss="0.1"', child=FINGERS,
                  extra_actuators=FINGER_SERVOS)
    fast = SafeJointsWrapper(_env(tmp_path, xml, "fast.xml"), dq_max=ARM_DQ_MAX, joints=list(JOINTS), action="native")
    slow = SafeJointsWrapper(_env(tmp_path, xml, "slow.xml"), dq_max=ARM_DQ_MAX, joints=list(JOINTS), action="native")
    slow.loop.compiled = False
    rng = np.random.default_rng(7)
    fast.reset(seed=7)
    slow.reset(seed=7)
    low, high = fast.action_space.low, fast.action_space.high
    for _ in range(100):
        action = rng.uniform(low, high)
        out_f, out_s = fast.step(action), slow.step(action)
        info_f, info_s = out_f[4], out_s[4]
        for key in ("acceleration", "acc_bounds", "intervention"):
            np.testing.assert_allclose(info_f[key], info_s[key], rtol=0, atol=1e-12, err_msg=key)
        assert info_f["recovering"] == info_s["recovering"] and info_f["saturated"] == info_s["saturated"]
        np.testing.assert_allclose(out_f[0], out_s[0], rtol=0, atol=1e-12)
    assert fast.loop.compiled_steps == 100 and slow.loop.compiled_steps == 0


def test_pass_through_controls_reach_a_replaced_or_copied_data_on_the_fast_path(tmp_path):
    """The loop's cached view of data.ctrl follows a replaced MjData (reset re-reads it) and a deep copy:
    after the cached compiled step runs, the finger targets (pass-through, acceleration mode: the loop
    copies them into data.ctrl) are in the *current* data."""
    import copy

    import mujoco

    env = _env(tmp_path, arm_xml(actuator="position", child=FINGERS, extra_actuators=FINGER_SERVOS))
    wrapped = SafeJointsWrapper(env, dq_max=ARM_DQ_MAX, joints=list(JOINTS))
    u = wrapped.unwrapped
    low, high = u.model.actuator_ctrlrange[2:].T
    u.data = mujoco.MjData(u.model)  # replaced between episodes
    for env_now in (wrapped, copy.deepcopy(wrapped)):
        env_now.reset(seed=0)
        before = env_now.loop.compiled_steps
        rng = np.random.default_rng(2)
        for _ in range(3):  # the second and third steps reuse the cached compiled step
            action = rng.uniform(-1, 1, 4)
            env_now.step(action)
            np.testing.assert_allclose(env_now.unwrapped.data.ctrl[2:], low + (action[2:] + 1) / 2 * (high - low),
                                       rtol=0, atol=1e-12)
        assert env_now.loop.compiled_steps - before == 3
