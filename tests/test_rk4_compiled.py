"""The compiled substep paths against the Python hooks they replace.

Every env step can run three ways: wholly compiled (``safe_joints.engine.stages.run_substeps``: the
substeps, the controller's controls and logs, a disturbance sampled from numbers drawn before the
step, the monitor's log), with compiled RK4 stages but Python substep hooks (a disturbance model
without a compiled form), or all in Python (``loop.compiled = False``, the reference). Native
actions are converted and projected in one compiled call or from Python. The same env run each
way must give the same trajectory, controls, disturbance samples, monitor counts and info.
"""

from __future__ import annotations

import typing

import gymnasium as gym
import numba
import numpy as np
import pytest

import envs
from safe_joints import SafeJointsWrapper, SubstepHook, SubstepLoop
from safe_joints.engine import flat as _flat
from safe_joints.engine import stages as _stages

CASES = [  # env id, disturbance, wrapper kwargs, action mode, whether the whole step compiles
    ("SafeJoints/SingleJoint-v0", "adversarial", {}, "acceleration", True),
    ("SafeJoints/SingleJoint-v0", "uniform", {"projection": "scale"}, "acceleration", True),
    ("SafeJoints/SingleJoint-v0", "periodic", {}, "acceleration", False),
    ("Reacher-v5", "uniform", {"dq_max": 5.0}, "acceleration", True),
    ("Reacher-v5", "adversarial", {"dq_max": 5.0}, "native", True),
    ("Reacher-v5", "impulse", {"dq_max": 5.0}, "native", True),
    ("Pusher-v5", "gaussian", {"dq_max": 1.0, "position_margin": 0.1, "velocity_margin": 0.5}, "acceleration", True),
    ("Pusher-v5", "constant", {"dq_max": 1.0, "position_margin": 0.1, "velocity_margin": 0.5}, "native", True),
]


def _disturbance(name, wbar):
    if name == "constant":
        return envs.make_disturbance("constant", value=0.7 * wbar, wbar=wbar)
    if name == "impulse":
        return envs.make_disturbance("impulse", wbar=wbar, probability=0.3)
    return envs.make_disturbance(name, wbar=wbar)


def _stack(env_id, disturbance, kwargs, action, compiled):
    env = gym.make(env_id)
    probe = SafeJointsWrapper(gym.make(env_id), **kwargs)
    wbar = 0.9 * probe.bound_limits.ddq_max / 3.0
    env = envs.DisturbanceWrapper(env, _disturbance(disturbance, wbar))
    env = SafeJointsWrapper(env, wbar=wbar, action=action, ddq_max=probe.joint_limits.ddq_max, **kwargs)
    env = envs.SubstepViolationMonitor(env, dq_max=probe.joint_limits.dq_max)
    SubstepLoop.attach(env).compiled = compiled
    return env


def _rollout(env, steps=120):
    rng = np.random.default_rng(7)
    env.reset(seed=3)
    env.action_space.seed(5)
    data = env.unwrapped.data
    out = []
    for k in range(steps):
        action = env.action_space.sample() if k % 3 else rng.choice([-1.0, 1.0], env.action_space.shape)
        _, reward, terminated, truncated, info = env.step(np.asarray(action, dtype=np.float32))
        m = info["monitor"]
        out.append((data.qpos.copy(), data.qvel.copy(), data.ctrl.copy(), data.qfrc_applied.copy(),
                    info["disturbance"].copy(), reward, info["saturated"], info["violations"],
                    info["acceleration"].copy(), info["intervention"], m["violations"], m["substeps"],
                    m["max_position_overshoot"], m["max_velocity_overshoot"]))
        if terminated or truncated:
            env.reset()
    env.close()
    return out


@pytest.mark.parametrize(("env_id", "disturbance", "kwargs", "action", "whole"), CASES)
def test_compiled_steps_reproduce_the_python_hooks(env_id, disturbance, kwargs, action, whole):
    env = _stack(env_id, disturbance, kwargs, action, compiled=True)
    compiled = _rollout(env)
    assert SubstepLoop.attach(env).compiled_steps == (120 if whole else 0)  # every step (periodic: none)
    env = _stack(env_id, disturbance, kwargs, action, compiled=False)
    python = _rollout(env)
    assert SubstepLoop.attach(env).compiled_steps == 0
    assert any(step[4].any() for step in python)  # the disturbance acted
    for a, b in zip(compiled, python, strict=True):
        for x, y in zip(a, b, strict=True):
            np.testing.assert_allclose(x, y, rtol=1e-12, atol=1e-12)


class _PythonStage(SubstepHook):
    """A hook with its own :meth:`apply` and no compiled description: forces the Python stages."""

    def __init__(self):
        self.stages = 0

    def apply(self, model, data):
        self.stages += 1


def test_a_hook_without_compiled_work_keeps_the_python_path():
    env = SafeJointsWrapper(gym.make("SafeJoints/SingleJoint-v0"))
    hook = _PythonStage()
    SubstepLoop.attach(env).add(hook)
    env.reset(seed=0)
    env.step(np.ones(1, dtype=np.float32))
    assert SubstepLoop.attach(env).compiled_steps == 0 and hook.stages == 4 * env.unwrapped.frame_skip


class _Failing(SubstepHook):
    def apply(self, model, data):
        raise RuntimeError("stage hook failed")


def test_an_exception_in_a_python_stage_hook_reaches_the_caller():
    env = SafeJointsWrapper(gym.make("SafeJoints/SingleJoint-v0"))
    SubstepLoop.attach(env).add(_Failing())
    env.reset(seed=0)
    with pytest.raises(RuntimeError, match="stage hook failed"):
        env.step(np.ones(1, dtype=np.float32))


class _MovesBeforeStepping(gym.Wrapper):
    """Changes the state inside ``step`` before the simulation (between the wrapper's native-action
    conversion and the substeps): the first substep must then recompute the position stage."""

    def step(self, action):
        self.unwrapped.data.qpos[1] += 1e-3  # shoulder lift: M and gravity change (pan would not)
        return self.env.step(action)


def test_the_first_substep_recomputes_the_forward_stages_when_the_state_changed():
    def rollout(compiled):
        env = SafeJointsWrapper(_MovesBeforeStepping(gym.make("Pusher-v5")), dq_max=1.0, action="native",
                                position_margin=0.1, velocity_margin=0.5)
        SubstepLoop.attach(env).compiled = compiled
        env.reset(seed=1)
        env.action_space.seed(1)
        out = []
        for _ in range(30):
            env.step(env.action_space.sample())
            # the controls summed over the substeps: stale position stages would change them (the inverse
            # dynamics would still realise the commanded acceleration with a stale mass matrix)
            out.append(np.concatenate([env.unwrapped.data.qpos, env.unwrapped.data.qvel,
                                       env.controller.arrays.ctrl_sum]))
        assert SubstepLoop.attach(env).compiled_steps == (30 if compiled else 0)
        return np.array(out)

    np.testing.assert_allclose(rollout(True), rollout(False), rtol=1e-12, atol=1e-12)


class _Inner(typing.NamedTuple):
    a: np.ndarray
    m: np.ndarray


class _Outer(typing.NamedTuple):
    x: np.ndarray
    flag: bool
    k: int
    inner: _Inner
    b: np.ndarray


@numba.njit
def _touch(t):
    t.x[0] = 10.0
    t.inner.m[1, 1] = 5
    t.b[1] = True
    return t.x.sum() + t.k + t.inner.a[1, 2] + t.flag + t.b.sum()


def test_a_flattened_namedtuple_is_rebuilt_as_views_of_the_same_arrays():
    value = _Outer(np.arange(3.0), True, 7, _Inner(np.arange(6).reshape(2, 3), np.zeros((2, 2), np.int32)),
                   np.array([True, False]))
    shape, flat = _flat.flatten(value)
    assert _flat.flat_call(_touch, "t", shape)(flat) == 10 + 1 + 2 + 7 + 5 + 1 + 2
    assert value.x[0] == 10.0 and value.inner.m[1, 1] == 5 and value.b[1]  # written through
    assert _flat.flatten(value._replace(k="1.5")) is None  # strings are not flattened
    assert _flat.flatten(value._replace(x=np.arange(6.0)[::2])) is None  # nor non-contiguous arrays


class _Scalars(typing.NamedTuple):
    a: float
    b: float
    k: int


@numba.njit
def _scalar_fields(t):
    return t.a, t.b, t.k


@pytest.mark.parametrize("a", [1.5, -0.0, 1e-310, np.inf, -np.inf, np.nan, np.float64(0.1) + 2e-17,
                               1.7976931348623157e308])
def test_float_fields_are_flattened_bit_exactly(a):
    shape, flat = _flat.flatten(_Scalars(a, np.float64(-3.25), -2))
    got = _flat.flat_call(_scalar_fields, "t", shape)(flat)
    assert np.array([got[0]]).tobytes() == np.array([a]).tobytes() and got[1:] == (-3.25, -2)


def test_a_disturbance_without_the_wrapper_gets_compiled_stages_that_match_python():
    def rollout(compiled):
        env = envs.DisturbanceWrapper(gym.make("SafeJoints/SingleJoint-v0"), {"type": "uniform", "wbar": 3.0})
        SubstepLoop.attach(env).compiled = compiled
        env.reset(seed=2)
        env.action_space.seed(2)
        states = []
        for _ in range(40):
            _, _, _, _, info = env.step(env.action_space.sample())
            states.append(np.concatenate([env.unwrapped.data.qpos, env.unwrapped.data.qvel, info["disturbance"][:, 0]]))
        return np.array(states)

    wrapped = SafeJointsWrapper(gym.make("SafeJoints/SingleJoint-v0"))
    wrapped.reset(seed=0)
    wrapped.step(np.zeros(1, dtype=np.float32))
    assert _stages._STAGES_BY_LAYOUT  # a compiled stage callback exists, so the force alone runs compiled
    np.testing.assert_allclose(rollout(True), rollout(False), rtol=1e-12, atol=1e-12)
