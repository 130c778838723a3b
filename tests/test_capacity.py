"""The actuators' capacity at the state (issue 22, item 5): a position servo whose ``ctrlrange`` equals its
joint range (as MuJoCo Menagerie's iiwa 14 and nearly its Gen3 and UR5e) cannot push further at the end of
that range, so the bounds keep the joint where its clipped target still gives every torque they may ask
for (``safe_joints.held_range``).

* Under gravity, random and push-to-the-limit policies, both action modes and three integrators:
  0 violating substeps by an independent per-substep recount, 0 saturated substeps; without the
  narrowing the same push saturates.
* The narrowing's numbers against brute force: MuJoCo's own actuator force at the two ends of
  ``ctrlrange`` on a fine grid of positions and velocities, and the torque demand on a grid of states.
* Where it is reported (the env's ``joint_limits``, ``suggest_limits``) and its typed errors.
"""

from __future__ import annotations

import warnings

import gymnasium as gym
import mujoco
import numpy as np
import pytest
from helpers import esc
from servo_models import ARM_DQ_MAX, JOINTS, arm_xml
from wrapped_envs import SubstepRecorder, write_env

import envs  # noqa: F401  (registers SafeJoints/JointReach-v0)
from safe_joints import (
    HeldRange,
    LimitsError,
    ParameterError,
    SafeJointsWrapper,
    UnsupportedEnvError,
    held_range,
    select_joints,
    suggest_limits,
)
from safe_joints.engine.actuators import capacity_range

FRAME_SKIP = 5
RANGES = {"shoulder": (-1.5, 1.5), "elbow": (-2.0, 2.0)}  # servo_models.arm_xml's joint ranges
KP, KV, FORCE = 400.0, 12.0, 40.0


def menagerie_servo_xml(integrator: str = "implicitfast") -> str:
    """servo_models' arm under gravity with position servos whose ctrlrange is the joint range."""
    xml = arm_xml(integrator=integrator, actuator="position")
    for j, (lo, hi) in RANGES.items():
        xml = xml.replace(f'<position name="a_{j}" joint="{j}" kp="400" kv="12" ctrlrange="-3 3"',
                          f'<position name="a_{j}" joint="{j}" kp="400" kv="12" ctrlrange="{lo} {hi}"')
    assert xml.count('ctrlrange="-3 3"') == 0
    return xml


def _push(phase: int):
    """Full command toward one end for 60 steps, then toward the other (a joint pinned at its limits)."""
    def policy(rng, shape, low, high, k):
        return high if (k // 60 + phase) % 2 == 0 else low
    return policy


def _random(rng, shape, low, high, k):
    return rng.uniform(low, high, shape)


def _run(wrapped, rec, steps, policy, seed=0):
    """``(recounted violating substeps, saturated substeps)`` over ``steps`` steps."""
    rng = np.random.default_rng(seed)
    wrapped.reset(seed=seed)
    low, high = wrapped.action_space.low, wrapped.action_space.high
    violating = saturated = 0
    for k in range(steps):
        rec.clear()
        _, _, terminated, truncated, info = wrapped.step(policy(rng, wrapped.action_space.shape, low, high, k))
        violating += int(rec.outside().any(axis=1).sum())
        saturated += int(info["saturated_substeps"])
        if terminated or truncated:
            wrapped.reset()
    return violating, saturated


@pytest.mark.parametrize("integrator", ["implicitfast", "Euler", "RK4"])
@pytest.mark.parametrize("action", ["acceleration", "native"])
@pytest.mark.parametrize("policy", ["random", "push"])
def test_a_servo_whose_ctrlrange_is_its_joint_range_never_saturates(tmp_path, integrator, action, policy):
    """wbar = 0: 0 violating substeps (independent recount, nominal limits) and 0 saturated substeps;
    the guarded range is narrowed at both ends of both joints."""
    env = write_env(tmp_path, menagerie_servo_xml(integrator), frame_skip=FRAME_SKIP)
    wrapped = SafeJointsWrapper(env, dq_max=ARM_DQ_MAX, action=action)
    assert wrapped.held_range.narrowed.all()
    lo, hi = np.array(list(RANGES.values())).T
    assert np.all(wrapped.held_range.q_low > lo + 0.05) and np.all(wrapped.held_range.q_high < hi - 0.05)
    assert np.all(wrapped.bound_limits.q_max <= wrapped.held_range.q_high)
    rec = SubstepRecorder(env, JOINTS, ARM_DQ_MAX)
    steps = 240 if policy == "push" else 300
    assert _run(wrapped, rec, steps, _push(0) if policy == "push" else _random) == (0, 0)


def test_without_the_narrowing_the_push_saturates(tmp_path, monkeypatch):
    """The same push with the held range replaced by the whole joint range: the servos saturate at the
    ends of their ranges (what the narrowing removes)."""
    import safe_joints.gym.wrapper as wrapper_module

    def whole(model, sel, dq_max, ddq_max, **kwargs):
        n = sel.n
        return HeldRange(sel.q_low.copy(), sel.q_high.copy(), np.zeros(n, bool), np.full(n, -np.inf),
                         np.full(n, np.inf))

    monkeypatch.setattr(wrapper_module, "held_range", whole)
    env = write_env(tmp_path, menagerie_servo_xml(), frame_skip=FRAME_SKIP)
    wrapped = SafeJointsWrapper(env, dq_max=ARM_DQ_MAX)
    rec = SubstepRecorder(env, JOINTS, ARM_DQ_MAX)
    _, saturated = _run(wrapped, rec, 240, _push(0))
    assert saturated > 0


# ------------------------------ the numbers, against brute force
def _mujoco_torque(m, d, j, q, dq, ctrl):
    """MuJoCo's own qfrc_actuator at joint ``j`` (dof ``j``) with its servo's control ``ctrl``."""
    d.qpos[:], d.qvel[:], d.ctrl[:] = 0.0, 0.0, 0.0
    d.qpos[j], d.qvel[j], d.ctrl[j] = q, dq, ctrl
    mujoco.mj_forward(m, d)
    return float(d.qfrc_actuator[j])


def _covers(m, d, j, q, dqs, need_low, need_high):
    """Whether both ends of ctrlrange reach ``need_high`` and ``need_low`` at every velocity of ``dqs``."""
    lo, hi = m.actuator_ctrlrange[j]
    return all(_mujoco_torque(m, d, j, q, v, hi) >= need_high - 1e-9 and _mujoco_torque(m, d, j, q, v, lo)
               <= need_low + 1e-9 for v in dqs)


def test_the_held_range_is_where_mujocos_clipped_servo_reaches_the_demand(tmp_path):
    """At ddq_max 5 rad/s², dq_max 3 rad/s: the demand of held_range against a 61 x 61 grid of positions at
    the four velocity vertices (gravity, Coriolis, the inverse dynamics' M + h kv), and its ends against
    MuJoCo's own servo force at the ends of ctrlrange, velocities on a grid of 25 in [-3, 3]: covered at
    every grid position inside (step 0.01 rad), not at 1e-3 rad beyond either end."""
    m = mujoco.MjModel.from_xml_string(menagerie_servo_xml())
    d = mujoco.MjData(m)
    sel = select_joints(m)
    ddq, dq_max, h = np.array([5.0, 5.0]), ARM_DQ_MAX, m.opt.timestep
    held = held_range(m, sel, dq_max, ddq)
    full = np.zeros((2, 2))
    brute_low, brute_high = np.full(2, np.inf), np.full(2, -np.inf)
    for q1 in np.linspace(*RANGES["shoulder"], 61):
        for q2 in np.linspace(*RANGES["elbow"], 61):
            for v in ((1, 1), (1, -1), (-1, 1), (-1, -1)):
                d.qpos[:], d.qvel[:] = (q1, q2), dq_max * np.array(v)
                mujoco.mj_forward(m, d)
                mujoco.mj_fullM(m, d, full)
                reach = np.abs(full + h * KV * np.eye(2)) @ ddq  # implicitfast treats the servos' kv implicitly
                load = d.qfrc_bias - d.qfrc_passive
                brute_low, brute_high = np.minimum(brute_low, load - reach), np.maximum(brute_high, load + reach)
    assert np.all(brute_high < FORCE)  # (the torque limit does not cut the demand here)
    np.testing.assert_allclose(held.need_high, brute_high, rtol=0.02)
    np.testing.assert_allclose(held.need_low, brute_low, rtol=0.02)
    dqs = np.linspace(-dq_max, dq_max, 25)
    for j, (lo, hi) in enumerate(RANGES.values()):
        q_low, q_high = held.q_low[j], held.q_high[j]
        # the closed form: kp (ctrl_hi - q) - kv dq_max reaches need_high up to q_high
        assert q_high == pytest.approx(hi - (held.need_high[j] + KV * dq_max) / KP, abs=1e-12)
        assert q_low == pytest.approx(lo - (held.need_low[j] - KV * dq_max) / KP, abs=1e-12)
        for q in np.arange(q_low, q_high, 0.01).tolist() + [q_low, q_high]:
            assert _covers(m, d, j, q, dqs, held.need_low[j], held.need_high[j]), (j, q)
        assert not _covers(m, d, j, q_high + 1e-3, dqs, held.need_low[j], held.need_high[j])
        assert not _covers(m, d, j, q_low - 1e-3, dqs, held.need_low[j], held.need_high[j])


@pytest.mark.parametrize("kind", ["position_gear", "general"])
def test_capacity_range_is_mujocos_force_law(kind):
    """capacity_range for a geared servo (no forcerange) and an affine <general> actuator (its bias a
    position and velocity feedback with an offset), a given need of
    -+3 N m, against MuJoCo's actuator torque at the two control ends on a grid of positions (1e-3 rad)
    and velocities: the positions the grid finds covered are those inside the returned range."""
    narrow = {"position_gear": ('ctrlrange="-3.5 3.5"', 'ctrlrange="-2.2 2.2"'),
              "general": ('gainprm="60" biasprm="0.5 -10 -3" gear="1.2" ctrlrange="-1 1"',
                          'biastype="affine" gainprm="60" biasprm="0.5 -10 -3" gear="1.2" ctrlrange="-0.35 0.35"')}
    xml = arm_xml(actuator=kind)
    assert xml.count(narrow[kind][0]) == 2
    m = mujoco.MjModel.from_xml_string(xml.replace(*narrow[kind]))
    d = mujoco.MjData(m)
    am = select_joints(m).actuators
    dq_max = np.array([1.5, 1.5])
    low, high = capacity_range(am, np.full(2, -3.0), np.full(2, 3.0), dq_max)
    for j, (lo, hi) in enumerate(RANGES.values()):
        assert lo < low[j] < high[j] < hi  # a range inside the joint's, both ends bound
        grid = np.arange(lo + 3.7e-4, hi, 1e-3)  # (offset: no grid point on a rational end)
        covered = np.array([_covers(m, d, j, q, np.linspace(-1.5, 1.5, 7), -3.0, 3.0) for q in grid])
        inside = (grid >= low[j]) & (grid <= high[j])
        assert np.array_equal(covered, inside), (j, grid[covered].min(), grid[covered].max(), low[j], high[j])


VELOCITY_SERVO = """<mujoco><compiler angle="radian"/><option timestep="0.002" integrator="implicitfast"/>
<worldbody><body name="link">
<joint name="hinge" type="hinge" axis="0 0 1" range="-2 2"/><geom type="capsule" fromto="0 0 0 0.3 0 0" size="0.03"
mass="1"/></body></worldbody><actuator><velocity name="v" joint="hinge" kv="10" ctrlrange="-{c} {c}"
forcerange="-40 40"/></actuator></mujoco>"""


@pytest.mark.parametrize("reach", [0.5, 1.4, 3.0, 6.0])
def test_a_velocity_servos_target_range_bounds_its_torque_everywhere(reach):
    """A velocity servo (kv (c - dq), no position term) with ctrlrange +-reach: the whole range where its
    target range reaches -+3 N m at every |dq| <= 1 rad/s by MuJoCo's own force law, none where it does not."""
    m = mujoco.MjModel.from_xml_string(VELOCITY_SERVO.format(c=reach))
    d = mujoco.MjData(m)
    am = select_joints(m).actuators
    low, high = capacity_range(am, np.full(1, -3.0), np.full(1, 3.0), np.ones(1))
    covered = [_covers(m, d, 0, q, np.linspace(-1.0, 1.0, 9), -3.0, 3.0) for q in (-1.9, 0.0, 1.9)]
    assert all(covered) == (low[0] == -np.inf and high[0] == np.inf)
    assert (not any(covered)) == (low[0] > high[0])
    if low[0] > high[0]:  # the held range says what to change
        with pytest.raises(LimitsError, match=r"the position range of joint 'hinge' must contain positions where "
                                              r"its actuator can give the torques the bounds may ask for .* widen "
                                              rf"the servo's ctrlrange\. Got: ctrlrange \[-{reach}, {reach}\]"):
            held_range(m, select_joints(m), 1.0, 10.0)


def test_a_position_servo_on_a_continuous_joint_is_refused_as_unsupported():
    """A continuous joint whose position servo reaches the torques only in part of the positions: the
    UnsupportedEnvError that says to give the joint a range (a narrow target range is not a velocity servo's)."""
    xml = menagerie_servo_xml().replace('range="-1.5 1.5"', "", 1).replace('ctrlrange="-1.5 1.5"',
                                                                           'ctrlrange="-0.05 0.05"')
    m = mujoco.MjModel.from_xml_string(xml)
    with pytest.raises(UnsupportedEnvError, match=r"the actuator of the continuous joint 'shoulder' must reach its "
                                                  r"torque at every position"):
        held_range(m, select_joints(m), ARM_DQ_MAX, 5.0)


# ------------------------------ where it is reported, and its errors
def test_the_env_reports_the_guarded_range_and_warns_nothing(tmp_path):
    """JointReach-v0 on the servo arm: joint_limits is the held range (no ServoTargetRangeWarning any
    more: nothing left for the user to do), the wrapper finds the same, and resets start inside it."""
    path = tmp_path / "arm.xml"
    path.write_text(menagerie_servo_xml())
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        env = gym.make("SafeJoints/JointReach-v0", xml_file=str(path), dq_max=ARM_DQ_MAX)
    u = env.unwrapped
    limits, held = u.joint_limits, u.held_range
    assert held.narrowed.all()
    np.testing.assert_array_equal(limits.q_min, held.q_low)
    np.testing.assert_array_equal(limits.q_max, held.q_high)
    wrapped = SafeJointsWrapper(env)
    np.testing.assert_array_equal(wrapped.held_range.q_high, held.q_high)
    for seed in range(20):
        wrapped.reset(seed=seed)
        q = u.joint_positions
        assert np.all(q >= limits.q_min) and np.all(q <= limits.q_max)


def test_suggest_limits_reports_the_guarded_range(tmp_path):
    env = write_env(tmp_path, menagerie_servo_xml(), frame_skip=25)
    s = suggest_limits(env, ARM_DQ_MAX)
    assert s.held is not None and s.held.narrowed.all()
    np.testing.assert_array_equal(s.q_max, s.held.q_high)
    assert "its servo's target range keeps it in [" in s.explain(0)


def test_a_ctrlrange_too_narrow_for_the_limits_is_a_limits_error(tmp_path):
    xml = menagerie_servo_xml().replace('ctrlrange="-1.5 1.5"', 'ctrlrange="-0.05 0.05"')
    m = mujoco.MjModel.from_xml_string(xml)
    with pytest.raises(LimitsError, match=esc("the position range of joint 'shoulder' must contain positions where "
                                              "its actuator can give the torques the bounds may ask for (")):
        held_range(m, select_joints(m), ARM_DQ_MAX, 5.0)


def test_a_continuous_joint_with_a_target_range_is_refused():
    xml = menagerie_servo_xml().replace('range="-1.5 1.5"', "", 1)
    m = mujoco.MjModel.from_xml_string(xml)
    with pytest.raises(UnsupportedEnvError, match=esc("the actuator of the continuous joint 'shoulder' must reach "
                                                      "its torque at every position")):
        held_range(m, select_joints(m), ARM_DQ_MAX, 5.0)


@pytest.mark.parametrize("kwargs, match", [
    (dict(dq_max=np.nan), r"dq_max must be finite and positive \(rad/s\)\. Got: nan at joint 0"),
    (dict(dq_max=-2.0), r"dq_max must be finite and positive \(rad/s\)\. Got: -2\.0 at joint 0"),
    (dict(dq_max=np.inf), r"dq_max must be finite and positive \(rad/s\)\. Got: inf at joint 0"),
    (dict(ddq_max=np.nan), r"ddq_max must be finite and positive \(rad/s\^2\)\. Got: nan at joint 0"),
    (dict(ddq_max=-10.0), r"ddq_max must be finite and positive \(rad/s\^2\)\. Got: -10\.0 at joint 0"),
    (dict(ddq_max=[1.0, 2.0, 3.0]), r"ddq_max must be a scalar or have shape \(2,\)\. Got: shape \(3,\)"),
    (dict(samples=0), r"samples must be a positive integer\. Got: 0"),
])
def test_held_range_refuses_bad_limits(kwargs, match):
    """Before, NaN, infinite or negative limits returned the whole range, unnarrowed (or a wrong cut)."""
    m = mujoco.MjModel.from_xml_string(menagerie_servo_xml())
    args = dict(dq_max=ARM_DQ_MAX, ddq_max=5.0)
    args.update(kwargs)
    samples = args.pop("samples", 256)
    with pytest.raises(ParameterError, match=match):
        held_range(m, select_joints(m), args["dq_max"], args["ddq_max"], samples=samples)
