"""The registered environments: API conformance, determinism, task definition, torque sufficiency."""

from __future__ import annotations

import gymnasium as gym
import mujoco
import numpy as np
import pytest
from helpers import quiet_check_env

import envs
from envs import DisturbanceWrapper
from safe_joints import JointLimits, ParameterError

BAXTER = JointLimits(
    q_min=[-1.7016, -2.147, -3.0541, -0.05, -3.059, -1.5707, -3.059],
    q_max=[1.7016, 1.047, 3.0541, 2.618, 3.059, 2.094, 3.059],
    dq_max=[2, 2, 2, 2, 4, 4, 4],
    ddq_max=[12, 2, 30, 30, 30, 30, 30],
)
BAXTER_TORQUE = np.array([50, 60, 50, 50, 15, 15, 15], dtype=float)

EXPECTED = {
    # id: (integrator, timestep, frame_skip, n, max_episode_steps)
    "SafeJoints/SingleJoint-v0": (mujoco.mjtIntegrator.mjINT_RK4, 0.01, 10, 1, 50),
    "SafeJoints/ArmReach-v0": (mujoco.mjtIntegrator.mjINT_EULER, 0.01, 5, 7, 100),
    "SafeJoints/PandaReach-v0": (mujoco.mjtIntegrator.mjINT_IMPLICITFAST, 0.002, 25, 7, 100),
}


@pytest.mark.parametrize("env_id", envs.ENV_IDS)
def test_registered_env_has_documented_numbers(env_id):
    integrator, timestep, frame_skip, n, max_steps = EXPECTED[env_id]
    env = gym.make(env_id)
    u = env.unwrapped
    assert env.spec.max_episode_steps == max_steps
    assert int(u.model.opt.integrator) == int(integrator)
    assert u.model.opt.timestep == timestep and u.frame_skip == frame_skip
    assert u.metadata["render_fps"] == round(1 / u.dt)
    assert env.action_space.shape == (n,) and env.observation_space.shape == (4 * n,)
    assert isinstance(u.joint_limits, JointLimits) and u.joint_limits.n == n
    assert np.array_equal(u.model.jnt_range, np.stack([u.joint_limits.q_min, u.joint_limits.q_max], axis=1))
    assert not np.any(u.model.geom_contype) and not np.any(u.model.geom_conaffinity)
    assert u.__doc__ and all(s in u.__doc__ for s in ("## Action Space", "## Rewards", "## Version History"))


def test_single_joint_has_paper_limits_and_dt():
    u = gym.make("SafeJoints/SingleJoint-v0").unwrapped
    assert u.joint_limits == JointLimits(-2.0, 2.0, 5.0, 10.0)
    assert u.dt == pytest.approx(0.1)


def test_arm_reach_has_baxter_limits_and_torques():
    u = gym.make("SafeJoints/ArmReach-v0").unwrapped
    assert u.joint_limits == BAXTER
    assert u.dt == pytest.approx(0.05)
    assert np.array_equal(u.torque_limits(), BAXTER_TORQUE)
    assert np.array_equal(u.action_space.high, BAXTER_TORQUE.astype(np.float32))
    assert np.all(u.model.actuator_ctrllimited) and np.all(u.model.actuator_gear[:, 0] == 1)


@pytest.mark.parametrize("env_id", envs.ENV_IDS)
def test_check_env_unwrapped(env_id):
    quiet_check_env(gym.make(env_id).unwrapped)


BOUNDED = [
    {"type": "none"},
    {"type": "uniform", "wbar_fraction": 0.33},
    {"type": "constant", "value": 0.5},
    {"type": "worst_case", "wbar_fraction": 0.33},
    {"type": "adversarial", "wbar_fraction": 0.2},
    {"type": "impulse", "wbar_fraction": 0.3, "probability": 0.2},
    {"type": "periodic", "wbar_fraction": 0.3, "frequency": 2.0},
    {"type": "gaussian", "wbar_fraction": 0.3},
]


@pytest.mark.parametrize("env_id", envs.ENV_IDS)
@pytest.mark.parametrize("spec", BOUNDED, ids=[s["type"] for s in BOUNDED])
def test_check_env_with_disturbance(env_id, spec):
    quiet_check_env(DisturbanceWrapper(gym.make(env_id).unwrapped, spec))


def test_check_env_pusher_with_disturbance():
    quiet_check_env(DisturbanceWrapper(gym.make("Pusher-v5").unwrapped, {"type": "uniform", "wbar": 0.5}))


@pytest.mark.parametrize("env_id", envs.ENV_IDS)
def test_same_seed_same_trajectory(env_id):
    def rollout(seed):
        env = DisturbanceWrapper(gym.make(env_id), {"type": "uniform", "wbar_fraction": 0.33})
        obs, _ = env.reset(seed=seed)
        actions = np.random.default_rng(0).uniform(
            env.action_space.low, env.action_space.high, (20, *env.action_space.shape)
        )
        observations, disturbances = [obs], []
        for a in actions:
            obs, _, _, _, info = env.step(a.astype(np.float32))
            observations.append(obs)
            disturbances.append(info["disturbance"])
        return np.array(observations), np.array(disturbances)

    obs_a, w_a = rollout(3)
    obs_b, w_b = rollout(3)
    obs_c, w_c = rollout(4)
    assert np.array_equal(obs_a, obs_b) and np.array_equal(w_a, w_b)
    assert not np.array_equal(w_a, w_c)


@pytest.mark.parametrize("env_id", envs.ENV_IDS)
def test_random_policy_stays_finite_and_stable(env_id):
    env = gym.make(env_id)
    env.reset(seed=0)
    env.action_space.seed(0)
    u = env.unwrapped
    for _ in range(1500):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        assert np.all(np.isfinite(obs)) and np.isfinite(reward)
        assert reward <= 0 and info["distance"] >= 0 and not terminated
        if truncated:
            env.reset()
    assert u.data.warning[mujoco.mjtWarning.mjWARN_BADQACC].number == 0


@pytest.mark.parametrize("env_id", envs.ENV_IDS)
def test_reset_is_interior_and_targets_cross_limits(env_id):
    env = gym.make(env_id)
    u = env.unwrapped
    lim = u.joint_limits
    mid, quarter = 0.5 * (lim.q_min + lim.q_max), 0.25 * lim.q_range
    beyond = []
    for seed in range(300):
        obs, _ = env.reset(seed=seed)
        n = lim.n
        q, dq, target, error = np.split(obs, 4)
        assert np.all(np.abs(q - mid) <= quarter) and np.all(np.abs(dq) <= 0.05 * lim.dq_max)
        assert np.allclose(error, target - q)
        assert np.all(target >= lim.q_min - 0.25 * lim.q_range) and np.all(target <= lim.q_max + 0.25 * lim.q_range)
        beyond.append((target > lim.q_max) | (target < lim.q_min))
        assert len(q) == n
    assert 0.25 < np.mean(beyond) < 0.42  # 1/3 by construction


def test_reset_options_fix_state_and_target():
    env = gym.make("SafeJoints/ArmReach-v0")
    target = BAXTER.q_max + 0.5
    qpos = np.zeros(7)
    obs, _ = env.reset(seed=0, options={"target": target, "qpos": qpos, "qvel": np.full(7, 0.1)})
    assert np.array_equal(obs[:7], qpos) and np.array_equal(obs[7:14], np.full(7, 0.1))
    assert np.array_equal(obs[14:21], target)
    with pytest.raises(ParameterError, match="reset options must be among"):
        env.reset(options={"goal": target})
    with pytest.raises(ParameterError, match="must be a finite array of shape"):
        env.reset(options={"target": [1.0, 2.0]})


def test_reward_is_minus_joint_distance_plus_tiny_control_cost():
    env = gym.make("SafeJoints/ArmReach-v0")
    env.reset(seed=1)
    action = env.action_space.high * 0.5
    _, reward, _, _, info = env.step(action)
    u = env.unwrapped
    assert info["reward_dist"] == pytest.approx(-np.linalg.norm(u.joint_positions - u.target))
    assert info["reward_ctrl"] == pytest.approx(-1e-3 * 0.25)
    assert reward == pytest.approx(info["reward_dist"] + info["reward_ctrl"])


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"frame_skip": 0}, "frame_skip must be a positive integer"),
        ({"reset_noise_scale": 1.5}, "reset_noise_scale must be a number in"),
        ({"target_margin": -0.1}, "target_margin must be a number in"),
        ({"xml_file": "single_joint.xml"}, "xml_file must define 7 motors"),
    ],
)
def test_bad_kwargs_raise_parameter_error(kwargs, match):
    with pytest.raises(ParameterError, match=match):
        envs.ArmReachEnv(**kwargs)


@pytest.mark.parametrize(("env_id", "max_ratio"), [("SafeJoints/ArmReach-v0", 0.8), ("SafeJoints/SingleJoint-v0", 0.6)])
def test_motors_realise_every_admissible_acceleration(env_id, max_ratio):
    """Worst case over |a| <= ddq_max of |(M + hD) a + bias - passive| fits the torque limits,
    at sampled configurations (uniform, and on the range corners) and velocities (box vertices
    and uniform) with |dq| <= dq_max."""
    u = gym.make(env_id).unwrapped
    lim, tau = u.joint_limits, u.torque_limits()
    rng = np.random.default_rng(0)
    worst = np.zeros(lim.n)
    for i in range(3000):
        q = rng.uniform(lim.q_min, lim.q_max) if i % 3 else np.where(rng.random(lim.n) < 0.5, lim.q_min, lim.q_max)
        dq = lim.dq_max * (rng.choice([-1.0, 1.0], lim.n) if i % 2 else rng.uniform(-1, 1, lim.n))
        u.data.qpos[:], u.data.qvel[:] = q, dq
        mujoco.mj_forward(u.model, u.data)
        worst = np.maximum(worst, u.required_torque_bound())
    assert np.all(worst <= max_ratio * tau), worst / tau


def test_required_torque_is_exact_inverse_dynamics_under_euler():
    """The torque from required_torque_bound's model realises a exactly: one Euler substep."""
    env = gym.make("SafeJoints/ArmReach-v0", frame_skip=1)
    env.reset(seed=5)
    u = env.unwrapped
    m, d = u.model, u.data
    a = BAXTER.ddq_max * np.random.default_rng(1).uniform(-1, 1, 7)
    mujoco.mj_forward(m, d)
    M = np.zeros((7, 7))
    mujoco.mj_fullM(m, d, M)
    tau = (M + np.diag(m.opt.timestep * m.dof_damping)) @ a + d.qfrc_bias - d.qfrc_passive
    dq0 = d.qvel.copy()
    env.step(tau.astype(np.float64))
    assert np.allclose((d.qvel - dq0) / m.opt.timestep, a, atol=1e-8)
