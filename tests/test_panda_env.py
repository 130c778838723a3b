"""PandaReach-v0 and the generic JointReach-v0: published numbers, servo actuators, API, torque sufficiency.

The expected numbers are written here from their sources (Franka's published limits and
modified-DH table, Gaz et al. 2019), independent of the env code.
"""

from __future__ import annotations

import os
import warnings

import gymnasium as gym
import mujoco
import numpy as np
import pytest
from helpers import esc, quiet_check_env

import envs  # noqa: F401  (registers the ids)
from envs.joint_target_env import ASSETS
from safe_joints import JointLimits, LimitsError, ParameterError, SubstepLoop, is_viable

PANDA_XML = os.path.join(ASSETS, "panda.xml")
ARM_XML = os.path.join(ASSETS, "arm_reach.xml")
PANDA_JOINTS = [f"joint{i}" for i in range(1, 8)]

Q_MIN = np.array([-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973])
Q_MAX = np.array([2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973])
DQ_MAX = np.array([2.175] * 4 + [2.61] * 3)
DDQ_PUBLISHED = np.array([15, 7.5, 10, 12.5, 15, 20, 20], dtype=float)
TAU_MAX = np.array([87.0] * 4 + [12.0] * 3)
# Gaz et al. 2019, retrieved feasible link masses, kg
GAZ_MASS = np.array([4.970684, 0.646926, 3.228604, 3.587895, 1.225946, 1.666555, 0.735522])
# Gaz et al. 2019: centre of mass in frame I (m; link 1's height is not identifiable, 0 as in the
# authors' repository) and inertia about it, (Ixx, Ixy, Ixz, Iyy, Iyz, Izz), kg m²
GAZ_COM = np.array([[3.875e-03, 2.081e-03, 0], [-3.141e-03, -2.872e-02, 3.495e-03],
                    [2.7518e-02, 3.9252e-02, -6.6502e-02], [-5.317e-02, 1.04419e-01, 2.7454e-02],
                    [-1.1953e-02, 4.1065e-02, -3.8437e-02], [6.0149e-02, -1.4117e-02, -1.0517e-02],
                    [1.0517e-02, -4.252e-03, 6.1597e-02]])
GAZ_INERTIA = np.array([[7.0337e-01, -1.3900e-04, 6.7720e-03, 7.0661e-01, 1.9169e-02, 9.1170e-03],
                        [7.9620e-03, -3.9250e-03, 1.0254e-02, 2.8110e-02, 7.0400e-04, 2.5995e-02],
                        [3.7242e-02, -4.7610e-03, -1.1396e-02, 3.6155e-02, -1.2805e-02, 1.0830e-02],
                        [2.5853e-02, 7.7960e-03, -1.3320e-03, 1.9552e-02, 8.6410e-03, 2.8323e-02],
                        [3.5549e-02, -2.1170e-03, -4.0370e-03, 2.9474e-02, 2.2900e-04, 8.6270e-03],
                        [1.9640e-03, 1.0900e-04, -1.1580e-03, 4.3540e-03, 3.4100e-04, 5.4330e-03],
                        [1.2516e-02, -4.2800e-04, -1.1960e-03, 1.0027e-02, -7.4100e-04, 4.8150e-03]])
# Franka's modified-DH table: (a, d, alpha) per joint, then the flange
DH = [(0, 0.333, 0), (0, 0, -np.pi / 2), (0, 0.316, np.pi / 2), (0.0825, 0, np.pi / 2),
      (-0.0825, 0.384, -np.pi / 2), (0, 0, np.pi / 2), (0.088, 0, np.pi / 2)]
FLANGE_D = 0.107

BAXTER_DQ = np.array([2, 2, 2, 2, 4, 4, 4], dtype=float)
BAXTER_DDQ = np.array([12, 2, 30, 30, 30, 30, 30], dtype=float)


def make_generic(xml_file: str, **kwargs):
    return gym.make("SafeJoints/JointReach-v0", xml_file=xml_file, **kwargs)


# ---------------------------------------------------------------------------- published numbers
def test_panda_limits_are_the_published_ones_with_reduced_accelerations():
    u = gym.make("SafeJoints/PandaReach-v0").unwrapped
    lim = u.joint_limits
    assert isinstance(lim, JointLimits) and lim.n == 7
    assert np.array_equal(lim.q_min, Q_MIN) and np.array_equal(lim.q_max, Q_MAX)
    assert np.array_equal(lim.dq_max, DQ_MAX)
    # reduced, never raised, and by one common factor (benchmarks/safety/panda_torque_check.py)
    assert np.all(lim.ddq_max < DDQ_PUBLISHED) and np.all(lim.ddq_max > 0)
    assert np.allclose(lim.ddq_max / DDQ_PUBLISHED, lim.ddq_max[0] / DDQ_PUBLISHED[0], rtol=2e-3)


def test_panda_model_numbers():
    u = gym.make("SafeJoints/PandaReach-v0").unwrapped
    m = u.model
    assert int(m.opt.integrator) == int(mujoco.mjtIntegrator.mjINT_IMPLICITFAST)
    assert m.opt.timestep == 0.002 and u.frame_skip == 25 and u.dt == pytest.approx(0.05)
    assert np.allclose(m.opt.gravity, [0, 0, -9.81])
    assert np.array_equal(m.jnt_range, np.stack([Q_MIN, Q_MAX], axis=1))
    assert np.all(m.jnt_limited)
    assert np.allclose([m.body(f"link{i}").mass[0] for i in range(1, 8)], GAZ_MASS, rtol=0, atol=1e-9)
    assert m.nv == 7 and m.nmocap == 1  # the target marker adds no degree of freedom
    assert np.all(m.dof_armature > 0) and np.all(m.dof_damping > 0) and np.all(m.dof_damping < 1)
    assert not np.any(m.geom_contype) and not np.any(m.geom_conaffinity)


def test_panda_actuators_are_position_servos_with_franka_torque_limits():
    u = gym.make("SafeJoints/PandaReach-v0").unwrapped
    m = u.model
    assert m.nu == 7 and u.actuator_kinds == ("position",) * 7
    assert np.all(m.actuator_biastype == int(mujoco.mjtBias.mjBIAS_AFFINE))
    assert np.array_equal(m.actuator_biasprm[:, 1], -m.actuator_gainprm[:, 0])  # force = kp (u - q) - kv dq
    assert np.all(m.actuator_forcelimited) and np.all(m.actuator_ctrllimited)
    assert np.array_equal(m.actuator_forcerange, np.stack([-TAU_MAX, TAU_MAX], axis=1))
    # ctrlrange: the joint range widened by at least (forcerange + kv dq_max) / kp at each end
    kp, kv = m.actuator_gainprm[:, 0], -m.actuator_biasprm[:, 2]
    reach = (TAU_MAX + kv * DQ_MAX) / kp
    assert np.all(m.actuator_ctrlrange[:, 0] <= Q_MIN - reach) and np.all(m.actuator_ctrlrange[:, 1] >= Q_MAX + reach)
    assert np.all(m.actuator_ctrlrange[:, 0] > Q_MIN - reach - 0.01)  # rounded up to 0.01 rad, no more
    assert np.all(m.actuator_ctrlrange[:, 1] < Q_MAX + reach + 0.01)
    assert np.array_equal(u.torque_limits(), TAU_MAX)
    assert np.array_equal(u.action_space.low, m.actuator_ctrlrange[:, 0].astype(np.float32))
    assert np.array_equal(u.action_space.high, m.actuator_ctrlrange[:, 1].astype(np.float32))


def test_the_servo_target_range_never_limits_the_torque_before_forcerange():
    """At random states in the joint range and the velocity box, the two ends of ctrlrange make
    MuJoCo's own actuator force reach both ends of forcerange (so only forcerange limits the torque,
    which the torque check assumes)."""
    m = mujoco.MjModel.from_xml_path(PANDA_XML)
    d = mujoco.MjData(m)
    rng = np.random.default_rng(0)
    for _ in range(500):
        d.qpos[:] = rng.uniform(Q_MIN, Q_MAX)
        d.qvel[:] = rng.uniform(-DQ_MAX, DQ_MAX)
        for end, sign in ((0, -1.0), (1, 1.0)):
            d.ctrl[:] = m.actuator_ctrlrange[:, end]
            mujoco.mj_forward(m, d)
            assert np.allclose(d.actuator_force, sign * TAU_MAX, rtol=0, atol=1e-9)


def test_link_inertias_are_gaz_et_al():
    """MuJoCo stores principal inertias and their frame; rebuilding the tensor gives the published one."""
    m = mujoco.MjModel.from_xml_path(PANDA_XML)
    for i in range(7):
        b = m.body(f"link{i + 1}")
        rot = np.zeros(9)
        mujoco.mju_quat2Mat(rot, b.iquat)
        rot = rot.reshape(3, 3)
        tensor = rot @ np.diag(b.inertia) @ rot.T
        ixx, ixy, ixz, iyy, iyz, izz = GAZ_INERTIA[i]
        assert np.allclose(tensor, [[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]], rtol=0, atol=1e-8), i
        assert np.allclose(b.ipos, GAZ_COM[i], rtol=0, atol=1e-12), i


def _dh_flange(q: np.ndarray) -> np.ndarray:
    """Flange position from Franka's modified-DH table: T_i = Tx(a) Rx(alpha) Rz(q_i) Tz(d)."""
    def tx(a):
        t = np.eye(4)
        t[0, 3] = a
        return t

    def tz(d):
        t = np.eye(4)
        t[2, 3] = d
        return t

    def rx(al):
        c, s = np.cos(al), np.sin(al)
        return np.array([[1, 0, 0, 0], [0, c, -s, 0], [0, s, c, 0], [0, 0, 0, 1]])

    def rz(th):
        c, s = np.cos(th), np.sin(th)
        return np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]])

    t = np.eye(4)
    for (a, d, al), qi in zip(DH, q):
        t = t @ tx(a) @ rx(al) @ rz(qi) @ tz(d)
    return (t @ tz(FLANGE_D))[:3, 3]


def test_kinematics_match_the_modified_dh_table():
    m = mujoco.MjModel.from_xml_path(PANDA_XML)
    d = mujoco.MjData(m)
    rng = np.random.default_rng(0)
    for _ in range(50):
        q = rng.uniform(Q_MIN, Q_MAX)
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        assert np.allclose(d.site("flange").xpos, _dh_flange(q), atol=1e-9)
    d.qpos[:] = 0
    mujoco.mj_kinematics(m, d)
    assert np.allclose(d.site("flange").xpos, [0.088, 0, 0.333 + 0.316 + 0.384 - 0.107])


# ---------------------------------------------------------------------------- torque sufficiency
def _kernel_state(rng, ddq_max, k):
    """A random state of the viability kernel of (Q_MIN, Q_MAX, DQ_MAX, ddq_max), written here.

    Per joint the speed toward q_max is at most min(DQ_MAX, sqrt(2 ddq_max (Q_MAX - q))) and
    toward q_min min(DQ_MAX, sqrt(2 ddq_max (q - Q_MIN))). Every other state takes its velocities
    at those caps (a random side per joint), the others uniform between them; every fourth
    configuration lies within 0.3 rad of a random limit of every joint.
    """
    if k % 4:
        q = rng.uniform(Q_MIN, Q_MAX)
    else:
        near = rng.uniform(0.0, 0.3, 7)
        q = np.where(rng.random(7) < 0.5, Q_MIN + near, Q_MAX - near)
    up = np.minimum(DQ_MAX, np.sqrt(2.0 * ddq_max * (Q_MAX - q)))
    down = np.minimum(DQ_MAX, np.sqrt(2.0 * ddq_max * (q - Q_MIN)))
    if k % 2:
        dq = np.where(rng.random(7) < 0.5, up, -down)
    else:
        dq = rng.uniform(-down, up)
    return q, dq


def _worst_torque_ratio(model, ddq_max, seed, samples, kernel=True):
    """Worst |qfrc_inverse| / TAU_MAX over states and every vertex a in {-ddq_max, +ddq_max}^7.

    States: the viability kernel of the limits with this ddq_max (``kernel=True``, the states the
    safety wrapper can reach) or the whole box |dq| <= DQ_MAX. mj_inverse (continuous time) gives
    the torque of each acceleration; the largest |tau_i| over the acceleration box is at a vertex,
    so checking all 128 vertices is exact at each state.
    """
    data = mujoco.MjData(model)
    rng = np.random.default_rng(seed)
    vertices = np.array(np.meshgrid(*[[-1.0, 1.0]] * 7)).reshape(7, -1).T * ddq_max
    limits = JointLimits(Q_MIN, Q_MAX, DQ_MAX, ddq_max)
    worst = np.zeros(7)
    for s in range(samples):
        if kernel:
            q, dq = _kernel_state(rng, ddq_max, s)
            assert is_viable(q, dq, limits, tol=1e-9)  # the library's kernel agrees with the test's
        else:
            q = rng.uniform(Q_MIN, Q_MAX) if s % 4 else np.where(rng.random(7) < 0.5, Q_MIN, Q_MAX)
            dq = DQ_MAX * (rng.choice([-1.0, 1.0], 7) if s % 2 else rng.uniform(-1, 1, 7))
        data.qpos[:], data.qvel[:] = q, dq
        data.qacc[:] = 0.0
        mujoco.mj_inverse(model, data)
        drift = data.qfrc_inverse.copy()  # bias - passive at zero acceleration
        M = np.zeros((7, 7))
        mujoco.mj_fullM(model, data, M)
        data.qacc[:] = vertices[s % len(vertices)]
        mujoco.mj_inverse(model, data)
        assert np.allclose(data.qfrc_inverse, M @ data.qacc + drift, atol=1e-8)  # the linear model is exact
        worst = np.maximum(worst, np.max(np.abs(vertices @ M.T + drift), axis=0) / TAU_MAX)
    return worst


def test_reduced_ddq_max_is_deliverable_on_its_kernel_and_published_is_not():
    u = gym.make("SafeJoints/PandaReach-v0").unwrapped
    ratio = _worst_torque_ratio(u.model, u.joint_limits.ddq_max, seed=123, samples=3000)
    assert np.all(ratio <= 1.0), ratio
    assert ratio[1] > 0.8  # joint 2 is the binding one: the reduction is not far more than needed
    published = _worst_torque_ratio(u.model, DDQ_PUBLISHED, seed=7, samples=600)
    assert published[1] > 1.1  # joint 2 cannot deliver the published accelerations on their kernel
    on_box = _worst_torque_ratio(u.model, DDQ_PUBLISHED, seed=7, samples=300, kernel=False)
    assert on_box[1] > 1.2  # nor on the whole velocity box


def test_kernel_velocity_caps_are_the_kernel_boundary():
    from envs.torque_check import kernel_velocity_caps

    ddq = np.array([1.0, 0.5, 1.0, 1.0, 1.0, 1.5, 1.5])
    limits = JointLimits(Q_MIN, Q_MAX, DQ_MAX, ddq)
    q = np.random.default_rng(3).uniform(Q_MIN, Q_MAX, (200, 7))
    toward_min, toward_max = kernel_velocity_caps(q, np.stack([Q_MIN, Q_MAX], axis=1), DQ_MAX, ddq)
    assert np.all(is_viable(q, toward_max, limits, tol=1e-9)) and np.all(is_viable(q, -toward_min, limits, tol=1e-9))
    for j in range(7):  # 1e-6 rad/s faster toward either limit leaves the kernel
        bump = np.zeros(7)
        bump[j] = 1e-6
        assert not np.any(is_viable(q, toward_max + bump, limits))
        assert not np.any(is_viable(q, -toward_min - bump, limits))


def test_kernel_ddq_factor_bisects_to_a_passing_factor():
    from envs.torque_check import kernel_ddq_factor

    u = gym.make("SafeJoints/PandaReach-v0").unwrapped
    joints = np.arange(7)
    args = (u.model, joints, joints, u.model.jnt_range, DQ_MAX, DDQ_PUBLISHED, TAU_MAX)
    found = kernel_ddq_factor(*args, samples=200, refine_starts=1, refine_steps=30, tol=0.05)
    assert 0.0 < found.factor < found.failing <= 1.0 and found.failing - found.factor <= 0.05 * found.failing
    assert np.all(found.check.ratio_given <= 0.95) and found.check.factor == 1.0
    with pytest.raises(ParameterError, match=r"tol must be in \(0, 1\). Got: 0"):
        kernel_ddq_factor(*args, tol=0)
    with pytest.raises(ParameterError, match=r"reserve must be in \[0, 1\). Got: 1.0"):
        kernel_ddq_factor(*args, reserve=1.0)
    weak = (*args[:-1], np.full(7, 1.0))  # 1 N m: gravity alone exceeds it, no factor passes
    with pytest.raises(ParameterError, match="ddq_max must be deliverable on its kernel for some factor above 0.5"):
        kernel_ddq_factor(*weak, samples=50, refine_starts=1, refine_steps=5, tol=0.5)


def test_required_torque_bound_includes_frictionloss_and_fits():
    u = gym.make("SafeJoints/PandaReach-v0").unwrapped
    u.reset(seed=0)
    mujoco.mj_forward(u.model, u.data)
    bound = u.required_torque_bound()
    assert bound.shape == (7,) and np.all(bound < TAU_MAX)


# ---------------------------------------------------------------------------- API and behaviour
GENERIC = {
    "panda": dict(xml_file=PANDA_XML, joints=PANDA_JOINTS, dq_max=DQ_MAX, ddq_max=[1, 0.5, 1, 1, 1, 1, 1]),
    "arm_reach": dict(xml_file=ARM_XML, dq_max=BAXTER_DQ, ddq_max=BAXTER_DDQ),
}


def test_check_env_panda_reach():
    quiet_check_env(gym.make("SafeJoints/PandaReach-v0").unwrapped)


@pytest.mark.parametrize("name", sorted(GENERIC))
def test_check_env_generic(name):
    env = make_generic(**GENERIC[name])
    u = env.unwrapped
    assert env.spec.max_episode_steps == 100
    assert np.array_equal(u.joint_limits.dq_max, GENERIC[name]["dq_max"])
    assert np.array_equal(u.joint_limits.ddq_max, np.asarray(GENERIC[name]["ddq_max"], dtype=float))
    quiet_check_env(u)


def test_generic_with_arm_reach_xml_behaves_as_arm_reach():
    generic = make_generic(ARM_XML, dq_max=BAXTER_DQ, ddq_max=BAXTER_DDQ)
    arm = gym.make("SafeJoints/ArmReach-v0")
    assert generic.unwrapped.joint_limits == arm.unwrapped.joint_limits
    assert generic.unwrapped.frame_skip == 5  # dt 0.05 s on its 0.01 s timestep
    obs_g, _ = generic.reset(seed=4)
    obs_a, _ = arm.reset(seed=4)
    assert np.array_equal(obs_g, obs_a)
    action = arm.action_space.high * 0.3
    for _ in range(5):
        out_g, out_a = generic.step(action), arm.step(action)
    assert np.array_equal(out_g[0], out_a[0]) and out_g[1] == out_a[1]


def test_generic_without_ddq_max_uses_deliverable_accelerations():
    u = make_generic(PANDA_XML, dq_max=DQ_MAX).unwrapped
    lim = u.joint_limits
    assert np.array_equal(lim.q_min, Q_MIN) and np.array_equal(lim.dq_max, DQ_MAX)
    ratio = _worst_torque_ratio(u.model, lim.ddq_max, seed=5, samples=500, kernel=False)
    assert np.all(ratio <= 1.0), ratio  # checked on the whole velocity box, as torque_check samples it


def test_generic_narrows_the_range_where_a_servo_target_range_binds_before_its_forcerange(tmp_path):
    """A Menagerie-style servo (ctrlrange = joint range) cannot push outward at its limit: the env keeps
    the joint where its clipped target still gives every torque the limits may ask for
    (safe_joints.held_range), reports that range in joint_limits and warns nothing (a warning the user
    could not act on); the shipped Panda, whose ctrlranges are widened, keeps its whole range."""
    u = make_generic(PANDA_XML, dq_max=DQ_MAX).unwrapped
    assert not u.held_range.narrowed.any()
    np.testing.assert_array_equal(u.joint_limits.q_max, Q_MAX)
    xml = open(PANDA_XML).read().replace('ctrlrange="-3.9273 3.9273"', 'ctrlrange="-2.8973 2.8973"')
    path = tmp_path / "panda_narrow_wrist.xml"
    path.write_text(xml)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        u = make_generic(str(path), dq_max=DQ_MAX).unwrapped
    held, limits = u.held_range, u.joint_limits
    assert held.narrowed.tolist() == [False] * 6 + [True]
    # joint 7's servo: kp 50, kv 15; its target reaches need_high up to ctrl_hi - (need_high + kv dq_max) / kp
    assert limits.q_max[6] == pytest.approx(2.8973 - (held.need_high[6] + 15.0 * 2.61) / 50.0, abs=1e-12)
    assert limits.q_min[6] == pytest.approx(-2.8973 + (-held.need_low[6] + 15.0 * 2.61) / 50.0, abs=1e-12)
    assert 0.0 < held.need_high[6] <= 12.0 and -12.0 <= held.need_low[6] < 0.0
    np.testing.assert_array_equal(limits.q_max[:6], Q_MAX[:6])


def test_actuator_kinds_and_torque_limits_come_from_the_wrappers_force_law(tmp_path):
    from envs.actuators import actuator_kind, joint_torque_limit

    xml = open(ARM_XML).read()
    arm = mujoco.MjModel.from_xml_path(ARM_XML)
    assert {actuator_kind(arm, a) for a in range(arm.nu)} == {"motor"}
    assert [joint_torque_limit(arm, a) for a in range(arm.nu)] == [
        min(-lo, hi) * abs(g) for (lo, hi), g in zip(arm.actuator_ctrlrange, arm.actuator_gear[:, 0])]
    velocity = xml.replace('<motor name="w2_motor" joint="w2" ctrlrange="-15 15"/>',
                           '<velocity name="w2_motor" joint="w2" kv="3" ctrlrange="-1 1"/>')
    path = tmp_path / "arm_velocity.xml"
    path.write_text(velocity)
    m = mujoco.MjModel.from_xml_path(str(path))
    assert actuator_kind(m, m.actuator("w2_motor").id) is None  # a velocity servo is neither kind
    panda = mujoco.MjModel.from_xml_path(PANDA_XML)
    assert [actuator_kind(panda, a) for a in range(7)] == ["position"] * 7
    assert [joint_torque_limit(panda, a) for a in range(7)] == TAU_MAX.tolist()
    for gear in (1.0, 2.0, -1.0, -2.0):  # the gear's sign cancels in the servo's kv = -bias_dq / gear
        servo = (f'<position name="w2_motor" joint="w2" kp="10" kv="2" gear="{gear}" ctrlrange="-5 5" '
                 'forcerange="-3 3"/>')
        path = tmp_path / f"arm_servo_{gear}.xml"
        path.write_text(xml.replace('<motor name="w2_motor" joint="w2" ctrlrange="-15 15"/>', servo))
        m = mujoco.MjModel.from_xml_path(str(path))
        a = m.actuator("w2_motor").id
        assert actuator_kind(m, a) == "position", gear
        assert joint_torque_limit(m, a) == 3.0 * abs(gear)
    negative = xml.replace('<motor name="w2_motor" joint="w2" ctrlrange="-15 15"/>',
                           '<motor name="w2_motor" joint="w2" gear="-1" ctrlrange="-15 15"/>')
    path = tmp_path / "arm_negative_motor.xml"
    path.write_text(negative)
    m = mujoco.MjModel.from_xml_path(str(path))
    assert actuator_kind(m, m.actuator("w2_motor").id) == "motor"


def test_torque_check_under_the_implicit_integrator_is_what_mj_step_needs():
    """Under integrator="implicit" the torque check's matrix ``A`` (rows: torques, columns: accelerations)
    includes the velocity derivative of the Coriolis terms: at random states, its |A| equals the
    |d tau / d a| measured from mj_step (a unit torque per joint through qfrc_applied, the servos inside
    their forcerange) to 1e-6, and differs from implicitfast's by more than that."""
    from envs.torque_check import _Evaluator

    xml = open(PANDA_XML).read()
    models = {kind: mujoco.MjModel.from_xml_string(xml.replace('integrator="implicitfast"', f'integrator="{kind}"'))
              for kind in ("implicit", "implicitfast")}  # panda.xml loads no files (primitive geoms only)
    m = models["implicit"]
    joints = np.arange(7)
    evaluators = {kind: _Evaluator(mm, joints, joints) for kind, mm in models.items()}
    rng = np.random.default_rng(0)
    for _ in range(5):
        q = rng.uniform(m.jnt_range[:, 0], m.jnt_range[:, 1])
        dq = rng.uniform(-DQ_MAX, DQ_MAX)
        got = {kind: evaluate(q, dq)[0] for kind, evaluate in evaluators.items()}
        measured = np.abs(np.linalg.inv(_accel_per_torque(m, q, dq)))
        np.testing.assert_allclose(got["implicit"], measured, rtol=0, atol=1e-6)
        assert np.abs(got["implicit"] - got["implicitfast"]).max() > 1e-4


def _accel_per_torque(m, q, dq):
    """``d a / d tau`` (``(7, 7)``): the realised acceleration of one mj_step per unit of qfrc_applied, servo
    targets that put each servo's force at zero (inside forcerange: its kv is integrated implicitly)."""
    d = mujoco.MjData(m)
    out = np.zeros((7, 7))
    base = None
    for j in range(-1, 7):
        mujoco.mj_resetData(m, d)
        d.qpos[:], d.qvel[:] = q, dq
        kp, kv = m.actuator_gainprm[:, 0], -m.actuator_biasprm[:, 2]
        d.ctrl[:] = q + kv * dq / kp
        if j >= 0:
            d.qfrc_applied[j] = 1.0
        mujoco.mj_step(m, d)
        a = (d.qvel - dq) / m.opt.timestep
        if j < 0:
            base = a
        else:
            out[:, j] = a - base
    return out


def test_generic_without_dq_max_has_no_limits():
    env = make_generic(PANDA_XML)
    assert env.unwrapped.joint_limits is None
    obs, _ = env.reset(seed=0)
    assert np.all(obs[7:14] == 0.0)  # no dq_max: the start is at rest
    with pytest.raises(ParameterError, match="required_torque_bound needs joint_limits"):
        env.unwrapped.required_torque_bound()


@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [
        ({}, ParameterError, "xml_file must be the path of an MJCF file"),
        ({"xml_file": PANDA_XML, "joints": ["joint1", "elbow"]}, ParameterError, "joints must name joints"),
        ({"xml_file": PANDA_XML, "ddq_max": 1.0}, ParameterError, "dq_max must be given with ddq_max"),
        ({"xml_file": PANDA_XML, "dq_max": [1.0, 2.0]}, ParameterError, "xml_file must define 2 motors or "
                                                                         "position servos"),
        ({"xml_file": PANDA_XML, "dq_max": -1.0}, LimitsError, "dq_max"),
    ],
)
def test_generic_bad_arguments_raise(kwargs, error, match):
    with pytest.raises(error, match=match):
        gym.make("SafeJoints/JointReach-v0", **kwargs)


def test_servo_without_any_torque_limit_needs_torque_limits(tmp_path):
    """No forcerange and no actuatorfrcrange on joint 7: the env's torque check names torque_limits=; given
    them, it builds (they are joint 7's actuatorfrcrange then)."""
    xml = open(PANDA_XML).read().replace('forcerange="-12 12"/>\n  </actuator>', '/>\n  </actuator>')
    xml = xml.replace('<position ctrllimited="true" forcelimited="true"/>', '<position ctrllimited="true"/>')
    path = tmp_path / "panda_no_forcerange.xml"
    path.write_text(xml)
    with pytest.raises(ParameterError, match=esc("the actuator of joint 'joint7' must have a torque limit: it has none "
                                                 "in the model (actuator forcerange or joint actuatorfrcrange); pass "
                                                 "torque_limits=[...] (N m per joint, e.g. the datasheet's) or "
                                                 "ddq_max")):
        make_generic(str(path), dq_max=DQ_MAX)
    env = make_generic(str(path), dq_max=DQ_MAX, torque_limits=[87.0] * 4 + [12.0] * 3)
    np.testing.assert_array_equal(env.unwrapped.torque_limits(), [87.0] * 4 + [12.0] * 3)


def test_random_rollout_stays_finite_and_in_range():
    env = gym.make("SafeJoints/PandaReach-v0")
    env.reset(seed=0)
    env.action_space.seed(0)
    u = env.unwrapped
    for _ in range(300):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        assert np.all(np.isfinite(obs)) and np.isfinite(reward) and reward <= 0 and not terminated
        assert np.all(np.abs(u.joint_torques) <= TAU_MAX + 1e-9)
        if truncated:
            env.reset()
    assert u.data.warning[mujoco.mjtWarning.mjWARN_BADQACC].number == 0


def test_servo_action_is_a_joint_position_target():
    env = gym.make("SafeJoints/PandaReach-v0")
    target = np.array([0.3, -0.5, 0.2, -2.0, 0.1, 1.5, 0.4])
    env.reset(seed=1, options={"qpos": target + 0.2, "qvel": np.zeros(7)})
    for _ in range(60):  # 3 s
        obs, *_ = env.step(target.astype(np.float32))
    # steady state: |q - u| = |gravity torque| / kp, a few hundredths of a rad on the big joints
    assert np.max(np.abs(obs[:7] - target)) < 0.08 and np.max(np.abs(obs[7:14])) < 1e-2


def test_target_marker_is_at_the_flange_of_the_clipped_target():
    env = gym.make("SafeJoints/PandaReach-v0")
    target = Q_MAX + 0.3
    env.reset(seed=0, options={"target": target})
    u = env.unwrapped
    assert np.allclose(u.data.mocap_pos[0], _dh_flange(Q_MAX), atol=1e-9)
    assert np.allclose(u.data.site("target").xpos, _dh_flange(Q_MAX), atol=1e-9)  # already placed at reset
    env.step(env.action_space.sample())
    assert np.allclose(u.data.site("target").xpos, _dh_flange(Q_MAX), atol=1e-9)  # it stays during the episode


def test_same_seed_same_rollout():
    def rollout(seed):
        env = gym.make("SafeJoints/PandaReach-v0")
        obs, _ = env.reset(seed=seed)
        actions = np.random.default_rng(0).uniform(env.action_space.low, env.action_space.high, (10, 7))
        out = [obs]
        for a in actions:
            out.append(env.step(a.astype(np.float32))[0])
        return np.array(out)

    a, b, c = rollout(3), rollout(3), rollout(4)
    assert np.array_equal(a, b) and not np.array_equal(a, c)


def test_reward_control_cost_uses_servo_torques():
    env = gym.make("SafeJoints/PandaReach-v0")
    env.reset(seed=2)
    _, reward, _, _, info = env.step(env.action_space.high)
    u = env.unwrapped
    tau = u.data.actuator_force.copy()
    assert info["reward_ctrl"] == pytest.approx(-1e-3 * np.mean((tau / TAU_MAX) ** 2))
    assert info["reward_ctrl"] < 0
    assert reward == pytest.approx(info["reward_dist"] + info["reward_ctrl"])


@pytest.mark.parametrize("clamped", [False, True])
def test_torque_model_is_exact_for_servos_under_implicitfast(clamped):
    """(M + diag(implicit_diagonal)) a + bias - passive = servo torque over one physics substep,
    exactly for unclamped servos; clamped ones lose their kv term (the matrix is then an upper bound)."""
    env = gym.make("SafeJoints/PandaReach-v0", frame_skip=1)
    env.reset(seed=6)
    u = env.unwrapped
    m, d = u.model, u.data
    d.qvel[:] = np.random.default_rng(2).uniform(-1, 1, 7)
    mujoco.mj_forward(m, d)
    ctrl = np.clip(d.qpos + (1.0 if clamped else 0.005), Q_MIN, Q_MAX)
    M = np.zeros((7, 7))
    mujoco.mj_fullM(m, d, M)
    dq0 = d.qvel.copy()
    env.step(ctrl)
    # the forward pass of the substep (at the old state) gave these
    tau, drift = d.actuator_force.copy(), (d.qfrc_bias - d.qfrc_passive).copy()
    a = (d.qvel - dq0) / m.opt.timestep
    kv = -m.actuator_biasprm[:, 2]
    free = np.abs(tau) < TAU_MAX
    assert np.all(free) if not clamped else not np.any(free)
    exact = M + np.diag(m.opt.timestep * (m.dof_damping + kv * free))
    assert np.allclose(exact @ a + drift, tau, atol=1e-8)
    bound = M + np.diag(SubstepLoop.attach(env).implicit_diagonal)
    assert np.all(np.diag(bound) >= np.diag(exact))


def test_one_sided_or_unlimited_motors_are_rejected_where_they_matter(tmp_path):
    xml = open(ARM_XML).read()
    one_sided = tmp_path / "one_sided.xml"
    one_sided.write_text(xml.replace('<motor name="w2_motor" joint="w2" ctrlrange="-15 15"/>',
                                     '<motor name="w2_motor" joint="w2" ctrlrange="0 15"/>'))
    with pytest.raises(ParameterError, match="the actuator of joint 'w2' must push both ways"):
        make_generic(str(one_sided), dq_max=BAXTER_DQ, ddq_max=BAXTER_DDQ)
    unlimited = tmp_path / "unlimited.xml"
    unlimited.write_text(xml.replace('<motor name="w2_motor" joint="w2" ctrlrange="-15 15"/>',
                                     '<motor name="w2_motor" joint="w2" ctrllimited="false"/>'))
    with pytest.raises(ParameterError, match=esc("the actuator of joint 'w2' must have a torque limit: it has none in "
                                                 "the model (actuator forcerange or joint actuatorfrcrange); pass "
                                                 "torque_limits=[...] (N m per joint, e.g. the datasheet's) or "
                                                 "ddq_max. Got: torque_limits None")):
        make_generic(str(unlimited), dq_max=BAXTER_DQ)
    make_generic(str(unlimited), dq_max=BAXTER_DQ, ddq_max=BAXTER_DDQ)  # nothing needs the limit then


def test_torque_check_script_quick_run_prints_a_reduction(capsys):
    from benchmarks.safety import panda_torque_check as module
    module.main(["--samples", "300", "--refine-starts", "2", "--refine-steps", "50", "--seeds", "0"])
    out = capsys.readouterr().out
    line = next(x for x in out.splitlines() if x.startswith("smallest factor over the seeds:"))
    assert 0.0 < float(line.split(":")[1]) < 1.0  # the published ddq_max is not deliverable everywhere
    assert "at rest, max |gravity|" in out and "worst required / limit on its kernel at a fresh seed" in out
    assert "box: smallest factor over the seeds:" in out


@pytest.mark.parametrize("make", [lambda: gym.make("SafeJoints/PandaReach-v0").unwrapped,
                                  lambda: make_generic(ARM_XML, dq_max=BAXTER_DQ, ddq_max=BAXTER_DDQ).unwrapped])
def test_pickle_round_trip_rebuilds_the_same_env(make):
    import pickle

    env = make()
    clone = pickle.loads(pickle.dumps(env))
    assert type(clone) is type(env) and clone.joint_limits == env.joint_limits
    assert np.array_equal(clone.reset(seed=1)[0], env.reset(seed=1)[0])
