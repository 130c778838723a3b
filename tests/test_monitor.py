"""SubstepViolationMonitor against a brute-force replay, and on known-unsafe and safe stacks."""

from __future__ import annotations

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import envs  # noqa: F401  (registers the SafeJoints ids)
import safe_joints
from envs import DisturbanceWrapper, SubstepViolationMonitor
from safe_joints import ParameterError


def _random_actions(space, n, seed):
    return np.random.default_rng(seed).uniform(space.low, space.high, (n, *space.shape)).astype(np.float32)


def _brute_force_counts(env_id, seed, actions, dq_max, **make_kwargs):
    """Replay ``actions`` with plain ``mj_step`` and check every substep's state by hand."""
    env = gym.make(env_id, **make_kwargs)
    env.reset(seed=seed)
    m, d = env.unwrapped.model, env.unwrapped.data
    joints = [int(m.actuator_trnid[a, 0]) for a in range(m.nu)]
    per_step = []
    for action in actions:
        d.ctrl[:] = action
        counts = np.zeros(len(joints), dtype=int)
        worst_q = worst_dq = 0.0
        for _ in range(env.unwrapped.frame_skip):
            mujoco.mj_step(m, d)
            for i, j in enumerate(joints):
                q, dq = d.qpos[m.jnt_qposadr[j]], d.qvel[m.jnt_dofadr[j]]
                lo, hi = m.jnt_range[j]
                over_q = max(q - hi, lo - q, 0.0) if m.jnt_limited[j] else 0.0
                over_dq = max(abs(dq) - dq_max[i], 0.0)
                counts[i] += over_q > 1e-9 or over_dq > 1e-9
                worst_q, worst_dq = max(worst_q, over_q), max(worst_dq, over_dq)
        per_step.append((counts, worst_q, worst_dq))
    return per_step


@pytest.mark.parametrize(
    ("env_id", "dq_max"),
    [("Pusher-v5", np.full(7, 3.0)), ("SafeJoints/ArmReach-v0", None), ("SafeJoints/SingleJoint-v0", None)],
)
def test_monitor_counts_what_a_brute_force_replay_finds(env_id, dq_max):
    monitor = SubstepViolationMonitor(gym.make(env_id), dq_max=dq_max)
    dq_max = monitor.dq_max
    monitor.reset(seed=7)
    actions = _random_actions(monitor.action_space, 150, seed=1)
    infos = [monitor.step(a)[4]["monitor"] for a in actions]
    expected = _brute_force_counts(env_id, 7, actions, dq_max)
    for info, (counts, worst_q, worst_dq) in zip(infos, expected, strict=True):
        assert np.array_equal(info["per_joint"], counts)
        assert info["violations"] == counts.sum()
        assert info["max_position_overshoot"] == worst_q and info["max_velocity_overshoot"] == worst_dq
    assert sum(i["violations"] for i in infos) > 0  # the replay exercised the counting
    assert monitor.total_violations == sum(i["violations"] for i in infos)
    assert monitor.steps_with_violation == sum(i["violating_substeps"] > 0 for i in infos)
    assert monitor.total_substeps == 150 * monitor.unwrapped.frame_skip


def test_pusher_random_policy_leaves_its_nominal_range_often():
    monitor = SubstepViolationMonitor(gym.make("Pusher-v5"))
    monitor.reset(seed=0)
    monitor.action_space.seed(0)
    for _ in range(300):
        _, _, terminated, truncated, _ = monitor.step(monitor.action_space.sample())
        if terminated or truncated:
            monitor.reset()
    fraction = monitor.steps_with_violation / monitor.total_steps
    assert 0.2 < fraction < 0.7, fraction  # about 36-50 % depending on how it is counted
    assert monitor.max_position_overshoot > 1e-3
    assert np.isinf(monitor.dq_max).all()  # Pusher has no joint_limits: velocities unchecked


def test_totals_survive_resets_until_reset_totals():
    monitor = SubstepViolationMonitor(gym.make("SafeJoints/ArmReach-v0"))
    for seed in range(2):
        monitor.reset(seed=seed)
        for a in _random_actions(monitor.action_space, 30, seed):
            monitor.step(a)
    summary = monitor.summary()
    assert summary["steps"] == 60 and summary["substeps"] == 300 and summary["violations"] > 0
    assert summary["per_joint"].sum() == summary["violations"]
    monitor.reset_totals()
    assert monitor.summary()["violations"] == 0 and monitor.total_steps == 0


def test_exact_limit_is_not_a_violation_and_tolerance_applies():
    monitor = SubstepViolationMonitor(gym.make("SafeJoints/SingleJoint-v0", frame_skip=1), tolerance=1e-6)
    u = monitor.unwrapped
    monitor.reset(seed=0)
    u.set_state(np.array([2.0]), np.array([0.0]))
    info = monitor.step(np.zeros(1, dtype=np.float32))[4]["monitor"]
    assert info["violations"] == 0
    u.set_state(np.array([1.9999]), np.array([5.0]))  # |dq| = dq_max exactly, moving out
    info = monitor.step(np.zeros(1, dtype=np.float32))[4]["monitor"]
    assert info["violations"] == 1 and info["max_position_overshoot"] > 1e-6


def test_unlimited_joints_are_checked_for_velocity_only():
    monitor = SubstepViolationMonitor(gym.make("Reacher-v5"), dq_max=1.0)
    assert monitor.selection.limited.tolist() == [False, True]
    monitor.reset(seed=0)
    u = monitor.unwrapped
    qpos, qvel = u.data.qpos.copy(), np.zeros(u.model.nv)
    qpos[0] = 25.0  # far outside any range, but joint0 has none
    u.set_state(qpos, qvel)
    info = monitor.step(np.zeros(2, dtype=np.float32))[4]["monitor"]
    assert info["violations"] == 0 and info["max_position_overshoot"] == 0.0
    qvel[0] = 3.0
    u.set_state(qpos, qvel)
    info = monitor.step(np.zeros(2, dtype=np.float32))[4]["monitor"]
    assert info["per_joint"].tolist() == [2, 0]  # both substeps over 1 rad/s


def test_monitor_config_errors():
    with pytest.raises(ParameterError, match=r"dq_max must be positive, a scalar or shape \(7,\)"):
        SubstepViolationMonitor(gym.make("Pusher-v5"), dq_max=[1.0, 2.0])
    with pytest.raises(ParameterError, match="tolerance must be a finite number"):
        SubstepViolationMonitor(gym.make("Pusher-v5"), tolerance=-1.0)
    with pytest.raises(ParameterError, match="joints must be hinge or slide"):
        SubstepViolationMonitor(gym.make("Ant-v5"), joints=["root"])


@pytest.mark.skipif(not hasattr(safe_joints, "SafeJointsWrapper"), reason="SafeJointsWrapper not available yet")
@pytest.mark.parametrize("env_id", ["SafeJoints/ArmReach-v0", "SafeJoints/SingleJoint-v0"])
@pytest.mark.parametrize("spec", [{"type": "worst_case", "wbar_fraction": 0.33},
                                  {"type": "adversarial", "wbar_fraction": 0.33}])
@pytest.mark.parametrize("method", ["robust", "viability"])
def test_robust_bounds_never_violate_under_bounded_disturbance(env_id, spec, method):
    """The paper's claim, recounted independently: robust bounds with wbar = 0.33 ddq_max keep a
    policy that drives every joint at full acceleration toward q_max inside the limits at every
    substep; the non-robust viability bounds (wbar = 0) do not."""
    base = gym.make(env_id)
    wbar = 0.33 * base.unwrapped.joint_limits.ddq_max if method == "robust" else 0.0
    safe = safe_joints.SafeJointsWrapper(DisturbanceWrapper(base, spec), wbar=wbar, method=method)
    env = SubstepViolationMonitor(safe)
    env.reset(seed=0)
    for _ in range(50):
        env.step(np.ones(env.action_space.shape, dtype=np.float32))
    if method == "robust":
        assert env.total_violations == 0, env.summary()
    else:
        assert env.total_violations > 0
