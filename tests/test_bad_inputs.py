"""Inputs numpy would convert silently are refused with a typed error naming the parameter."""

from __future__ import annotations

import gymnasium as gym
import mujoco
import numpy as np
import pytest
from helpers import esc
from wrapped_envs import REACHER_DQ_MAX

from safe_joints import (
    ActionError,
    JointLimits,
    ParameterError,
    SafeJointsWrapper,
    UnsupportedEnvError,
    WbarCalibration,
    acc_bounds,
    calibrate_wbar,
    select_joints,
)


@pytest.fixture(scope="module")
def reacher():
    env = SafeJointsWrapper(gym.make("Reacher-v5"), dq_max=REACHER_DQ_MAX)
    env.reset(seed=0)
    yield env
    env.close()


@pytest.mark.parametrize("action", ["0.5", np.array(["a", "b"]), np.array([0.1 + 1j, 0.2]),
                                    np.array([0.1, 0.2], dtype=object), [True, False], b"01"])
def test_actions_that_are_not_real_numbers_are_refused(reacher, action):
    with pytest.raises(ActionError, match=r"action must be an array of numbers\. Got: "):
        reacher.step(action)


def test_integer_actions_are_taken(reacher):
    *_, info = reacher.step(np.array([1, 0]))
    assert info["violations"] == 0


@pytest.mark.parametrize("joint", [True, np.bool_(False), 1.5, None])
def test_joints_must_be_names_or_ids(joint):
    model = gym.make("Reacher-v5").unwrapped.model
    with pytest.raises(ParameterError, match=esc(f"joints must be joint names or ids. Got: {joint!r}")):
        select_joints(model, [joint])


@pytest.mark.parametrize(("name", "value"), [("wbar", "1"), ("dq_max", "1"), ("wbar", [1 + 0j, 0.0]),
                                             ("dq_max", True), ("position_margin", np.array(["0.1", "0.1"]))])
def test_per_joint_parameters_must_be_real_numbers(name, value):
    with pytest.raises(ParameterError, match=rf"{name} must be a (non-negative )?number or an array of shape "
                                              rf"\(2,\)\. Got: "):
        SafeJointsWrapper(gym.make("Reacher-v5"), **{"dq_max": REACHER_DQ_MAX, name: value})


def test_the_core_takes_no_string_wbar():
    lim = JointLimits(q_min=[-1.0], q_max=[1.0], dq_max=[2.0], ddq_max=[10.0])
    with pytest.raises(ParameterError, match=r"wbar must be"):
        acc_bounds([0.0], [0.0], lim, 0.01, wbar="1")


def test_a_negative_seed_is_a_parameter_error():
    with pytest.raises(ParameterError, match=esc("seed must be a non-negative integer or None. Got: -1")):
        calibrate_wbar(gym.make("Reacher-v5"), steps=10, seed=-1, dq_max=REACHER_DQ_MAX)


def test_a_calibration_equals_its_json_round_trip():
    calibration = calibrate_wbar(gym.make("Reacher-v5"), steps=200, seed=0, dq_max=REACHER_DQ_MAX)
    again = WbarCalibration.from_json(calibration.to_json())
    assert again == calibration and not (again != calibration)
    changed = WbarCalibration.from_dict({**calibration.to_dict(), "margin": calibration.margin + 1.0})
    assert changed != calibration


_DISABLED = (r"actuator '[^']+' of a controlled joint must be enabled \(the wrapper realises its commands through "
             r"it\)\. ")


@pytest.mark.parametrize("how", ["flag", "group"])
def test_disabled_actuation_is_refused(how):
    """MuJoCo skips disabled actuators without a word: the wrapper would realise nothing and report no
    saturation (under a disturbance: thousands of violating substeps)."""
    env = gym.make("Reacher-v5")
    model = env.unwrapped.model
    if how == "flag":
        model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_ACTUATION)
        got = r"Got: all actuation disabled \(opt\.disableflags has mjDSBL_ACTUATION\)"
    else:
        model.opt.disableactuator |= 1 << int(model.actuator_group[0])
        got = rf"Got: its group {int(model.actuator_group[0])} disabled by opt\.disableactuator"
    with pytest.raises(UnsupportedEnvError, match=_DISABLED + got):
        SafeJointsWrapper(env, dq_max=REACHER_DQ_MAX)


def test_actuation_disabled_mid_episode_is_a_model_change_and_refused_at_reset():
    from safe_joints import ModelChangedError

    wrapped = SafeJointsWrapper(gym.make("Reacher-v5"), dq_max=REACHER_DQ_MAX)
    wrapped.reset(seed=0)
    wrapped.unwrapped.model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_ACTUATION)
    with pytest.raises(ModelChangedError, match=r"disableflags"):
        wrapped.step(wrapped.action_space.sample())
    with pytest.raises(UnsupportedEnvError, match=_DISABLED):
        wrapped.reset(seed=1)


def test_a_dq_max_too_large_for_the_estimate_is_named():
    """Before: "ddq_max must be finite. Got: nan" (the estimate's forces at |dq| ~ 1e300 overflowed)."""
    from safe_joints import LimitsError

    with pytest.raises(LimitsError, match=esc("dq_max must be small enough for the forces at the velocities |dq| <= "
                                              "dq_max to stay finite (ddq_max is estimated at sampled velocities up "
                                              "to dq_max; joint 'joint0'). Got: 1e+300")):
        SafeJointsWrapper(gym.make("Reacher-v5"), dq_max=1e300)


@pytest.mark.parametrize(("env_id", "frame_skip"), [("Reacher-v5", -1), ("hinge", -1), ("hinge", 0), ("hinge", 2.5)])
def test_frame_skip_must_be_a_positive_integer(env_id, frame_skip, tmp_path):
    """Gymnasium's MujocoEnv takes any frame_skip (Reacher-v5's own needs a non-zero one); before, -1 gave
    "ddq_max must be positive. Got: -500" (a negative dt), 0 "dt must be ...", and 2.5 was accepted."""
    from wrapped_envs import hinge_xml, write_env

    if env_id == "hinge":
        env = write_env(tmp_path, hinge_xml(), frame_skip=frame_skip)
    else:
        env = gym.make(env_id, frame_skip=frame_skip)
    with pytest.raises(ParameterError, match=esc("frame_skip must be a positive integer (physics substeps per env "
                                                 f"step). Got: {frame_skip!r}")):
        SafeJointsWrapper(env, dq_max=REACHER_DQ_MAX)


def test_a_frame_skip_set_negative_before_reset_is_refused_at_reset():
    wrapped = SafeJointsWrapper(gym.make("Reacher-v5"), dq_max=REACHER_DQ_MAX)
    wrapped.reset(seed=0)
    wrapped.unwrapped.frame_skip = -1
    with pytest.raises(ParameterError, match=esc("frame_skip must be a positive integer (physics substeps per env "
                                                 "step). Got: -1")):
        wrapped.reset(seed=1)
