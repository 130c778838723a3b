"""SafeJointsWrapper's errors: every unsupported env, bad option and bad action raises the documented
typed exception with a message that says what was expected and what was got.

The small MJCF environments are written to ``tmp_path`` and wrapped in :class:`wrapped_envs.XmlEnv`
(a minimal Gymnasium ``MujocoEnv``); ``hinge_env`` (conftest.py) builds the one-hinge model of
:func:`wrapped_envs.hinge_xml`.
"""

from __future__ import annotations

import re

import gymnasium as gym
import numpy as np
import pytest
from wrapped_envs import HINGE_BODY, PUSHER_DQ_MAX, mjcf, write_env

from safe_joints import (
    ActionError,
    DisturbanceTooLargeError,
    LimitsError,
    ParameterError,
    SafeJointsError,
    SafeJointsWrapper,
    UnsupportedEnvError,
    max_wbar,
)


# ------------------------------ unsupported envs
def test_env_not_built_on_mujoco():
    with pytest.raises(UnsupportedEnvError,
                       match=r"env must be a Gymnasium MuJoCo environment .*\. Got: CartPoleEnv"):
        SafeJointsWrapper(gym.make("CartPole-v1"), dq_max=1.0)


def test_actuated_free_joint(tmp_path):
    body = """<body name="box" pos="0 0 1"><freejoint name="free"/>
      <geom type="box" size=".1 .1 .1" mass="1"/></body>"""
    actuators = '<motor name="m" joint="free" gear="1 0 0 0 0 0" ctrlrange="-1 1"/>'
    env = write_env(tmp_path, mjcf(body, actuators))
    with pytest.raises(UnsupportedEnvError,
                       match=r"actuated joints must be hinge or slide joints\. Got: mjJNT_FREE joint 'free'"):
        SafeJointsWrapper(env, dq_max=1.0)


def test_actuated_ball_joint(tmp_path):
    body = """<body name="ball" pos="0 0 1"><joint name="ball" type="ball"/>
      <geom type="capsule" fromto="0 0 0 0.3 0 0" size="0.03" mass="1"/></body>"""
    actuators = '<motor name="m" joint="ball" gear="1 0 0" ctrlrange="-1 1"/>'
    env = write_env(tmp_path, mjcf(body, actuators))
    with pytest.raises(UnsupportedEnvError,
                       match=r"actuated joints must be hinge or slide joints\. Got: mjJNT_BALL joint 'ball'"):
        SafeJointsWrapper(env, dq_max=1.0)


@pytest.mark.parametrize(("actuator", "message"), [
    ('<general name="servo" joint="hinge" dyntype="filter" dynprm="0.1" ctrlrange="-1 1"/>',
     r"actuator 'servo' of a controlled joint must have no activation state \(dyntype none\)\. "
     r"Got: dyntype mjDYN_FILTER"),
    ('<intvelocity name="servo" joint="hinge" kp="50" actrange="-1 1"/>',
     r"actuator 'servo' of a controlled joint must have no activation state \(dyntype none\)\. "
     r"Got: dyntype mjDYN_INTEGRATOR"),
])
def test_actuator_with_activation_state(hinge_env, actuator, message):
    """Actuators whose force follows an activation state cannot be inverted per substep (the
    servos without one are supported: tests/test_actuators.py)."""
    env = hinge_env(actuators=actuator)
    with pytest.raises(UnsupportedEnvError, match=message):
        SafeJointsWrapper(env, dq_max=1.0)


def test_actuator_without_joint_transmission(tmp_path):
    body = """<body name="link"><joint name="hinge" type="hinge" axis="0 1 0" range="-1 1"/>
      <geom type="capsule" fromto="0 0 0 0.3 0 0" size="0.03" mass="1" contype="0" conaffinity="0"/>
      <site name="tip" pos="0.3 0 0"/></body>"""
    actuators = '<motor name="thruster" site="tip" gear="0 0 1 0 0 0" ctrlrange="-1 1"/>'
    env = write_env(tmp_path, mjcf(body, actuators))
    with pytest.raises(UnsupportedEnvError,
                       match=r"actuator 'thruster' must drive a hinge or slide joint directly \(transmission joint\) "
                             r"for the joint to be controlled\. Got: mjTRN_SITE"):
        SafeJointsWrapper(env, dq_max=1.0)


def test_no_limited_actuated_joint(hinge_env):
    env = hinge_env(attrs='limited="false"')
    with pytest.raises(UnsupportedEnvError,
                       match=r"env must have at least one actuated joint with a position range\. Got: none limited"):
        SafeJointsWrapper(env, dq_max=1.0)


def test_no_actuator(tmp_path):
    env = write_env(tmp_path, mjcf(HINGE_BODY.format(attrs='range="-1 1"'), ""))
    with pytest.raises(UnsupportedEnvError, match=r"env must have actuated hinge or slide joints\. Got: no actuator"):
        SafeJointsWrapper(env, dq_max=1.0)


def test_every_integrator_of_mujoco_is_supported_and_an_unknown_one_refused(hinge_env):
    """implicit (refused before) builds like the others; an integrator code MuJoCo 4.2 does not have is refused."""
    env = hinge_env(option='<option timestep="0.01" integrator="implicit"/>')
    wrapped = SafeJointsWrapper(env, dq_max=1.0)
    assert wrapped.loop.integrator == "implicit" and wrapped.loop.semi_implicit
    env = hinge_env()
    env.unwrapped.model.opt.integrator = 9
    with pytest.raises(UnsupportedEnvError,
                       match=r"integrator must be Euler, implicit, implicitfast or RK4\. Got: integrator 9"):
        SafeJointsWrapper(env, dq_max=1.0)


def test_subset_without_its_parent_joint_is_accepted():
    """A joint whose parent in the kinematic chain is not selected is controlled with the parents as
    tree dofs (their motors pass through); tests/test_servo_wrapper.py checks the dynamics."""
    wrapped = SafeJointsWrapper(gym.make("Pusher-v5"), dq_max=1.0, joints=["r_elbow_flex_joint"])
    sel = wrapped.selection
    assert sel.names == ("r_elbow_flex_joint",)
    assert sel.tree_dofs.size == 6 and sel.pass_through.tolist() == [0, 1, 2, 4, 5, 6]
    assert wrapped.action_space.shape == (7,)


def test_subset_with_an_unknown_joint():
    with pytest.raises(ParameterError, match=r"joints must name actuated hinge/slide joints \[.*\]\. Got: 'elbow'"):
        SafeJointsWrapper(gym.make("Pusher-v5"), dq_max=1.0, joints=["elbow"])


# ------------------------------ limits and wbar
def test_missing_dq_max(hinge_env):
    """Neither ``dq_max=`` nor ``env.unwrapped.joint_limits``: the velocity limits are unknown."""
    with pytest.raises(LimitsError, match=r"dq_max must be given \(rad/s, scalar or per joint\) when the env provides "
                                          r"no joint_limits\. Got: None"):
        SafeJointsWrapper(gym.make("Pusher-v5"))
    with pytest.raises(LimitsError, match=r"dq_max must be given"):
        SafeJointsWrapper(hinge_env())


def test_dq_max_of_the_wrong_shape():
    with pytest.raises(ParameterError, match=r"dq_max must be a scalar or have shape \(7,\)\. Got: shape \(2,\)"):
        SafeJointsWrapper(gym.make("Pusher-v5"), dq_max=[1.0, 2.0])


@pytest.mark.parametrize("dq_max", [0.0, -1.0, float("nan")])
def test_invalid_dq_max_raises_a_limits_error(dq_max):
    """A non-positive or NaN dq_max is a LimitsError, whether ddq_max is given or estimated."""
    with pytest.raises(LimitsError, match=r"dq_max must be (positive|finite)\. Got: "):
        SafeJointsWrapper(gym.make("Pusher-v5"), dq_max=dq_max, ddq_max=1.0)
    with pytest.raises(LimitsError, match=r"dq_max must be (positive|finite)\. Got: "):
        SafeJointsWrapper(gym.make("Pusher-v5"), dq_max=dq_max)


def test_ddq_max_too_large_for_the_control_period():
    """dt * ddq_max must not exceed dq_max (paper eq. 20)."""
    with pytest.raises(LimitsError,
                       match=r"dq_max must be at least dt \* ddq_max = 5 for dt = 0\.05\. Got: 1 at joint 0"):
        SafeJointsWrapper(gym.make("Pusher-v5"), dq_max=1.0, ddq_max=100.0)


def test_wbar_above_max_wbar():
    probe = SafeJointsWrapper(gym.make("Pusher-v5"), dq_max=PUSHER_DQ_MAX, ddq_max=1.0)
    cap = max_wbar(probe.bound_limits, probe.dt)
    np.testing.assert_allclose(cap, 1.0 / 3.0, rtol=1e-12)  # 1/3 ddq_max binds for these wide limits
    SafeJointsWrapper(gym.make("Pusher-v5"), dq_max=PUSHER_DQ_MAX, ddq_max=1.0, wbar=cap)  # the cap itself is fine
    with pytest.raises(DisturbanceTooLargeError,
                       match=r"wbar must be at most 0\.33333+ for joint 'r_shoulder_pan_joint' \(max_wbar of the "
                             r"limits narrowed by h\*dq_max/2 and the margins, dt = 0\.05\)\. Got: 0\.34"):
        SafeJointsWrapper(gym.make("Pusher-v5"), dq_max=PUSHER_DQ_MAX, ddq_max=1.0, wbar=0.34)
    per_joint = np.full(7, 0.1)
    per_joint[4] = 0.5
    with pytest.raises(DisturbanceTooLargeError, match=r"for joint 'r_forearm_roll_joint'.*Got: 0\.5"):
        SafeJointsWrapper(gym.make("Pusher-v5"), dq_max=PUSHER_DQ_MAX, ddq_max=1.0, wbar=per_joint)


def test_wbar_negative():
    """Rejected by the constructor, like every other bad option (not only at the first reset)."""
    with pytest.raises(ParameterError, match=r"wbar must be finite and non-negative\. Got: -0\.01 at joint 0"):
        SafeJointsWrapper(gym.make("Pusher-v5"), dq_max=PUSHER_DQ_MAX, ddq_max=1.0, wbar=-0.01)


@pytest.mark.parametrize("method", ["robust", "viability", "naive"])
def test_wbar_not_finite(method):
    """A NaN wbar is a ParameterError for every method (it is meaningless whatever the method does with it)."""
    with pytest.raises(ParameterError, match=r"wbar must be finite and non-negative\. Got: nan"):
        SafeJointsWrapper(gym.make("Pusher-v5"), dq_max=PUSHER_DQ_MAX, ddq_max=1.0, wbar=float("nan"), method=method)


@pytest.mark.parametrize("name", ["position_margin", "velocity_margin"])
@pytest.mark.parametrize(("value", "message"), [
    (-0.01, r"must be finite and non-negative\. Got: -0\.01 at joint 0"),
    (float("inf"), r"must be finite and non-negative\. Got: inf at joint 0"),
    (np.zeros(3), r"must be a scalar or have shape \(7,\)\. Got: shape \(3,\)"),
    ("wide", r"must be a non-negative number or an array of shape \(7,\)\. Got: 'wide'"),
])
def test_bad_margins(name, value, message):
    with pytest.raises(ParameterError, match=rf"{name} {message}"):
        SafeJointsWrapper(gym.make("Pusher-v5"), dq_max=PUSHER_DQ_MAX, **{name: value})


def test_velocity_margin_must_stay_below_dq_max():
    with pytest.raises(ParameterError, match=r"velocity_margin must be below dq_max \(1 rad/s for joint "
                                             r"'r_shoulder_pan_joint'\)\. Got: 1"):
        SafeJointsWrapper(gym.make("Pusher-v5"), dq_max=1.0, velocity_margin=1.0)


def test_position_margin_must_leave_a_range():
    """Pusher-v5's wrist flex spans 1.094 rad: a margin of 0.6 rad on each side leaves nothing."""
    with pytest.raises(LimitsError, match=r"the position range of joint 'r_wrist_flex_joint' must exceed "
                                          r"h\*\(dq_max - velocity_margin\) \+ 2\*position_margin = 1\.21\. "
                                          r"Got: 1\.094"):
        margin = np.zeros(7)
        margin[5] = 0.6
        SafeJointsWrapper(gym.make("Pusher-v5"), dq_max=1.0, position_margin=margin)


# ------------------------------ options
@pytest.mark.parametrize(("option", "value", "allowed"), [
    ("method", "fast", "('robust', 'viability', 'naive')"),
    ("action", "torque", "('acceleration', 'native')"),
    ("projection", "tanh", "('clip', 'scale')"),
    ("unviable_reset", "ignore", "('recover', 'raise')"),
])
def test_unknown_option(option, value, allowed):
    with pytest.raises(ParameterError, match=re.escape(f"{option} must be one of {allowed}. Got: '{value}'")):
        SafeJointsWrapper(gym.make("Pusher-v5"), dq_max=PUSHER_DQ_MAX, **{option: value})


def test_unviable_reset_raise(hinge_env):
    """unviable_reset="raise": a reset outside the kernel raises; a viable one does not."""
    wrapped = SafeJointsWrapper(gym.make("Pusher-v5"), dq_max=PUSHER_DQ_MAX, unviable_reset="raise")
    with pytest.raises(LimitsError, match=r"the initial state must be robustly viable\. Got: q = \[0\. 0\. 0\. "):
        wrapped.reset(seed=0)
    ok = SafeJointsWrapper(hinge_env(), dq_max=1.0, unviable_reset="raise")
    assert ok.reset(seed=0)[1]["reset_viable"] is True


def test_errors_are_value_errors():
    """Every error above derives from SafeJointsError, a ValueError."""
    for cls in (ActionError, DisturbanceTooLargeError, LimitsError, ParameterError, UnsupportedEnvError):
        assert issubclass(cls, SafeJointsError) and issubclass(cls, ValueError)


# ------------------------------ actions
@pytest.fixture(scope="module")
def pusher():
    wrapped = SafeJointsWrapper(gym.make("Pusher-v5"), dq_max=PUSHER_DQ_MAX)
    wrapped.reset(seed=0)
    return wrapped


@pytest.fixture(scope="module")
def pusher_native():
    wrapped = SafeJointsWrapper(gym.make("Pusher-v5"), dq_max=PUSHER_DQ_MAX, action="native")
    wrapped.reset(seed=0)
    return wrapped


@pytest.mark.parametrize("mode", ["acceleration", "native"])
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_action(pusher, pusher_native, mode, bad):
    wrapped = pusher if mode == "acceleration" else pusher_native
    action = np.zeros(7)
    action[3] = bad
    q_before = wrapped.unwrapped.data.qpos.copy()
    message = r"action must be finite\. Got: \[ +0\. +0\. +0\. +-?(nan|inf) +0\. +0\. +0\.\]"
    with pytest.raises(ActionError, match=message):
        wrapped.step(action)
    np.testing.assert_array_equal(wrapped.unwrapped.data.qpos, q_before)  # nothing was simulated


@pytest.mark.parametrize("compiled", [True, False])
def test_non_finite_native_action_touches_nothing(compiled):
    """The compiled native conversion checks finiteness before it writes or computes anything, whether the
    loop then runs compiled or from Python (``loop.compiled = False``): the same error either way."""
    wrapped = SafeJointsWrapper(gym.make("Pusher-v5"), dq_max=PUSHER_DQ_MAX, action="native")
    wrapped.reset(seed=0)
    wrapped.loop.compiled = compiled
    wrapped.step(np.full(7, 0.1))
    data = wrapped.unwrapped.data
    before = (data.qpos.copy(), data.qvel.copy(), data.ctrl.copy(), data.qfrc_bias.copy())
    action = np.full(7, 0.2)
    action[6] = np.nan
    with pytest.raises(ActionError, match=r"action must be finite\. Got: \[.*nan\]"):
        wrapped.step(action)
    for old, new in zip(before, (data.qpos, data.qvel, data.ctrl, data.qfrc_bias)):
        np.testing.assert_array_equal(new, old)
    wrapped.step(np.full(7, 0.1))  # and the wrapper still steps


@pytest.mark.parametrize("mode", ["acceleration", "native"])
@pytest.mark.parametrize(("action", "shape"), [
    (np.zeros(6), r"\(6,\)"), (np.zeros((7, 1)), r"\(7, 1\)"), (np.zeros(8), r"\(8,\)"), (0.5, r"\(\)"),
])
def test_wrong_shape_action(pusher, pusher_native, mode, action, shape):
    wrapped = pusher if mode == "acceleration" else pusher_native
    with pytest.raises(ActionError, match=rf"action must have shape \(7,\)\. Got: shape {shape}"):
        wrapped.step(action)


def test_non_numeric_action(pusher):
    with pytest.raises(ActionError, match=r"action must be an array of numbers\. Got: 'go'"):
        pusher.step("go")


def test_action_outside_the_box_is_clipped_not_rejected(pusher):
    """Finite actions beyond [-1, 1] are legal (policies overshoot); they act like ±1."""
    pusher.reset(seed=1)
    _, _, _, _, big = pusher.step(np.full(7, 10.0))
    pusher.reset(seed=1)
    _, _, _, _, one = pusher.step(np.ones(7))
    np.testing.assert_array_equal(big["acceleration"], one["acceleration"])


def test_wrapping_one_env_twice_is_rejected():
    inner = SafeJointsWrapper(gym.make("Pusher-v5"), dq_max=1.0)
    with pytest.raises(ParameterError, match=r"env must not already be wrapped by a SafeJointsWrapper"):
        SafeJointsWrapper(inner, dq_max=1.0)
