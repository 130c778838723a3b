"""safe_joints.impacts: the inelastic-impact amplification against an independent computation.

The reference solves each impact as the constrained least-change problem it is (the KKT system
``[[Mt, J^T], [J, 0]] [dq+, lambda] = [Mt dq, 0]``) for every sign vertex of the velocity box, with
the contact Jacobian from finite differences of the contact point carried by its body: no
projector, no ``mj_jac``, nothing shared with the code under test but MuJoCo's mass matrix.
"""

from __future__ import annotations

import itertools

import gymnasium as gym
import mujoco
import numpy as np
import pytest

from safe_joints import ImpactMargin, ParameterError, estimate_impact_margin, impact_amplification

# A 3-dof arm above a floor: two pitch hinges and a roll hinge carrying a sideways finger, so that
# an impact of the finger couples all three joints (friction rows included).
ARM = """
<mujoco>
  <option timestep="0.005"/>
  <worldbody>
    <geom name="floor" type="plane" size="2 2 0.1"/>
    <body name="upper" pos="0 0 0.5">
      <joint name="shoulder" type="hinge" axis="0 1 0" range="-3 3" damping="0.5"/>
      <geom type="capsule" fromto="0 0 0 0.4 0 0" size="0.03" mass="2" contype="0" conaffinity="0"/>
      <body name="lower" pos="0.4 0 0">
        <joint name="elbow" type="hinge" axis="0 1 0" range="-3 3" damping="0.1"/>
        <geom type="capsule" fromto="0 0 0 0.3 0 0" size="0.02" mass="0.5" contype="0" conaffinity="0"/>
        <body name="hand" pos="0.3 0 0">
          <joint name="roll" type="hinge" axis="1 0 0" range="-3 3"/>
          <geom name="finger" type="capsule" fromto="0 0 0 0 0.12 -0.05" size="0.01" mass="0.05"/>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor joint="shoulder" ctrlrange="-5 5"/>
    <motor joint="elbow" ctrlrange="-5 5"/>
    <motor joint="roll" ctrlrange="-1 1"/>
  </actuator>
</mujoco>
"""
DOFS = np.array([0, 1, 2])


def _touching(model: mujoco.MjModel, elbow: float, roll: float) -> mujoco.MjData:
    """The first shoulder angle (0.002 rad steps down from level) at which the finger touches the floor."""
    data = mujoco.MjData(model)
    for shoulder in np.arange(0.0, 1.6, 0.002):
        data.qpos[:] = shoulder, elbow, roll
        mujoco.mj_forward(model, data)
        if data.ncon:
            return data
    raise AssertionError("the finger never reaches the floor")


def _fd_jacobian(model: mujoco.MjModel, data: mujoco.MjData, con, eps: float = 1e-6) -> np.ndarray:
    """``(3, nv)`` world-frame Jacobian of the contact point fixed to the finger's body, by central
    differences of its position (the floor does not move)."""
    body = model.geom_bodyid[con.geom2] if model.geom_bodyid[con.geom2] else model.geom_bodyid[con.geom1]
    local = data.xmat[body].reshape(3, 3).T @ (con.pos - data.xpos[body])
    probe = mujoco.MjData(model)
    jac = np.zeros((3, model.nv))
    for k in range(model.nv):
        points = []
        for sign in (1.0, -1.0):
            probe.qpos[:] = data.qpos
            probe.qpos[k] += sign * eps
            mujoco.mj_kinematics(model, probe)
            points.append(probe.xpos[body] + probe.xmat[body].reshape(3, 3) @ local)
        jac[:, k] = (points[0] - points[1]) / (2 * eps)
    return jac


def _reference(model: mujoco.MjModel, data: mujoco.MjData, dq_max: np.ndarray) -> np.ndarray:
    """Largest ``|dq+_i| / dq_max_i`` over the vertices ``dq = ±dq_max``, frictionless and sticking."""
    full = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, full)
    mt = full + np.diag(model.opt.timestep * model.dof_damping)  # Euler: damping is implicit
    jacs = [_fd_jacobian(model, data, data.contact[i]) for i in range(data.ncon)]
    normals = [data.contact[i].frame[:3] for i in range(data.ncon)]
    worst = np.zeros(model.nv)
    for rows in (np.array([n @ j for n, j in zip(normals, jacs)]), np.vstack(jacs)):
        k = rows.shape[0]
        kkt = np.block([[mt, rows.T], [rows, np.zeros((k, k))]])
        for signs in itertools.product((-1.0, 1.0), repeat=model.nv):
            dq = np.array(signs) * dq_max
            post = np.linalg.lstsq(kkt, np.concatenate([mt @ dq, np.zeros(k)]), rcond=None)[0][: model.nv]
            worst = np.maximum(worst, np.abs(post) / dq_max)
    return worst


@pytest.mark.parametrize("elbow, roll", [(0.3, 0.0), (0.8, 0.6), (1.2, -0.9), (0.5, 2.0), (0.0, -2.5)])
@pytest.mark.parametrize("dq_max", [np.ones(3), np.array([0.5, 1.0, 3.0])])
def test_amplification_equals_the_worst_vertex_of_the_kkt_impact(elbow, roll, dq_max):
    model = mujoco.MjModel.from_xml_string(ARM)
    data = _touching(model, elbow, roll)
    expected = _reference(model, data, dq_max)
    np.testing.assert_allclose(impact_amplification(model, data, DOFS, dq_max), expected, rtol=1e-5, atol=1e-7)
    assert expected.max() > 1.0  # the roll joint is thrown faster than it went: a case that matters


def test_amplification_is_one_without_contact():
    model = mujoco.MjModel.from_xml_string(ARM)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)  # level arm, 0.5 m above the floor
    assert data.ncon == 0
    np.testing.assert_array_equal(impact_amplification(model, data, DOFS, 1.0), np.ones(3))


def test_a_contact_off_the_controlled_trees_is_ignored():
    floor = '<geom name="floor" type="plane" size="2 2 0.1"/>'
    puck = '<body name="puck" pos="1 1 0.02"><freejoint/><geom type="box" size="0.02 0.02 0.02" mass="0.1"/></body>'
    xml = ARM.replace(floor, floor + puck)
    model = mujoco.MjModel.from_xml_string(xml)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    assert data.ncon > 0  # the puck rests on the floor, the arm touches nothing
    np.testing.assert_array_equal(impact_amplification(model, data, model.jnt_dofadr[1:], 1.0), np.ones(3))


class _ArmEnv(gym.Env):
    """The arm as a minimal MuJoCo env (what estimate_impact_margin reads: model, data, frame_skip, reset)."""

    def __init__(self):
        self.model = mujoco.MjModel.from_xml_string(ARM)
        self.data = mujoco.MjData(self.model)
        self.frame_skip = 4

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[:] = self.np_random.uniform(-1.0, 1.0, 3)
        mujoco.mj_forward(self.model, self.data)
        return np.zeros(1), {}


def test_estimate_is_the_bound_of_its_worst_state():
    env = _ArmEnv()
    result = estimate_impact_margin(env, [1.0, 2.0, 4.0], steps=600, episode_steps=30, seed=3)
    assert isinstance(result, ImpactMargin) and result.joints == ("shoulder", "elbow", "roll")
    assert result.contact_substeps > 0 and result.substeps == 2400
    assert result.scale == pytest.approx(1.0 / result.amplification.max())
    np.testing.assert_allclose(result.velocity_margin, (1.0 - result.scale) * np.array([1.0, 2.0, 4.0]))
    data = mujoco.MjData(env.model)
    data.qpos[:] = result.worst_qpos
    mujoco.mj_forward(env.model, data)  # the worst state again: its own amplification gives the scale
    assert impact_amplification(env.model, data, DOFS, result.dq_max).max() == pytest.approx(1.0 / result.scale)


def test_pusher_needs_a_margin_and_reacher_none():
    pusher = estimate_impact_margin(gym.make("Pusher-v5"), 1.0, steps=3000, seed=0)
    assert pusher.contact_substeps > 0 and 0.0 < pusher.scale < 1.0
    reacher = estimate_impact_margin(gym.make("Reacher-v5"), 5.0, steps=500, seed=0)
    assert reacher.contact_substeps == 0 and reacher.scale == 1.0
    np.testing.assert_array_equal(reacher.velocity_margin, np.zeros(2))


@pytest.mark.parametrize("kwargs, match", [
    (dict(dq_max="fast"), r"dq_max must be a positive number or an array of shape \(3,\)\. Got: 'fast'"),
    (dict(dq_max=[1.0, -1.0, 1.0]), r"dq_max must be positive and finite, rad/s\. Got: \[1\.0, -1\.0, 1\.0\]"),
    (dict(dq_max=1.0, steps=0), r"steps must be a positive integer\. Got: 0"),
    (dict(dq_max=1.0, episode_steps=2.5), r"episode_steps must be a positive integer\. Got: 2\.5"),
])
def test_estimate_rejects_bad_arguments(kwargs, match):
    with pytest.raises(ParameterError, match=match):
        estimate_impact_margin(_ArmEnv(), **kwargs)


def test_estimate_rejects_an_env_without_mujoco():
    with pytest.raises(ParameterError, match=r"env must be a MuJoCo env \(env\.unwrapped\.model and \.data\)\. "
                                             r"Got: CartPoleEnv"):
        estimate_impact_margin(gym.make("CartPole-v1"), 1.0)


def test_amplification_rejects_bad_dofs():
    model = mujoco.MjModel.from_xml_string(ARM)
    with pytest.raises(ParameterError, match=r"dofs must be dof addresses in \[0, 3\)\. Got: \[0, 3\]"):
        impact_amplification(model, mujoco.MjData(model), [0, 3], 1.0)
