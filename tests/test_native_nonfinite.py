"""A bad simulator state (NaN, inf, or beyond MuJoCo's 1e10) raises ``LimitsError`` in both action modes.

MuJoCo's ``mj_checkPos``/``mj_checkVel``/``mj_checkAcc`` reset ``mjData`` to ``qpos0`` on such a state,
printing a warning and nothing else; Panda's ``qpos0`` lies outside joint 4's range. Before, native mode
(whose step start calls ``mj_checkPos``/``mj_checkVel``) and a state that went bad during a step ran on
from ``qpos0``: 25-31 violating substeps, no error.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from wrapped_envs import SubstepRecorder, actuated_joint_names

import envs  # noqa: F401  (registers the SafeJoints ids)
from safe_joints import LimitsError, SafeJointsWrapper, SubstepHook

_AT_START = r"the simulator state must be finite \(every qpos and qvel entry within \|x\| <= 1e\+10: MuJoCo resets "
_DURING = (r"the simulator state must stay finite and within \|x\| <= 1e\+10 \(MuJoCo then resets mjData to qpos0, "
           r"which the bounds do not cover: call reset\(\)\)\. Got: ")


def _panda(action):
    env = SafeJointsWrapper(gym.make("SafeJoints/PandaReach-v0"), action=action)
    recorder = SubstepRecorder(env.env, actuated_joint_names(env.unwrapped.model), env.joint_limits.dq_max)
    env.reset(seed=0)
    env.step(np.zeros(env.action_space.shape, np.float32))
    recorder.clear()
    return env, recorder


@pytest.mark.parametrize("value", [np.nan, np.inf, 1e300, 2e10])
def test_a_bad_state_at_a_native_step_start_raises_before_mujoco_resets_it(value):
    env, recorder = _panda("native")
    env.unwrapped.data.qvel[3] = value
    with pytest.raises(LimitsError, match=_AT_START):
        env.step(np.zeros(env.action_space.shape, np.float32))
    assert not recorder.q  # no substep ran
    assert env.unwrapped.data.qvel[3] == value or np.isnan(value)  # mjData was not reset to qpos0
    assert env.unwrapped.data.warning[4].number == 0  # (mjWARN_BADQVEL) MuJoCo saw nothing
    env.close()


@pytest.mark.parametrize("value", [1e300, 2e10])
def test_a_huge_velocity_at_an_acceleration_step_start_raises(value):
    """Finite, so the bounds take it; MuJoCo resets it at the first substep, the step then raises."""
    env, _ = _panda("acceleration")
    env.unwrapped.data.qvel[3] = value
    with pytest.raises(LimitsError, match=_DURING + r"qvel bad 1 time\(s\), last at index 3 during this step"):
        env.step(np.zeros(env.action_space.shape, np.float32))
    env.close()


class _Blast(SubstepHook):
    """Applies 1e15 N m on dof 3 at the third substep of the next step: qacc beyond 1e10."""

    def __init__(self):
        self.substep = None

    def begin_substep(self, model, data, substep):
        self.substep = substep

    def apply(self, model, data):
        if self.substep == 2:
            data.qfrc_applied[3] = 1e15

    def end_substep(self, model, data, substep):
        data.qfrc_applied[3] = 0.0


@pytest.mark.parametrize("action", ["native", "acceleration"])
def test_a_state_that_goes_bad_during_a_step_raises(action):
    env, recorder = _panda(action)
    env.loop.add(_Blast())
    with pytest.raises(LimitsError, match=_DURING + r"qacc bad 1 time\(s\), last at index \d+ during this step"):
        env.step(np.zeros(env.action_space.shape, np.float32))
    assert recorder.q  # the substeps ran: MuJoCo reset mjData to qpos0 in the third
    env.reset(seed=1)  # the reset clears MuJoCo's counts: the wrapper steps again
    env.loop.hooks[:] = [h for h in env.loop.hooks if not isinstance(h, _Blast)]
    recorder.clear()
    env.step(np.zeros(env.action_space.shape, np.float32))
    assert recorder.violations() == 0
    env.close()
