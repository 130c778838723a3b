"""Every model field the build reads is watched: the dynamics behind ``ddq_max`` (armature, stiffness,
springs, masses, frictionloss, gravity, ...) like the actuators' gear.

Changed mid-episode: ``ModelChangedError``. Changed before ``reset``: the wrapper rebuilds, an estimated
``ddq_max`` is estimated again, a given one (argument or ``env.unwrapped.joint_limits``) is checked
again and refused when the changed model no longer delivers it. Before, the dynamics were not watched:
``dof_armature`` x5 + 0.5 on ArmReach-v0 then ``reset``: 230 violating substeps in 300 steps;
Pusher-v5 ``jnt_stiffness`` 5 mid-episode: 391.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from wrapped_envs import PUSHER_DQ_MAX, REACHER_DQ_MAX, SubstepRecorder, actuated_joint_names, random_rollout

import envs  # noqa: F401  (registers the SafeJoints ids)
from safe_joints import LimitsError, ModelChangedError, SafeJointsWrapper, UnsupportedEnvError, estimate_ddq_max

_CHANGED = r"the env's model must not change during an episode \(call reset\(\) to re-read it\)\. Got: "


def _armature(m):
    m.dof_armature[:] = 5 * m.dof_armature + 0.5


def _stiffness(value):
    def apply(m):
        m.jnt_stiffness[:] = value
    return apply


MID_EPISODE = {
    "dof_armature": _armature,
    "jnt_stiffness": _stiffness(5.0),
    "qpos_spring": lambda m: m.qpos_spring.__setitem__(slice(None), m.qpos_spring + 0.3),
    "body_mass": lambda m: m.body_mass.__setitem__(slice(1, None), 1.5 * m.body_mass[1:]),
    "dof_frictionloss": lambda m: m.dof_frictionloss.__setitem__(slice(None), 0.2),
    "opt.gravity": lambda m: m.opt.gravity.__setitem__(2, -12.0),
}


@pytest.mark.parametrize("field", sorted(MID_EPISODE))
def test_a_dynamics_field_changed_mid_episode_raises(field):
    """Pusher-v5 (an estimated ddq_max): before, jnt_stiffness 5 mid-episode gave 391 violating substeps."""
    env = SafeJointsWrapper(gym.make("Pusher-v5"), dq_max=PUSHER_DQ_MAX)
    env.reset(seed=0)
    env.step(env.action_space.sample())
    MID_EPISODE[field](env.unwrapped.model)
    with pytest.raises(ModelChangedError, match=_CHANGED + rf"{field.replace('.', '[.]')} changed"):
        env.step(env.action_space.sample())
    env.close()


def test_every_dynamics_field_is_watched_byte_by_byte():
    from safe_joints.engine.model_watch import DYNAMICS_FIELDS, ModelWatch, field_view

    env = SafeJointsWrapper(gym.make("Reacher-v5"), dq_max=REACHER_DQ_MAX)
    env.reset(seed=0)
    watch = ModelWatch(env.unwrapped)
    seen = 0
    for name in DYNAMICS_FIELDS:
        raw = field_view(env.unwrapped.model, name).view(np.uint8).reshape(-1)
        for at in {0, raw.size - 1} if raw.size else ():
            raw[at] ^= 0x10
            assert watch.change() == f"{name} changed", name
            raw[at] ^= 0x10
            assert watch.change() is None, name
            seen += 1
    assert seen > 20


@pytest.mark.parametrize("change", ["armature", "stiffness"])
def test_a_given_ddq_max_the_changed_model_cannot_deliver_is_refused_at_reset(change):
    """ArmReach-v0's ddq_max comes with the env (joint_limits): before, armature x5 + 0.5 then reset gave
    230 violating substeps in 300 steps (saturated on 300), jnt_stiffness 20 gave 73."""
    env = SafeJointsWrapper(gym.make("SafeJoints/ArmReach-v0"))
    env.reset(seed=0)
    (_armature if change == "armature" else _stiffness(20.0))(env.unwrapped.model)
    got = r"0\.\d+ of it" if change == "armature" else "a joint the actuators cannot even hold at a sampled state"
    with pytest.raises(LimitsError, match=r"ddq_max must be deliverable by the actuators of the model changed since "
                                          r"the wrapper was built \(at least 1 of it at every sampled state, .*\)\. "
                                          rf"Got: {got}, ddq_max \[12\.0, 2\.0, 30\.0"):
        env.reset(seed=1)


def test_a_given_ddq_max_still_delivered_after_a_change_is_kept():
    """Lighter links (masses x 0.8) before reset: rebuilt, the same limits, 0 violations by an independent
    per-substep recorder."""
    env = SafeJointsWrapper(gym.make("SafeJoints/ArmReach-v0"))
    lim = env.joint_limits
    recorder = SubstepRecorder(env.env, actuated_joint_names(env.unwrapped.model), lim.dq_max)
    env.reset(seed=0)
    env.unwrapped.model.body_mass[1:] *= 0.8
    stats = random_rollout(env, recorder, 100, seed=1)
    assert np.array_equal(env.joint_limits.ddq_max, lim.ddq_max)
    assert stats["recount"].sum() == 0 and stats["info_violations"].sum() == 0


def test_an_estimated_ddq_max_follows_the_armature_changed_before_reset():
    """Reacher-v5 (no env limits: ddq_max estimated): the rebuild at reset estimates it again from the new
    armature (before, it kept the old estimate), and an independent recorder counts 0 violations."""
    env = SafeJointsWrapper(gym.make("Reacher-v5"), dq_max=REACHER_DQ_MAX)
    recorder = SubstepRecorder(env.env, actuated_joint_names(env.unwrapped.model), REACHER_DQ_MAX)
    env.reset(seed=0)
    before = env.joint_limits.ddq_max.copy()
    _armature(env.unwrapped.model)
    stats = random_rollout(env, recorder, 300, seed=1)
    model, sel = env.unwrapped.model, env.selection
    expected = np.minimum(estimate_ddq_max(model, sel, dq_max=REACHER_DQ_MAX), REACHER_DQ_MAX / env.dt)
    assert np.allclose(env.joint_limits.ddq_max, expected) and np.all(env.joint_limits.ddq_max < 0.9 * before)
    assert stats["recount"].sum() == 0 and stats["info_violations"].sum() == 0


def test_a_model_the_actuators_cannot_hold_is_refused_at_reset():
    """Pusher-v5 with jnt_stiffness 5 before reset: the re-estimate finds a joint its motor cannot hold."""
    env = SafeJointsWrapper(gym.make("Pusher-v5"), dq_max=PUSHER_DQ_MAX)
    env.reset(seed=0)
    _stiffness(5.0)(env.unwrapped.model)
    with pytest.raises(UnsupportedEnvError, match=r"actuators must be able to hold the joints\. Got: joint "):
        env.reset(seed=1)


def test_the_estimate_keeps_frictionloss_in_reserve(hinge_env):
    """dof friction is a constraint force the inverse dynamics cancels: up to frictionloss of the torque is
    spent on it, so the estimate leaves it out (before, frictionloss did not change the estimate)."""
    plain = estimate_ddq_max(hinge_env('range="-1 1"').unwrapped.model, dq_max=1.0)
    friction = estimate_ddq_max(hinge_env('range="-1 1" frictionloss="2"').unwrapped.model, dq_max=1.0)
    assert friction[0] < 0.7 * plain[0]
