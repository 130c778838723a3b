"""Disturbance models, their configuration, and the forces the DisturbanceWrapper applies."""

from __future__ import annotations

import gymnasium as gym
import mujoco
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import envs
import safe_joints
from envs import DisturbanceWrapper, make_disturbance
from envs.disturbances import DISTURBANCES, AdversarialDisturbance
from safe_joints import JointLimits, ParameterError

BOUNDED_SPECS = [
    {"type": "none"},
    {"type": "uniform", "wbar": [1.0, 2.0, 0.5]},
    {"type": "constant", "value": [0.3, -1.0, 0.0], "wbar": 1.0},
    {"type": "worst_case", "wbar": 1.5},
    {"type": "worst_case", "wbar": 1.5, "sign": -1},
    {"type": "adversarial", "wbar_fraction": 0.33},
    {"type": "impulse", "wbar": 2.0, "probability": 0.3},
    {"type": "periodic", "wbar": [1.0, 2.0, 3.0], "frequency": 2.0},
    {"type": "periodic", "wbar_fraction": 0.1, "frequency": 0.5, "phase": 1.0},
    {"type": "gaussian", "wbar": 1.0, "sigma": 3.0},
    {"type": "gaussian", "wbar_fraction": [0.1, 0.2, 0.3]},
]
DDQ_MAX = np.array([10.0, 20.0, 30.0])
RANGES = np.array([[-2.0, 2.0], [-1.0, 3.0], [-np.inf, np.inf]])


def test_every_type_has_a_bounded_spec_here():
    assert {s["type"] for s in BOUNDED_SPECS} == set(DISTURBANCES)


@settings(max_examples=60, deadline=None)
@given(
    spec=st.sampled_from(BOUNDED_SPECS),
    seed=st.integers(0, 2**32 - 1),
    q=st.lists(st.floats(-5, 5), min_size=3, max_size=3),
    dq=st.lists(st.floats(-10, 10), min_size=3, max_size=3),
    t=st.floats(0, 100),
)
def test_samples_never_exceed_bound(spec, seed, q, dq, t):
    rng = np.random.default_rng(seed)
    disturbance = make_disturbance(spec)
    disturbance.reset(rng, 3, ddq_max=DDQ_MAX)
    bound = disturbance.bound
    assert bound.shape == (3,) and np.all(bound >= 0)
    for k in range(20):
        w = disturbance.sample(rng, np.array(q), np.array(dq), RANGES, t + 0.01 * k)
        assert w.shape == (3,) and w.dtype == np.float64 and np.all(np.isfinite(w))
        assert np.all(np.abs(w) <= bound)


def test_wbar_fraction_is_a_fraction_of_ddq_max():
    d = make_disturbance("uniform", wbar_fraction=0.33)
    d.configure(3, DDQ_MAX)
    assert np.allclose(d.bound, 0.33 * DDQ_MAX)
    env = DisturbanceWrapper(gym.make("SafeJoints/ArmReach-v0"), {"type": "worst_case", "wbar_fraction": 0.33})
    _, info = env.reset(seed=0)
    assert np.allclose(info["disturbance_bound"], 0.33 * env.unwrapped.joint_limits.ddq_max)
    _, _, _, _, info = env.step(env.action_space.sample())
    assert info["disturbance"].shape == (5, 7)
    assert np.array_equal(info["disturbance"], np.tile(info["disturbance_bound"], (5, 1)))


def test_adversarial_pushes_toward_the_approached_limit():
    d = AdversarialDisturbance(wbar=[1.0, 2.0, 3.0, 4.0])
    d.configure(4)
    limits = JointLimits([-2, -2, -2, -2], [2, 2, 2, 2], 5, 10)
    rng = np.random.default_rng(0)
    q = np.array([0.5, -0.5, 0.5, -0.5])
    assert np.array_equal(d.sample(rng, q, np.array([1.0, 1.0, -1.0, -1.0]), limits, 0.0), [1, 2, -3, -4])
    # at rest: toward the nearer limit (upper for q > 0, lower for q < 0, upper on a tie)
    assert np.array_equal(d.sample(rng, np.array([0.5, -0.5, 0.0, 1.9]), np.zeros(4), limits, 0.0), [1, -2, 3, 4])
    # ranges as an (n, 2) array, and unlimited joints at rest get +wbar
    ranges = np.array([[-2, 2], [-2, 2], [-np.inf, np.inf], [0, 1]])
    assert np.array_equal(d.sample(rng, np.array([1.5, -1.5, -7.0, 0.2]), np.zeros(4), ranges, 0.0), [1, -2, 3, -4])


def test_periodic_impulse_constant_values():
    rng = np.random.default_rng(0)
    p = make_disturbance("periodic", wbar=2.0, frequency=0.5, phase=0.25)
    p.reset(rng, 2)
    assert np.allclose(p.sample(rng, np.zeros(2), np.zeros(2), None, 0.3), 2.0 * np.sin(2 * np.pi * 0.5 * 0.3 + 0.25))
    never = make_disturbance("impulse", wbar=1.0, probability=0.0)
    always = make_disturbance("impulse", wbar=1.0, probability=1.0)
    never.reset(rng, 50)
    always.reset(rng, 50)
    assert not np.any(never.sample(rng, np.zeros(50), np.zeros(50), None, 0.0))
    kicks = always.sample(rng, np.zeros(50), np.zeros(50), None, 0.0)
    assert np.all(np.abs(kicks) == 1.0) and 0 < np.sum(kicks > 0) < 50
    c = make_disturbance({"type": "constant", "value": [0.5, -0.25]})
    c.reset(rng, 2)
    assert np.array_equal(c.bound, [0.5, 0.25]) and np.array_equal(c.sample(rng, 0, 0, None, 0), [0.5, -0.25])


def test_config_round_trips():
    for spec in BOUNDED_SPECS:
        d = make_disturbance(spec)
        assert make_disturbance(d.config).config == d.config
        assert d.config["type"] == spec["type"]
    assert make_disturbance("uniform", wbar=1.0).config == {"type": "uniform", "wbar": 1.0, "wbar_fraction": None}
    assert make_disturbance({"type": "uniform", "wbar": 1.0}, wbar=2.0).wbar == 2.0


@pytest.mark.parametrize(
    ("call", "match"),
    [
        (lambda: make_disturbance("brownian", wbar=1.0), r"disturbance type must be one of \[.*'uniform'"),
        (
            lambda: make_disturbance("uniform", wbar=1.0, sigma=1.0),
            r"keys must be among \['wbar', 'wbar_fraction'\]. Got: unknown key 'sigma'",
        ),
        (lambda: make_disturbance({"wbar": 1.0}), "must have a 'type' key"),
        (lambda: make_disturbance("uniform"), "exactly one of wbar"),
        (lambda: make_disturbance("uniform", wbar=1.0, wbar_fraction=0.1), "exactly one of wbar"),
        (lambda: make_disturbance("impulse", wbar=1.0, probability=2.0), "probability must be a number in"),
        (lambda: make_disturbance("periodic", wbar=1.0, frequency=0.0), "frequency must be a positive"),
        (lambda: make_disturbance("worst_case", wbar=1.0, sign=0), "sign must be"),
        (lambda: make_disturbance("constant"), "must include the required"),
        (lambda: make_disturbance("uniform", wbar=-1.0).configure(2), "wbar must be finite and within"),
        (
            lambda: make_disturbance("uniform", wbar=[1.0, 2.0]).configure(3),
            r"wbar must be a scalar or have shape \(3,\)",
        ),
        (lambda: make_disturbance("uniform", wbar_fraction=1.0).configure(3, DDQ_MAX),
         "wbar_fraction must be finite and within"),
        (lambda: make_disturbance("uniform", wbar_fraction=0.1).configure(3),
         "wbar_fraction must come with known acceleration limits"),
        (lambda: make_disturbance("constant", value=2.0, wbar=1.0).configure(1), r"\|value\| <= wbar"),
        (lambda: make_disturbance("uniform", wbar=1.0).bound, "must be reset"),
    ],
)
def test_config_errors(call, match):
    with pytest.raises(ParameterError, match=match):
        call()


_RENAMED = r"alpha was renamed: pass wbar_fraction \(the disturbance bound as a fraction of ddq_max\)\. Got: alpha=0\.3"


@pytest.mark.parametrize("call", [
    lambda: make_disturbance("uniform", alpha=0.3),
    lambda: make_disturbance({"type": "impulse", "alpha": 0.3}),
    lambda: envs.UniformDisturbance(alpha=0.3),
    lambda: envs.ConstantDisturbance(1.0, alpha=0.3),
    lambda: DisturbanceWrapper(gym.make("SafeJoints/SingleJoint-v0"), {"type": "uniform", "alpha": 0.3}),
])
def test_the_old_alpha_names_wbar_fraction(call):
    with pytest.raises(ParameterError, match=_RENAMED):
        call()


def test_wrapper_config_errors():
    with pytest.raises(ParameterError, match="wbar_fraction must come with known acceleration limits"):
        DisturbanceWrapper(gym.make("Pusher-v5"), {"type": "uniform", "wbar_fraction": 0.3})
    with pytest.raises(ParameterError, match="joints must name joints of the model"):
        DisturbanceWrapper(gym.make("Pusher-v5"), "none", joints=["elbow"])
    with pytest.raises(safe_joints.UnsupportedEnvError):
        DisturbanceWrapper(gym.make("CartPole-v1"), "none")


def _one_substep_velocity_change(env, qpos, qvel):
    u = env.unwrapped
    u.set_state(qpos, qvel)
    _, _, _, _, info = env.step(np.zeros(env.action_space.shape, dtype=np.float32))
    return u.data.qvel.copy() - qvel, info


@pytest.mark.parametrize(
    ("env_id", "kwargs"),
    [("SafeJoints/ArmReach-v0", {}), ("Pusher-v5", {}), ("SafeJoints/SingleJoint-v0", {"no_damping": True})],
)
def test_applied_force_changes_joint_acceleration_by_w(env_id, kwargs):
    """Same state, zero ctrl, one substep, with and without w: (dqvel_w - dqvel_0) / h == w.

    Euler (ArmReach, Pusher-v5 with damping and armature) treats damping implicitly, which the
    force accounts for. Under RK4 the comparison is exact only without velocity-dependent forces
    (the disturbed trajectory's stage velocities differ), hence no damping for SingleJoint; see
    the next test for RK4 with damping."""
    runs = []
    for spec in ("none", {"type": "uniform", "wbar": 3.0}):
        env = DisturbanceWrapper(gym.make(env_id, frame_skip=1), spec)
        env.reset(seed=11)
        if kwargs.get("no_damping"):
            env.unwrapped.model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_DAMPER)
        runs.append(env)
    u = runs[0].unwrapped
    sel = runs[1].selection
    rng = np.random.default_rng(0)
    qpos, qvel = u.init_qpos.copy(), u.init_qvel.copy()
    qpos[sel.qpos_ids] = rng.uniform(*(0.7 * sel.ranges.T + 0.3 * sel.ranges.mean(axis=1)))
    qvel[sel.dof_ids] = rng.uniform(-1, 1, sel.n)
    dv0, _ = _one_substep_velocity_change(runs[0], qpos, qvel)
    dv1, info = _one_substep_velocity_change(runs[1], qpos, qvel)
    arm_roots = u.model.body_rootid[u.model.jnt_bodyid[sel.joint_ids]]
    contact_roots = u.model.body_rootid[u.model.geom_bodyid[runs[1].unwrapped.data.contact.geom]]
    assert not np.isin(contact_roots, arm_roots).any()  # nothing touches the disturbed joints' chain
    w = info["disturbance"][0]
    h = u.model.opt.timestep
    assert np.all(np.abs(w) > 0)
    assert np.allclose((dv1 - dv0)[sel.dof_ids] / h, w, rtol=0, atol=1e-6)
    other = np.setdiff1d(np.arange(u.model.nv), sel.dof_ids)
    assert np.allclose((dv1 - dv0)[other], 0.0, atol=1e-12)
    assert np.array_equal(runs[1].unwrapped.data.qfrc_applied, np.zeros(u.model.nv))  # restored


def test_rk4_disturbance_is_an_acceleration_at_every_stage():
    """SingleJoint with damping, zero ctrl: I ddq = -d dq + I w. MuJoCo's RK4 step must equal a
    hand-written RK4 step of that ODE (which it does only if w is added at each stage)."""
    env = DisturbanceWrapper(gym.make("SafeJoints/SingleJoint-v0", frame_skip=1), {"type": "uniform", "wbar": 3.0})
    env.reset(seed=2)
    u = env.unwrapped
    inertia, damping, h = 0.1, float(u.model.dof_damping[0]), u.model.opt.timestep
    q0, v0 = 0.3, -1.2
    u.set_state(np.array([q0]), np.array([v0]))
    _, _, _, _, info = env.step(np.zeros(1, dtype=np.float32))
    w = info["disturbance"][0, 0]

    def f(x):
        return np.array([x[1], -damping / inertia * x[1] + w])

    x = np.array([q0, v0])
    k1 = f(x)
    k2 = f(x + 0.5 * h * k1)
    k3 = f(x + 0.5 * h * k2)
    k4 = f(x + h * k3)
    expected = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    assert np.allclose([u.data.qpos[0], u.data.qvel[0]], expected, rtol=0, atol=1e-12)


def test_stacked_disturbances_add_up():
    """Two wrappers on one env: the joint acceleration changes by the sum of both (Euler, one substep)."""
    c1, c2 = np.linspace(-2, 2, 7), np.full(7, 0.5)

    def velocity_change(*values):
        env = gym.make("SafeJoints/ArmReach-v0", frame_skip=1)
        for value in values:
            env = DisturbanceWrapper(env, {"type": "constant", "value": value})
        env.reset(seed=0, options={"qpos": np.full(7, 0.5), "qvel": np.full(7, 0.3)})
        dq0 = env.unwrapped.joint_velocities
        env.step(np.zeros(7, dtype=np.float32))
        return (env.unwrapped.joint_velocities - dq0) / env.unwrapped.model.opt.timestep

    assert np.allclose(velocity_change(c1, c2) - velocity_change(), c1 + c2, atol=1e-6)


def test_wrapper_keeps_the_envs_own_applied_forces():
    env = DisturbanceWrapper(gym.make("SafeJoints/ArmReach-v0"), {"type": "uniform", "wbar": 1.0})
    env.reset(seed=0)
    base = np.linspace(-1, 1, 7)
    env.unwrapped.data.qfrc_applied[:] = base
    env.step(np.zeros(7, dtype=np.float32))
    assert np.array_equal(env.unwrapped.data.qfrc_applied, base)


@pytest.mark.skipif(not hasattr(safe_joints, "SafeJointsWrapper"), reason="SafeJointsWrapper not available yet")
@pytest.mark.parametrize("outer", ["disturbance", "safety"])
def test_composes_with_safe_joints_wrapper(outer):
    """Both hooks share one substep loop, in either order: the safety wrapper's zero acceleration
    command leaves exactly the disturbance as the joint acceleration (Euler, one substep)."""
    base = gym.make("SafeJoints/ArmReach-v0", frame_skip=1)
    wbar = 0.2 * base.unwrapped.joint_limits.ddq_max
    spec = {"type": "uniform", "wbar_fraction": 0.2}
    if outer == "disturbance":
        env = DisturbanceWrapper(safe_joints.SafeJointsWrapper(base, wbar=wbar), spec)
    else:
        env = safe_joints.SafeJointsWrapper(DisturbanceWrapper(base, spec), wbar=wbar)
    env.reset(seed=0, options={"qpos": np.full(7, 0.5), "qvel": np.zeros(7)})
    u = env.unwrapped
    dq0 = u.joint_velocities
    _, _, _, _, info = env.step(np.zeros(7, dtype=np.float32))
    w = info["disturbance"][0]
    assert np.allclose(info["acceleration"], 0.0)
    assert np.allclose((u.joint_velocities - dq0) / u.model.opt.timestep, w, atol=1e-6)
    assert np.all(np.abs(w) > 0) and not info["saturated"]


def test_public_names():
    for name in envs.__all__:
        assert hasattr(envs, name)
