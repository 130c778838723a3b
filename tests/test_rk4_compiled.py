"""The compiled RK4 stages (``safe_joints._rk4``) against the Python stage hooks they replace.

Under RK4 the controller's controls and the disturbance force must be recomputed at each of the
four stages of every substep. The compiled callback does that without returning to Python; the
same env run once with it and once with the Python hooks (``loop.compiled_rk4 = False``) must
produce the same trajectory, controls, disturbance samples and info.
"""

from __future__ import annotations

import ctypes

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import envs
from safe_joints import SafeJointsWrapper, SubstepHook, SubstepLoop, _mjlib, _rk4

CASES = [  # env id, disturbance, wrapper kwargs, action mode
    ("SafeJoints/SingleJoint-v0", "adversarial", {}, "acceleration"),
    ("SafeJoints/SingleJoint-v0", "uniform", {"projection": "scale"}, "acceleration"),
    ("Reacher-v5", "uniform", {"dq_max": 5.0}, "acceleration"),
    ("Reacher-v5", "adversarial", {"dq_max": 5.0}, "native"),
]


def _stack(env_id, disturbance, kwargs, action, compiled):
    env = gym.make(env_id)
    probe = SafeJointsWrapper(gym.make(env_id), **kwargs)
    wbar = 0.9 * probe.bound_limits.ddq_max / 3.0
    env = envs.DisturbanceWrapper(env, envs.make_disturbance(disturbance, wbar=wbar))
    env = SafeJointsWrapper(env, wbar=wbar, action=action, ddq_max=probe.joint_limits.ddq_max, **kwargs)
    SubstepLoop.attach(env).compiled_rk4 = compiled
    return env


def _rollout(env, steps=150):
    rng = np.random.default_rng(7)
    env.reset(seed=3)
    env.action_space.seed(5)
    data = env.unwrapped.data
    out = []
    for k in range(steps):
        action = env.action_space.sample() if k % 3 else rng.choice([-1.0, 1.0], env.action_space.shape)
        _, reward, terminated, truncated, info = env.step(np.asarray(action, dtype=np.float32))
        out.append((data.qpos.copy(), data.qvel.copy(), data.ctrl.copy(), info["disturbance"].copy(), reward,
                    info["saturated"], info["violations"], info["acceleration"].copy()))
        if terminated or truncated:
            env.reset()
    env.close()
    return out


@pytest.mark.parametrize(("env_id", "disturbance", "kwargs", "action"), CASES)
def test_compiled_stages_reproduce_the_python_hooks(env_id, disturbance, kwargs, action, monkeypatch):
    calls = []
    original = _rk4.simulate
    monkeypatch.setattr(_rk4, "simulate", lambda *a: (calls.append(1), original(*a)))
    compiled = _rollout(_stack(env_id, disturbance, kwargs, action, compiled=True))
    assert len(calls) == 150  # every step ran compiled
    python = _rollout(_stack(env_id, disturbance, kwargs, action, compiled=False))
    assert len(calls) == 150  # and none of the Python-path steps did
    for a, b in zip(compiled, python):
        for x, y in zip(a, b):
            np.testing.assert_allclose(x, y, rtol=1e-12, atol=1e-12)


class _PythonStage(SubstepHook):
    """A hook with its own :meth:`apply` and no compiled description: forces the Python stages."""

    def __init__(self):
        self.stages = 0

    def apply(self, model, data):
        self.stages += 1


def test_a_hook_without_compiled_stage_keeps_the_python_path(monkeypatch):
    calls = []
    monkeypatch.setattr(_rk4, "simulate", lambda *a: calls.append(1))
    env = SafeJointsWrapper(gym.make("SafeJoints/SingleJoint-v0"))
    hook = _PythonStage()
    SubstepLoop.attach(env).add(hook)
    env.reset(seed=0)
    env.step(np.ones(1, dtype=np.float32))
    assert calls == [] and hook.stages == 4 * env.unwrapped.frame_skip


def test_the_process_wide_control_callback_is_restored():
    global_cb = ctypes.c_void_p.in_dll(_mjlib._LIB, "mjcb_control")
    before_raw, before_py = global_cb.value, mujoco.get_mjcb_control()
    env = envs.DisturbanceWrapper(gym.make("SafeJoints/SingleJoint-v0"), {"type": "uniform", "alpha": 0.3})
    env = SafeJointsWrapper(env, wbar=3.0)
    env.reset(seed=0)
    for _ in range(3):
        env.step(np.ones(1, dtype=np.float32))
    assert global_cb.value == before_raw and mujoco.get_mjcb_control() is before_py
    other = mujoco.MjModel.from_xml_string('<mujoco><option integrator="RK4"/><worldbody><body><joint type="hinge"/>'
                                           '<geom size=".1" mass="1"/></body></worldbody></mujoco>')
    mujoco.mj_step(other, mujoco.MjData(other))  # no callback left behind to touch another model
