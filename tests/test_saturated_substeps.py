"""``info["saturated_substeps"]``: the substeps of a step in which an actuator could not give the torque the
command needed, counted the same way by the compiled loop (Euler and RK4) and by the Python reference path,
and checked against an independent reading of MuJoCo's actuator forces at every substep."""

from __future__ import annotations

import gymnasium as gym
import mujoco
import numpy as np
import pytest

from safe_joints import SafeJointsWrapper

# more than the motors give, within dq_max >= dt ddq_max (dt: Pusher-v5 0.05 s, Reacher-v5 0.02 s)
DDQ_MAX = {"Pusher-v5": 19.0, "Reacher-v5": 49.0}


def _run(env_id: str, compiled: bool, steps: int = 40, python_callback: bool = False) -> list[int]:
    base = gym.make(env_id)
    if env_id == "Reacher-v5":
        base.unwrapped.model.actuator_gear[:, 0] = 0.05  # (its 200 N m motors never saturate on its light links)
    env = SafeJointsWrapper(base, dq_max=1.0, ddq_max=DDQ_MAX[env_id])
    env.loop.compiled = compiled
    if python_callback:  # (installed after the build: MuJoCo's compiler calls it too)
        mujoco.set_mjcb_control(lambda m, d: None)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    counts = []
    for _ in range(steps):
        scale = (0.0, 0.02, 1.0)[rng.integers(3)]  # steps with no, small and full pushes: some saturate
        *_, info = env.step((scale * rng.choice([-1.0, 1.0], env.action_space.shape)).astype(np.float32))
        assert 0 <= info["saturated_substeps"] <= env.unwrapped.frame_skip
        assert info["saturated"] == (info["saturated_substeps"] > 0)
        counts.append(info["saturated_substeps"])
    env.close()
    mujoco.set_mjcb_control(None)
    return counts


@pytest.mark.parametrize("env_id", ["Pusher-v5", "Reacher-v5"])  # Euler, RK4
def test_the_compiled_loop_and_the_python_path_count_the_same_saturated_substeps(env_id):
    fast, reference = _run(env_id, True), _run(env_id, False)
    assert fast == reference
    try:  # a Python control callback: the substeps from Python, the (RK4) stage work compiled
        staged = _run(env_id, True, python_callback=True)
    finally:
        mujoco.set_mjcb_control(None)
    assert staged == reference
    assert 0 < sum(fast) < len(fast) * gym.make(env_id).unwrapped.frame_skip  # some, not all


def test_no_saturation_counts_zero():
    env = SafeJointsWrapper(gym.make("Pusher-v5"), dq_max=1.0)  # the estimated ddq_max: deliverable
    env.reset(seed=0)
    for _ in range(30):
        *_, info = env.step(np.zeros(env.action_space.shape, np.float32))
        assert info["saturated_substeps"] == 0 and not info["saturated"]


def test_the_count_matches_an_independent_reading_of_the_actuator_forces():
    env = SafeJointsWrapper(gym.make("Pusher-v5"), dq_max=1.0, ddq_max=19.0)
    u = env.unwrapped
    m, d = u.model, u.data
    acts = env.selection.actuator_ids
    limit = np.abs(m.actuator_ctrlrange[acts]).max(axis=1) * m.actuator_gear[acts, 0]
    seen = []

    def recorder(model, data):  # called in mj_step1, before the wrapper's controls: actuator_force is still
        seen.append(bool(np.any(np.abs(data.actuator_force[acts]) >= limit - 1e-9)))  # the previous substep's

    env.reset(seed=1)
    rng = np.random.default_rng(1)
    mujoco.set_mjcb_control(recorder)
    try:
        for _ in range(20):
            seen.clear()
            scale = (0.0, 0.02, 1.0)[rng.integers(3)]
            *_, info = env.step((scale * rng.choice([-1.0, 1.0], env.action_space.shape)).astype(np.float32))
            at_limit = seen[1:] + [bool(np.any(np.abs(d.actuator_force[acts]) >= limit - 1e-9))]
            assert info["saturated_substeps"] == sum(at_limit)
    finally:
        mujoco.set_mjcb_control(None)
