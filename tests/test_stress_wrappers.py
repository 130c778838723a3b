"""Unbounded stress wrappers: model mismatch, observation noise, action delay, and their config."""

from __future__ import annotations

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import envs  # noqa: F401  (registers the SafeJoints ids)
from envs import make_stress_wrapper
from safe_joints import ParameterError


def _scaled_env(env_id, mass, damping):
    """The test's own "true" robot: a fresh env whose live model is scaled directly."""
    env = gym.make(env_id)
    m = env.unwrapped.model
    m.body_mass[1:] *= mass
    m.body_inertia[1:] *= mass
    m.dof_damping[:] *= damping
    mujoco.mj_setConst(m, mujoco.MjData(m))
    return env


@pytest.mark.parametrize("env_id", ["SafeJoints/ArmReach-v0", "Reacher-v5"])
def test_model_mismatch_moves_like_the_true_model_but_leaves_the_live_model_nominal(env_id):
    env = gym.make(env_id)
    m = env.unwrapped.model
    mass, inertia, damping = m.body_mass.copy(), m.body_inertia.copy(), m.dof_damping.copy()
    wrapped = make_stress_wrapper(env, {"type": "model_mismatch", "mass_scale": 1.5, "damping_scale": 0.7})
    assert np.array_equal(m.body_mass, mass) and np.array_equal(m.body_inertia, inertia)
    assert np.array_equal(m.dof_damping, damping)
    assert np.allclose(wrapped.true_model.body_mass[1:], 1.5 * mass[1:])
    true_env, nominal_env = _scaled_env(env_id, 1.5, 0.7), gym.make(env_id)
    rng = np.random.default_rng(0)
    for e in (wrapped, true_env, nominal_env):
        e.reset(seed=3)
    for _ in range(20):
        # small torques: free motion (no joint limit reached), where the correction is exact
        u = 0.1 * rng.uniform(env.action_space.low, env.action_space.high).astype(np.float32)
        for e in (wrapped, true_env, nominal_env):
            e.step(u)
    got, true, nominal = (e.unwrapped.data.qvel.copy() for e in (wrapped, true_env, nominal_env))
    assert np.abs(true - nominal).max() > 1e-3  # the mismatch matters
    assert true_env.unwrapped.data.nefc == 0
    assert np.allclose(got, true, atol=1e-12, rtol=1e-10)
    wrapped.close()
    assert not env.unwrapped._safe_joints_substep_loop.hooks


def test_gear_mismatch_scales_the_motor_torque():
    env = gym.make("SafeJoints/ArmReach-v0", frame_skip=1)
    wrapped = make_stress_wrapper(env, "model_mismatch", gear_scale=0.5)
    wrapped.reset(seed=0)
    wrapped.step(np.full(7, 10.0, dtype=np.float32))
    assert np.allclose(env.unwrapped.data.qfrc_actuator, 5.0)  # gear 0.5 × ctrl 10
    wrapped.close()
    assert np.all(env.unwrapped.model.actuator_gear[:, 0] == 1.0)


def test_observation_noise_is_seeded_and_gaussian():
    def first_obs(sigma, seed):
        return make_stress_wrapper(gym.make("SafeJoints/ArmReach-v0"), "sensor_noise", sigma=sigma).reset(seed=seed)[0]

    clean = gym.make("SafeJoints/ArmReach-v0").reset(seed=0)[0]
    assert np.array_equal(first_obs(0.0, 0), clean)
    noisy = first_obs(0.01, 0)
    assert np.array_equal(noisy, first_obs(0.01, 0)) and not np.array_equal(noisy, clean)
    assert np.all(np.abs(noisy - clean) < 0.1)


class _RecordActions(gym.Wrapper):
    def __init__(self, env):
        super().__init__(env)
        self.actions = []

    def step(self, action):
        self.actions.append(np.array(action))
        return self.env.step(action)


def test_action_delay_shifts_actions():
    recorder = _RecordActions(gym.make("SafeJoints/ArmReach-v0"))
    env = make_stress_wrapper(recorder, {"type": "action_delay", "delay": 2})
    env.reset(seed=0)
    sent = [np.full(7, k, dtype=np.float32) for k in range(1, 6)]
    for a in sent:
        env.step(a)
    assert [float(a[0]) for a in recorder.actions] == [0.0, 0.0, 1.0, 2.0, 3.0]


@pytest.mark.parametrize(
    ("spec", "match"),
    [
        ({"type": "wind"}, "stress type must be one of"),
        ({"type": "action_delay", "delay": 1, "lag": 2}, r"keys must be among \['delay', 'initial_action'\]"),
        ({"type": "action_delay", "delay": -1}, "delay must be an integer >= 0"),
        ({"type": "model_mismatch", "mass_scale": 0.0}, "mass_scale must be a positive number"),
        ({"type": "model_mismatch", "gear_scale": -1.0}, "gear_scale must be a positive number"),
        ({"type": "model_mismatch", "damping_scale": 0.0}, "damping_scale must be a positive number"),
        ({"type": "model_mismatch", "armature_scale": True}, "armature_scale must be a positive number"),
        ({"type": "model_mismatch", "mass_scale": 2.0, "bodies": ["nope"]}, "bodies must name bodies"),
        ({"type": "sensor_noise", "sigma": [1.0, 2.0]}, "sigma must be a scalar or broadcast"),
    ],
)
def test_stress_config_errors(spec, match):
    with pytest.raises(ParameterError, match=match):
        make_stress_wrapper(gym.make("SafeJoints/ArmReach-v0"), spec)
