"""safe_joints.engine.impact_margin: the inelastic-impact amplification against an independent computation.

The references solve each impact as the constrained least-change problem it is: the KKT system
``[[W, J^T], [J, 0]] [dq+, lambda] = [W dq, 0]`` for every sign vertex of the velocity box, and,
for several contacts that may separate, the inequality-constrained problem (``J_n dq+ >= 0``, its
unique solution found by checking the KKT conditions of every active set) at random velocities;
contact Jacobians come from finite differences of the contact point carried by each body. They
share with the code under test MuJoCo's mass matrix, the contact frames and the modelling choices
(the metrics ``M`` and ``M + h D``, frictionless and sticking rows), not the projector or ``mj_jac``.
"""

from __future__ import annotations

import itertools

import gymnasium as gym
import mujoco
import numpy as np
import pytest

from safe_joints import ImpactMargin, ParameterError, estimate_impact_margin, impact_amplification


def _arm(finger: str = '<geom name="finger" type="capsule" fromto="0 0 0 0 0.12 -0.05" size="0.01" mass="0.05"/>',
         extra: str = "") -> str:
    """A 5-dof arm above a floor: two pitch hinges, a roll, a wrist pitch and a yaw carrying a sideways
    finger, so that an impact of the finger couples every joint and a sticking contact (3 rows) leaves
    the arm free to move (``extra``: more bodies in the world)."""
    return f"""
<mujoco>
  <option timestep="0.005"/>
  <worldbody>
    <geom name="floor" type="plane" size="2 2 0.1"/>
    {extra}
    <body name="upper" pos="0 0 0.5">
      <joint name="shoulder" type="hinge" axis="0 1 0" range="-3 3" damping="0.5"/>
      <geom type="capsule" fromto="0 0 0 0.4 0 0" size="0.03" mass="2" contype="0" conaffinity="0"/>
      <body name="lower" pos="0.4 0 0">
        <joint name="elbow" type="hinge" axis="0 1 0" range="-3 3" damping="0.1"/>
        <geom type="capsule" fromto="0 0 0 0.3 0 0" size="0.02" mass="0.5" contype="0" conaffinity="0"/>
        <body name="hand" pos="0.3 0 0">
          <joint name="roll" type="hinge" axis="1 0 0" range="-3 3"/>
          <joint name="flex" type="hinge" axis="0 1 0" range="-3 3" damping="0.05"/>
          <joint name="yaw" type="hinge" axis="0 0 1" range="-3 3"/>
          <geom type="sphere" size="0.015" mass="0.1" contype="0" conaffinity="0"/>
          {finger}
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor joint="shoulder" ctrlrange="-5 5"/>
    <motor joint="elbow" ctrlrange="-5 5"/>
    <motor joint="roll" ctrlrange="-1 1"/>
    <motor joint="flex" ctrlrange="-1 1"/>
    <motor joint="yaw" ctrlrange="-1 1"/>
  </actuator>
</mujoco>
"""


ARM = _arm()
DOFS = np.arange(5)


def _touching(model: mujoco.MjModel, pose: tuple[float, ...], first_dof: int = 0, contacts: int = 1) -> mujoco.MjData:
    """The first shoulder angle (0.002 rad steps down from level) at which the arm touches something
    at ``contacts`` points or more, the other arm joints at ``pose`` (its qpos starts at ``first_dof``)."""
    data = mujoco.MjData(model)
    for shoulder in np.arange(0.0, 1.6, 0.002):
        data.qpos[first_dof:first_dof + 5] = shoulder, *pose
        mujoco.mj_forward(model, data)
        if data.ncon >= contacts:
            return data
    raise AssertionError("the finger never reaches the floor")


def _point_jacobian(model: mujoco.MjModel, data: mujoco.MjData, body: int, point: np.ndarray,
                    eps: float = 1e-6) -> np.ndarray:
    """``(3, nv)`` world-frame Jacobian of ``point`` fixed to ``body``, by central differences of its
    position over every qpos entry (the models here have hinge and slide joints only: nq == nv)."""
    jac = np.zeros((3, model.nv))
    if body == 0:
        return jac
    local = data.xmat[body].reshape(3, 3).T @ (point - data.xpos[body])
    probe = mujoco.MjData(model)
    for k in range(model.nv):
        points = []
        for sign in (1.0, -1.0):
            probe.qpos[:] = data.qpos
            probe.qpos[k] += sign * eps
            mujoco.mj_kinematics(model, probe)
            points.append(probe.xpos[body] + probe.xmat[body].reshape(3, 3) @ local)
        jac[:, k] = (points[0] - points[1]) / (2 * eps)
    return jac


def _contact_jacobians(model: mujoco.MjModel, data: mujoco.MjData) -> list[np.ndarray]:
    """Per contact, ``(3, nv)``: the relative velocity's Jacobian in the contact frame (row 0: normal)."""
    out = []
    for i in range(data.ncon):
        con = data.contact[i]
        rel = (_point_jacobian(model, data, model.geom_bodyid[con.geom2], con.pos)
               - _point_jacobian(model, data, model.geom_bodyid[con.geom1], con.pos))
        out.append(con.frame.reshape(3, 3) @ rel)
    return out


def _metrics(model: mujoco.MjModel, data: mujoco.MjData) -> list[np.ndarray]:
    full = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, full)
    return [full, full + np.diag(model.opt.timestep * model.dof_damping)]  # Euler: damping is implicit


def _kkt_post(w: np.ndarray, rows: np.ndarray, dq: np.ndarray) -> np.ndarray:
    k, nv = rows.shape[0], w.shape[0]
    kkt = np.block([[w, rows.T], [rows, np.zeros((k, k))]])
    return np.linalg.lstsq(kkt, np.concatenate([w @ dq, np.zeros(k)]), rcond=None)[0][:nv]


def _reference(model: mujoco.MjModel, data: mujoco.MjData, dofs: np.ndarray, dq_max: np.ndarray) -> np.ndarray:
    """One contact: the largest ``|dq+_i| / dq_max_i`` over the vertices ``dq = ±dq_max`` of ``dofs``
    (the other dofs at rest), frictionless and sticking, both metrics (and 1: no impulse)."""
    (jac,) = _contact_jacobians(model, data)
    worst = np.ones(dofs.size)
    for w in _metrics(model, data):
        for rows in (jac[:1], jac):
            for signs in itertools.product((-1.0, 1.0), repeat=dofs.size):
                dq = np.zeros(model.nv)
                dq[dofs] = np.array(signs) * dq_max
                worst = np.maximum(worst, np.abs(_kkt_post(w, rows, dq)[dofs]) / dq_max)
    return worst


def _unilateral_post(w: np.ndarray, normals: np.ndarray, dq: np.ndarray) -> np.ndarray:
    """The frictionless inelastic impact with contacts that only push: ``argmin |x - dq|_w`` subject to
    ``normals x >= 0``, from the active set whose solution meets every KKT condition."""
    k = normals.shape[0]
    for size in range(k + 1):
        for active in itertools.combinations(range(k), size):
            rows = normals[list(active)]
            if size == 0:
                x, lam = dq.copy(), np.zeros(0)
            else:
                kkt = np.block([[w, rows.T], [rows, np.zeros((size, size))]])
                sol = np.linalg.lstsq(kkt, np.concatenate([w @ dq, np.zeros(size)]), rcond=None)[0]
                x, lam = sol[: w.shape[0]], -sol[w.shape[0]:]
            if (normals @ x >= -1e-10).all() and (lam >= -1e-10).all():
                return x
    raise AssertionError("no active set satisfies the KKT conditions")


@pytest.mark.parametrize("pose", [(0.3, 0.0, 0.0, 0.0), (0.8, 0.6, 0.3, -0.4), (1.2, -0.9, -0.5, 0.8),
                                  (0.5, 2.0, 0.2, 1.5), (0.0, -2.5, 0.9, -1.0)])
@pytest.mark.parametrize("dq_max", [np.ones(5), np.array([0.5, 1.0, 3.0, 2.0, 1.5])])
def test_amplification_equals_the_worst_vertex_of_the_kkt_impact(pose, dq_max):
    model = mujoco.MjModel.from_xml_string(ARM)
    data = _touching(model, pose)
    assert data.ncon == 1
    expected = _reference(model, data, DOFS, dq_max)
    np.testing.assert_allclose(impact_amplification(model, data, DOFS, dq_max), expected, rtol=1e-5, atol=1e-7)
    assert expected.max() > 1.0  # a joint is thrown faster than it went: a case that matters


def test_several_contacts_bound_the_unilateral_impact_at_random_velocities():
    """A box hand lands on an edge: two contacts, one of which may separate for a given velocity; the
    true impact never leaves a joint faster than ``F`` allows, and comes close to it."""
    palm = '<geom name="palm" type="box" size="0.05 0.03 0.01" mass="0.05"/>'
    model = mujoco.MjModel.from_xml_string(_arm(finger=palm))
    rng = np.random.default_rng(0)
    closest = 0.0
    for pose in [(0.9, 0.0, 0.0, 0.0), (0.7, 0.1, -0.2, 0.3), (1.0, -0.05, 0.4, 0.0)]:
        data = _touching(model, pose, contacts=2)
        dq_max = np.ones(5)
        bound = impact_amplification(model, data, DOFS, dq_max)
        normals = np.array([jac[0] for jac in _contact_jacobians(model, data)])
        for w in _metrics(model, data):
            for _ in range(300):
                dq = rng.choice([-1.0, 1.0], 5) * rng.uniform(0.5, 1.0, 5)
                post = np.abs(_unilateral_post(w, normals, dq))
                assert (post <= bound + 1e-9).all()
                closest = max(closest, float((post / bound).max()))
    assert closest > 0.95, closest  # the bound is nearly reached (0.9998 with this seed)


def test_a_contact_with_another_moving_body_uses_the_relative_jacobian():
    """The finger hits a puck on two slide joints (another tree, held in the air: no other contact):
    the impulse moves the puck too, and the arm's amplification is that of the pair (the puck at rest
    before the impact)."""
    probe_model = mujoco.MjModel.from_xml_string(ARM)
    probe = mujoco.MjData(probe_model)
    probe.qpos[:] = 0.3, 0.3, 0.0, 0.0, 0.0
    mujoco.mj_forward(probe_model, probe)
    finger = probe_model.geom("finger").id
    tip = probe.geom_xpos[finger] + probe.geom_xmat[finger].reshape(3, 3) @ [0.0, 0.0, -0.065]  # the far end
    x, y, z = tip - [0.0, 0.0, 0.05]  # the puck's centre a little below it, above the floor
    puck = (f'<body name="puck" pos="{x} {y} {z}"><joint name="px" type="slide" axis="1 0 0"/>'
            '<joint name="py" type="slide" axis="0 1 0"/><geom type="box" size="0.04 0.04 0.02" mass="0.2"/></body>')
    model = mujoco.MjModel.from_xml_string(_arm(extra=puck))
    arm = model.jnt_dofadr[2:7]
    data = _touching(model, (0.3, 0.0, 0.0, 0.0), first_dof=2)
    bodies = {model.geom_bodyid[data.contact[0].geom1], model.geom_bodyid[data.contact[0].geom2]}
    assert data.ncon == 1 and model.body("puck").id in bodies, "the finger must touch the puck first"
    dq_max = np.ones(5)
    np.testing.assert_allclose(impact_amplification(model, data, arm, dq_max), _reference(model, data, arm, dq_max),
                               rtol=1e-5, atol=1e-7)


def test_amplification_is_one_without_contact():
    model = mujoco.MjModel.from_xml_string(ARM)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)  # level arm, 0.5 m above the floor
    assert data.ncon == 0
    np.testing.assert_array_equal(impact_amplification(model, data, DOFS, 1.0), np.ones(5))


def test_a_contact_off_the_controlled_trees_is_ignored():
    puck = '<body name="puck" pos="1 1 0.02"><freejoint/><geom type="box" size="0.02 0.02 0.02" mass="0.1"/></body>'
    model = mujoco.MjModel.from_xml_string(_arm(extra=puck))
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    assert data.ncon > 0  # the puck rests on the floor, the arm touches nothing
    np.testing.assert_array_equal(impact_amplification(model, data, model.jnt_dofadr[1:], 1.0), np.ones(5))


class _ArmEnv(gym.Env):
    """The arm as a minimal MuJoCo env (what estimate_impact_margin reads: model, data, frame_skip, reset)."""

    def __init__(self, integrator: str = "Euler"):
        self.model = mujoco.MjModel.from_xml_string(ARM.replace('timestep="0.005"',
                                                                f'timestep="0.005" integrator="{integrator}"'))
        self.data = mujoco.MjData(self.model)
        self.frame_skip = 4

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[:] = self.np_random.uniform(-1.0, 1.0, 5)
        mujoco.mj_forward(self.model, self.data)
        return np.zeros(1), {}


LIMITS = np.array([1.0, 2.0, 4.0, 3.0, 3.0])


@pytest.mark.parametrize("integrator", ["Euler", "RK4", "implicitfast"])
def test_estimate_is_the_bound_of_its_worst_state(integrator):
    env = _ArmEnv(integrator)
    result = estimate_impact_margin(env, LIMITS, steps=600, episode_steps=30, seed=3)
    assert isinstance(result, ImpactMargin) and result.joints == ("shoulder", "elbow", "roll", "flex", "yaw")
    assert result.contact_substeps > 0 and result.substeps == 2400
    assert result.scale == pytest.approx(1.0 / result.amplification.max())
    np.testing.assert_allclose(result.velocity_margin, (1.0 - result.scales) * LIMITS)
    data = mujoco.MjData(env.model)
    data.qpos[:] = result.worst_qpos
    mujoco.mj_forward(env.model, data)  # the worst state again: its own amplification gives the scale
    assert impact_amplification(env.model, data, DOFS, result.dq_max).max() == pytest.approx(1.0 / result.scale)


def test_pusher_needs_a_margin_and_reacher_none():
    pusher = estimate_impact_margin(gym.make("Pusher-v5"), 1.0, steps=3000, seed=0)
    assert pusher.contact_substeps > 0 and 0.0 < pusher.scale < 1.0
    # per joint: the shoulder pan's momentum hardly moves the others, so it may move faster than the rest
    assert pusher.scales[0] > pusher.scale + 0.3 and np.all(pusher.scales[1:] >= pusher.scale - 1e-12)
    reacher = estimate_impact_margin(gym.make("Reacher-v5"), 5.0, steps=500, seed=0)
    assert reacher.contact_substeps == 0 and reacher.scale == 1.0
    np.testing.assert_array_equal(reacher.velocity_margin, np.zeros(2))


@pytest.mark.parametrize("kwargs, match", [
    (dict(dq_max="fast"), r"dq_max must be a positive number or an array of shape \(5,\)\. Got: 'fast'"),
    (dict(dq_max=[1.0, -1.0, 1.0, 1.0, 1.0]),
     r"dq_max must be positive and finite, rad/s\. Got: \[1\.0, -1\.0, 1\.0, 1\.0, 1\.0\]"),
    (dict(dq_max=1.0, steps=0), r"steps must be a positive integer\. Got: 0"),
    (dict(dq_max=1.0, episode_steps=2.5), r"episode_steps must be a positive integer\. Got: 2\.5"),
    (dict(dq_max=1.0, seed=-1), r"seed must be a non-negative integer\. Got: -1"),
])
def test_estimate_rejects_bad_arguments(kwargs, match):
    with pytest.raises(ParameterError, match=match):
        estimate_impact_margin(_ArmEnv(), **kwargs)


@pytest.mark.parametrize("env, name", [(gym.make("CartPole-v1"), "CartPoleEnv"), ("not an env", "NoneType")])
def test_estimate_rejects_an_env_without_mujoco(env, name):
    with pytest.raises(ParameterError, match=r"env must be a MuJoCo env \(env\.unwrapped\.model and \.data\)\. "
                                             rf"Got: {name}"):
        estimate_impact_margin(env, 1.0)


@pytest.mark.parametrize("dofs, shown", [([0, 5], r"\[0, 5\]"), ([0.7], r"\[0\.7\]"), ("shoulder", "'shoulder'"),
                                         ([], r"\[\]")])
def test_amplification_rejects_bad_dofs(dofs, shown):
    model = mujoco.MjModel.from_xml_string(ARM)
    with pytest.raises(ParameterError, match=rf"dofs must be integer dof addresses in \[0, 5\)\. Got: {shown}"):
        impact_amplification(model, mujoco.MjData(model), dofs, 1.0)
