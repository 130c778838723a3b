"""The contact envs (``SafeJoints/BoxWall-v0``, ``SafeJoints/DoubleImpact-v0``), the impact-seeking policy,
and what the wrapper reports when the motors cannot cancel an impact: every substep whose acceleration left
``wbar`` of the command is counted in ``info["unrealised_substeps"]``, checked step by step against the
independent ``mjcb_control`` recorder of ``benchmarks.safety.contact_impacts``, and no violating substep
comes without one."""

from __future__ import annotations

import gymnasium as gym
import mujoco
import numpy as np
import pytest
from helpers import quiet_check_env

import envs
from safe_joints import ParameterError, SafeJointsWrapper
from train.config import load_config
from train.policies import ContactTracker, ImpactSeekingPolicy, ViolationCauses
from train.safety_sweep import run_cell

LIMITS = {"dq_max": [2.0, 2.5, 4.0], "ddq_max": [8.0, 10.0, 20.0], "q_max": [1.6, 2.4, 2.0]}


@pytest.mark.parametrize("env_id", envs.CONTACT_ENV_IDS)
def test_check_env(env_id):
    quiet_check_env(gym.make(env_id).unwrapped)


@pytest.mark.parametrize("env_id, obs", [("SafeJoints/BoxWall-v0", 16), ("SafeJoints/DoubleImpact-v0", 12)])
def test_registered_numbers_and_limits(env_id, obs):
    env = gym.make(env_id)
    u = env.unwrapped
    assert env.spec.max_episode_steps == 100 and u.frame_skip == 5 and u.model.opt.timestep == 0.01
    assert int(u.model.opt.integrator) == int(mujoco.mjtIntegrator.mjINT_EULER)
    assert env.observation_space.shape == (obs,) and env.action_space.shape == (3,)
    assert np.array_equal(u.joint_limits.dq_max, LIMITS["dq_max"])
    assert np.array_equal(u.joint_limits.ddq_max, LIMITS["ddq_max"])
    assert np.array_equal(u.joint_limits.q_max, LIMITS["q_max"])
    assert np.array_equal(u.torque_limits(), [10.0, 5.0, 1.5])
    assert np.any(u.model.geom_contype)  # unlike ENV_IDS, these arms touch things


@pytest.mark.parametrize("env_id", envs.CONTACT_ENV_IDS)
def test_motors_deliver_the_limits_with_half_their_torque_in_free_space(env_id):
    u = gym.make(env_id).unwrapped
    check = u.torque_check(u.joint_limits.dq_max, u.joint_limits.ddq_max, samples=500)
    assert check.factor == 1.0 and np.all(check.ratio_checked <= 0.5)  # the rest is for contacts


@pytest.mark.parametrize("env_id", envs.CONTACT_ENV_IDS)
def test_resets_start_clear_of_the_obstacles_unless_qpos_is_given(env_id):
    env = gym.make(env_id)
    for seed in range(40):
        env.reset(seed=seed)
        assert envs.arm_contacts(env) == 0
    env.reset(options={"qpos": [0.0, 0.0, 0.0]})  # straight out: through the box and the front wall / a post
    assert envs.arm_contacts(env) > 0
    assert np.array_equal(env.unwrapped.joint_positions, [0.0, 0.0, 0.0])


def test_box_wall_chains_contacts_and_observes_the_box():
    env = gym.make("SafeJoints/BoxWall-v0")
    obs, _ = env.reset(seed=0)
    u = env.unwrapped
    box = u.data.qpos[3:5]
    assert np.allclose(obs[12:14], [0.42, 0.0]) and np.array_equal(obs[12:14], box)
    # a box pushed against the front wall by the hand: arm -> box -> wall
    qpos = u.data.qpos.copy()
    qpos[:3] = [0.0, 0.0, 0.0]
    qpos[3:6] = [0.545, 0.0, 0.04]  # (the box's far face 5 mm into the wall's)
    u.set_state(qpos, np.zeros(u.model.nv))
    pairs = {tuple(sorted((mujoco.mj_id2name(u.model, mujoco.mjtObj.mjOBJ_GEOM, c.geom1),
                           mujoco.mj_id2name(u.model, mujoco.mjtObj.mjOBJ_GEOM, c.geom2))))
             for c in u.data.contact[:u.data.ncon]}
    assert {("box_geom", "hand_geom"), ("box_geom", "wall_front"), ("box_geom", "table")} <= pairs
    arm = {mujoco.mj_name2id(u.model, mujoco.mjtObj.mjOBJ_GEOM, g) for g in ("upper_geom", "fore_geom", "hand_geom")}
    assert envs.arm_contacts(env) == sum(c.geom1 in arm or c.geom2 in arm for c in u.data.contact[:u.data.ncon]) > 0


def _slams(env_id, policy, steps, seed=0):
    env = SafeJointsWrapper(gym.make(env_id), **load_config(env_id).wrapper)
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    tracker = ContactTracker(env, env.bound_limits.dq_max)
    slams = ImpactSeekingPolicy(tracker, env.action_space.shape[0], rng)
    actions = []
    for _ in range(steps):
        action = slams() if policy == "impact" else rng.uniform(-1, 1, env.action_space.shape).astype(np.float32)
        actions.append(action)
        *_, truncated, _ = env.step(action)
        tracker.update()
        if truncated:
            env.reset()
            tracker.reset()
    return tracker, np.array(actions)


@pytest.mark.parametrize("env_id", [*envs.CONTACT_ENV_IDS, "Pusher-v5"])
def test_the_impact_seeking_policy_hits_things_at_the_speed_the_bounds_allow(env_id):
    steps = 1500 if env_id == "Pusher-v5" else 600  # (Pusher-v5's joints take seconds to reach their bound)
    tracker, actions = _slams(env_id, "impact", steps)
    at_speed = sum(s >= 0.9 for s in tracker.speeds)
    random_tracker, _ = _slams(env_id, "random", steps)
    assert at_speed >= 5 and at_speed >= 0.5 * tracker.onsets
    assert at_speed > sum(s >= 0.9 for s in random_tracker.speeds)
    assert np.all(np.abs(actions) == 1.0)  # full acceleration, always
    again, repeated = _slams(env_id, "impact", 100)
    assert np.array_equal(repeated, actions[:100])  # deterministic given the seed


def test_impact_policy_arguments_are_checked():
    env = gym.make("SafeJoints/BoxWall-v0")
    env.reset(seed=0)
    tracker = ContactTracker(env, [1.0, 1.0, 1.0])
    with pytest.raises(ParameterError, match=r"press must be a positive number of steps\. Got: 0"):
        ImpactSeekingPolicy(tracker, 3, np.random.default_rng(0), press=0)
    with pytest.raises(ParameterError, match=r"dq_bound must be positive and finite, rad/s\. Got: \[1.0, 0.0, 1.0\]"):
        ContactTracker(env, [1.0, 0.0, 1.0])
    with pytest.raises(ParameterError, match=r"policy must be one of \['random', 'adversarial', 'impact'\]\. "
                                             r"Got: 'slam'"):
        run_cell("SafeJoints/BoxWall-v0", "uniform", "slam", "robust", 10, 0.33, seed=0)


def test_violation_causes_need_an_unrealised_substep_since_the_kernel():
    causes = ViolationCauses()
    steps = [  # (recovering, unrealised, violating substeps) -> unexplained?
        ({"recovering": False, "unrealised_substeps": 0}, 0, False),
        ({"recovering": False, "unrealised_substeps": 2}, 1, False),  # the impact's own step
        ({"recovering": True, "unrealised_substeps": 0}, 3, False),  # braking from it
        ({"recovering": False, "unrealised_substeps": 0}, 1, True),  # back in the kernel: nothing excuses it
        ({"recovering": True, "unrealised_substeps": 0}, 1, True),  # out of the kernel without a cause
    ]
    assert [causes.update(info, v) for info, v, _ in steps] == [want for *_, want in steps]
    assert causes.violating_steps == 4 and causes.unexplained == 2


@pytest.mark.parametrize("env_id", envs.CONTACT_ENV_IDS)
def test_the_sweeps_impact_cell_explains_every_violation(env_id):
    row = run_cell(env_id, "adversarial", "impact", "robust", 400, 0.33, seed=0)
    assert row["impacts"] > 0 and row["unrealised_substeps"] > 0
    assert row["unexplained_steps"] == 0


@pytest.mark.parametrize("env_id", envs.CONTACT_ENV_IDS)
@pytest.mark.parametrize("mode", ["uniform", "toward"])
def test_unrealised_substeps_match_the_independent_recorder_and_explain_every_violation(env_id, mode):
    """The worst-case rollout: impact-seeking slams under the recorder's own disturbance (``toward``: ``wbar``
    toward the limit the joint moves to). The motors cannot cancel these impacts, so a violation may follow
    one; but the wrapper must count, step by step, exactly the substeps in which the recorder sees the
    acceleration leave ``[a - wbar, a + wbar]``, and every violating substep must follow such a substep."""
    from benchmarks.safety.callback_recorder import Recorders
    from benchmarks.safety.contact_impacts import make_env, run

    recorders = Recorders()
    env, rec = make_env(env_id, 0.5, recorders, mode, seed=0, margins=True)
    recorders.install()
    try:
        r = run(env, rec, "impact", 800, seed=0)
    finally:
        mujoco.set_mjcb_control(None)
    assert r["impacts_at_speed"] > 10 and r["outside_wbar_substeps"] > 0
    assert r["unflagged_steps"] == 0 and r["over_reported_steps"] == 0  # per step, equal
    assert r["unrealised_substeps"] == r["outside_wbar_substeps"]
    assert r["unexplained_steps"] == 0 and r["after"]["none"] == 0
    assert all(t["since_unrealised"] is not None for t in r["traces"])


@pytest.mark.parametrize("joints", [["no_such_joint"], [3]])
def test_arm_contacts_refuses_joints_the_model_lacks(joints):
    env = gym.make("SafeJoints/BoxWall-v0")
    with pytest.raises(ParameterError, match=r"joints must name joints of the model\. Got: "):
        envs.arm_contacts(env, joints)
    env.close()
