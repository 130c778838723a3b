"""Physics steps the wrapper did not command are refused, never run without bounds.

Counted independently: the substep recorder of ``wrapped_envs`` (a hook of its own) and, for the
action-repeat case, the number of substeps that ran. Before the gate, ``MaxAndSkipObservation(skip=4)``
inside the wrapper ran 4 env steps on one step's bounds (Reacher-v5: 2,617 violating substeps in 1000
random steps) and ``env.unwrapped.step`` after wrapping ran the substep loop without a command (903 in
300 calls), with nothing said.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.wrappers import MaxAndSkipObservation
from helpers import esc
from wrapped_envs import REACHER_DQ_MAX, SubstepRecorder, actuated_joint_names

from safe_joints import LifecycleError, SafeJointsWrapper, SubstepHook, UnsupportedEnvError

_REPEAT = ("the env must simulate once per SafeJointsWrapper.step (the bounds hold for one control period; put "
           "action-repeat or frame-skip wrappers outside the SafeJointsWrapper). Got: a second env step inside one "
           "wrapper step")
_BYPASS = ("the env must be stepped through its SafeJointsWrapper while wrapped (a step that bypasses it runs "
           "without bounds). Got: a physics step with no command from the wrapper (env.unwrapped.step, or an outer "
           "wrapper stepping the inner env)")


def _recorded(env: gym.Env) -> SubstepRecorder:
    return SubstepRecorder(env, actuated_joint_names(env.unwrapped.model), REACHER_DQ_MAX)


@pytest.mark.parametrize("skip", [2, 4, 10])
def test_an_action_repeat_wrapper_inside_the_wrapper_is_refused_before_its_second_step(skip):
    inner = gym.make("Reacher-v5")
    wrapped = SafeJointsWrapper(MaxAndSkipObservation(inner, skip=skip), dq_max=REACHER_DQ_MAX)
    rec = _recorded(inner)
    wrapped.reset(seed=0)
    rec.clear()
    with pytest.raises(UnsupportedEnvError, match=esc(_REPEAT)):
        wrapped.step(wrapped.action_space.sample())
    assert len(rec.q) == inner.unwrapped.frame_skip  # one control period ran, the second was refused
    assert rec.violations() == 0


def test_stepping_the_unwrapped_env_is_refused_and_runs_nothing():
    inner = gym.make("Reacher-v5")
    wrapped = SafeJointsWrapper(inner, dq_max=REACHER_DQ_MAX)
    rec = _recorded(inner)
    wrapped.reset(seed=0)
    wrapped.step(wrapped.action_space.sample())
    rec.clear()
    qpos = inner.unwrapped.data.qpos.copy()
    for _ in range(3):
        with pytest.raises(LifecycleError, match=esc(_BYPASS)):
            inner.unwrapped.step(np.ones(2))
    assert rec.q == [] and np.array_equal(inner.unwrapped.data.qpos, qpos)
    *_, info = wrapped.step(wrapped.action_space.sample())  # the wrapper itself still steps
    assert info["violations"] == 0 and len(rec.q) == inner.unwrapped.frame_skip


def test_the_action_repeat_is_fine_outside_the_wrapper():
    wrapped = MaxAndSkipObservation(SafeJointsWrapper(gym.make("Reacher-v5"), dq_max=REACHER_DQ_MAX), skip=4)
    wrapped.reset(seed=0)
    for _ in range(20):
        *_, info = wrapped.step(wrapped.action_space.sample())
        assert info["violations"] == 0


class _SimulatingReset(gym.Wrapper):
    """An inner reset that simulates (like a no-op-reset wrapper): its steps are the env's own."""

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        for _ in range(3):
            obs, *_ = self.env.step(np.zeros(self.env.action_space.shape))
        return obs, info


def test_an_inner_reset_may_simulate():
    wrapped = SafeJointsWrapper(_SimulatingReset(gym.make("Reacher-v5")), dq_max=REACHER_DQ_MAX)
    wrapped.reset(seed=0)
    *_, info = wrapped.step(wrapped.action_space.sample())
    assert info["violations"] == 0
    with pytest.raises(LifecycleError, match=esc(_BYPASS)):  # the permission ends with the reset
        wrapped.unwrapped.step(np.zeros(2))


class _Veto(SubstepHook):
    def __init__(self) -> None:
        self.seen: list[int] = []

    def before_step(self, n_frames: int) -> None:
        self.seen.append(n_frames)
        if len(self.seen) == 2:
            raise RuntimeError("vetoed")


def test_a_user_hook_can_refuse_a_step_with_before_step():
    from safe_joints import SubstepLoop

    env = gym.make("Reacher-v5")
    hook = _Veto()
    SubstepLoop.attach(env).add(hook)
    env.reset(seed=0)
    env.step(np.zeros(2))
    with pytest.raises(RuntimeError, match="vetoed"):
        env.step(np.zeros(2))
    assert hook.seen == [2, 2]  # Reacher-v5: frame_skip 2


class _RaisesBeforeSimulating(gym.Wrapper):
    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.fail = False

    def step(self, action):
        if self.fail:
            raise RuntimeError("inner wrapper failed")
        return self.env.step(action)


def test_a_command_not_consumed_is_dropped_when_the_wrapper_step_ends():
    inner = _RaisesBeforeSimulating(gym.make("Reacher-v5"))
    wrapped = SafeJointsWrapper(inner, dq_max=REACHER_DQ_MAX)
    wrapped.reset(seed=0)
    inner.fail = True
    with pytest.raises(RuntimeError, match="inner wrapper failed"):
        wrapped.step(wrapped.action_space.sample())
    with pytest.raises(LifecycleError, match=esc(_BYPASS)):  # the armed command did not survive
        wrapped.unwrapped.step(np.zeros(2))
