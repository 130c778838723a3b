"""``resolve_joint_limits``: the one place that decides an env's nominal limits, used by the wrapper
and by training. Checked against independently computed values (the motors' estimate, the cap's
inequality) and for its errors."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from wrapped_envs import write_env

import train.make
from safe_joints import (
    JointLimits,
    LimitsError,
    SafeJointsWrapper,
    estimate_ddq_max,
    resolve_joint_limits,
    select_joints,
)
from train.config import load_config

TWO_ARMS = """<mujoco>
  <compiler angle="radian"/>
  <option timestep="0.01"/>
  <worldbody>
    <body name="a" pos="0 0 0"><joint name="ja" type="hinge" axis="0 1 0" range="-1 1"/>
      <geom type="capsule" fromto="0 0 0 0.3 0 0" size="0.03" mass="1"/></body>
    <body name="b" pos="0 1 0"><joint name="jb" type="hinge" axis="0 1 0" range="-2 2"/>
      <geom type="capsule" fromto="0 0 0 0.3 0 0" size="0.03" mass="1"/></body>
  </worldbody>
  <actuator><motor joint="ja" gear="1" ctrlrange="-5 5"/><motor joint="jb" gear="1" ctrlrange="-5 5"/></actuator>
</mujoco>"""


def _pusher():
    env = gym.make("Pusher-v5")
    return env, select_joints(env.unwrapped.model)


@pytest.mark.parametrize(("wbar_fraction", "wbar"), [(0.0, 0.0), (0.3, 0.0), (0.0, 0.05)])
def test_estimated_ddq_max_is_the_motor_estimate_capped_by_the_velocity_limit(wbar_fraction, wbar):
    env, sel = _pusher()
    dt, dq_max, margin = 0.05, np.full(7, 0.1), np.linspace(0.0, 0.05, 7)
    lim = resolve_joint_limits(env, sel, dq_max=dq_max, dt=dt, velocity_margin=margin, wbar=wbar,
                               wbar_fraction=wbar_fraction)
    estimate = estimate_ddq_max(env.unwrapped.model, sel, dq_max=dq_max)
    assert np.all(lim.ddq_max <= estimate * (1 + 1e-12))
    # the cap's promise, checked as the inequality it states
    assert np.all(dt * (lim.ddq_max * (1 + wbar_fraction) + wbar) <= dq_max - margin + 1e-12)
    capped = lim.ddq_max < estimate * (1 - 1e-9)
    assert capped.any()  # this small dq_max makes the cap bind somewhere
    np.testing.assert_allclose(dt * (lim.ddq_max[capped] * (1 + wbar_fraction) + wbar), (dq_max - margin)[capped])
    np.testing.assert_array_equal(lim.q_min, sel.q_low)
    np.testing.assert_array_equal(lim.q_max, sel.q_high)
    env.close()


def test_training_resolves_the_limits_the_wrapper_would_with_the_same_disturbance():
    """Training gives the disturbance as ``wbar_fraction`` (a fraction of ``ddq_max``); with the
    resulting absolute ``wbar = wbar_fraction ddq_max`` the wrapper's own resolution finds the same ``ddq_max``
    (where the cap binds, ``(dq_max - margin) / dt - wbar_fraction d = d`` for
    ``d = (dq_max - margin) / ((1 + wbar_fraction) dt)``)."""
    cfg = load_config("Pusher-v5", {"method": "robust", "wbar_fraction": 0.2})
    resolved = {k: np.asarray(v) for k, v in train.make.resolve_limits(cfg).items()
                if k in ("dq_max", "ddq_max", "wbar")}
    kwargs = {k: v for k, v in cfg.wrapper.items() if k != "ddq_max"}
    wrapped = SafeJointsWrapper(gym.make("Pusher-v5"), wbar=resolved["wbar"], **kwargs)
    np.testing.assert_array_equal(wrapped.joint_limits.dq_max, resolved["dq_max"])
    np.testing.assert_allclose(wrapped.joint_limits.ddq_max, resolved["ddq_max"], rtol=1e-12)
    wrapped.close()


def test_env_limits_for_all_actuators_serve_a_subset_of_joints(tmp_path):
    env = write_env(tmp_path, TWO_ARMS)
    env.unwrapped.joint_limits = JointLimits([-1.0, -2.0], [1.0, 2.0], [3.0, 4.0], [30.0, 40.0])
    sel = select_joints(env.unwrapped.model, ["jb"])
    lim = resolve_joint_limits(env, sel, dt=0.01)
    np.testing.assert_array_equal(lim.dq_max, [4.0])
    np.testing.assert_array_equal(lim.ddq_max, [40.0])
    wrapped = SafeJointsWrapper(env, joints=["jb"])
    np.testing.assert_array_equal(wrapped.joint_limits.dq_max, [4.0])
    wrapped.close()


def test_malformed_env_limits_raise(tmp_path):
    env = write_env(tmp_path, TWO_ARMS)
    env.unwrapped.joint_limits = {"dq_max": 3.0}
    with pytest.raises(LimitsError, match=r"env\.unwrapped\.joint_limits must be a JointLimits for 2 joints\. "
                                          r"Got: \{'dq_max': 3\.0\}"):
        resolve_joint_limits(env, select_joints(env.unwrapped.model), dt=0.01)
    env.unwrapped.joint_limits = JointLimits([-1.0] * 3, [1.0] * 3, [3.0] * 3, [30.0] * 3)
    with pytest.raises(LimitsError, match=r"must be a JointLimits for 2 joints\. Got: JointLimits"):
        SafeJointsWrapper(env)
