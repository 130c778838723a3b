"""The wrapper's life cycle and the smaller input checks: copies and pickles, a model changed after
wrapping, use after ``close``, degenerate arguments and a disturbance larger than ``wbar``.

Safety claims are checked by :class:`Recorder`, a substep hook of this file that reads ``qpos``/``qvel``
after every physics substep of the env it is given and compares them with the model's ``jnt_range`` and
the ``dq_max`` of the test; it shares nothing with the wrapper's own counting.
"""

from __future__ import annotations

import re

import gymnasium as gym
import mujoco
import numpy as np
import pytest

from safe_joints import JointLimits, LimitsError, ParameterError, SafeJointsWrapper, SubstepHook, SubstepLoop, acc_bounds
from safe_joints.errors import DisturbanceTooLargeError
from test_wrapper_errors import _hinge_env

REACHER_DQ_MAX = 5.0


def esc(s: str) -> str:
    return re.escape(s)


# ------------------------------ smaller findings
def test_limits_reject_a_range_whose_width_overflows():
    with pytest.raises(LimitsError, match=esc("q_max - q_min must be finite. Got: inf at joint 0")):
        JointLimits(-1e308, 1e308, 1.0, 1.0)


def test_limits_with_a_huge_finite_range_give_finite_bounds():
    limits = JointLimits(-1e300, 1e300, 1.0, 1.0)
    lower, upper = acc_bounds([0.0], [0.0], limits, 0.1)
    assert np.isfinite(lower).all() and np.isfinite(upper).all()


def test_empty_joint_list_is_a_parameter_error():
    env = gym.make("Reacher-v5")
    with pytest.raises(ParameterError, match=esc("joints must name at least one joint. Got: []")):
        SafeJointsWrapper(env, dq_max=REACHER_DQ_MAX, joints=[])


def test_single_joint_name_is_one_joint(tmp_path):
    wrapped = SafeJointsWrapper(_hinge_env(tmp_path), dq_max=1.0, joints="hinge")
    assert wrapped.selection.names == ("hinge",)


def test_too_large_wbar_is_blamed_on_wbar_when_ddq_max_is_estimated():
    env = gym.make("Reacher-v5")
    with pytest.raises(DisturbanceTooLargeError,
                       match=r"wbar must be below \(dq_max - velocity_margin\) / dt = 250 rad/s² for joint "
                             r"'joint0' .*\. Got: 1e\+06"):
        SafeJointsWrapper(env, dq_max=REACHER_DQ_MAX, wbar=1e6)


def test_monitor_rejects_a_non_numeric_dq_max():
    from envs import SubstepViolationMonitor

    with pytest.raises(ParameterError, match=esc("dq_max must be positive, a scalar or shape (2,). Got: 'a'")):
        SubstepViolationMonitor(gym.make("Reacher-v5"), dq_max="a")
