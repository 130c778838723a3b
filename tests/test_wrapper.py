"""SafeJointsWrapper on Gymnasium's Pusher-v5 and Reacher-v5: API conformance, SB3 training, safety of
random rollouts counted independently at every physics substep, the Pusher start state, projections,
unlimited joints, joint subsets and the benchmark's smoke run.

The violation counts here never come from the wrapper: :class:`SubstepRecorder` is a
:class:`safe_joints.SubstepHook` of its own that reads ``qpos``/``qvel`` after every physics substep
and compares them with the model's ``jnt_range`` and the ``dq_max`` the test passed. It also
records the velocity at the start of each substep, so ``(dq_end - dq_start) / h`` is the
acceleration the simulator really applied.

:class:`SubstepRecorder` and the other helpers (:func:`wrap`, :func:`random_rollout`, :func:`write_env`, ...)
are in ``wrapped_envs.py``.
"""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.spaces import Box
from gymnasium.utils.env_checker import check_env
from wrapped_envs import (
    PUSHER_DQ_MAX,
    REACHER_DQ_MAX,
    TOL,
    SubstepRecorder,
    actuated_joint_names,
    random_rollout,
    wrap,
    write_env,
)

from safe_joints import SafeJointsWrapper

ROLLOUT_STEPS = 3000


# ------------------------------ API conformance
@pytest.mark.parametrize("projection", ["clip", "scale"])
@pytest.mark.parametrize("action", ["acceleration", "native"])
@pytest.mark.parametrize(("env_id", "dq_max"), [("Pusher-v5", PUSHER_DQ_MAX), ("Reacher-v5", REACHER_DQ_MAX)])
def test_check_env_passes(env_id, dq_max, action, projection):
    """Gymnasium's env checker accepts the wrapped env in every action mode and projection."""
    wrapped = SafeJointsWrapper(gym.make(env_id), dq_max=dq_max, action=action, projection=projection)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the checker's advice about infinite observation bounds etc.
        check_env(wrapped, skip_render_check=True)
    n = wrapped.unwrapped.model.nu
    if action == "acceleration":
        assert wrapped.action_space == Box(-1.0, 1.0, (n,), np.float32)
    else:
        assert wrapped.action_space == wrapped.env.action_space
    assert wrapped.observation_space == wrapped.env.observation_space
    _, info = wrapped.reset(seed=3)
    assert isinstance(info["reset_viable"], bool)
    _, _, _, _, info = wrapped.step(wrapped.action_space.sample())
    for key in ("cost", "violations", "intervention", "acc_bounds", "acceleration", "saturated", "recovering"):
        assert key in info, key
    lower, upper = info["acc_bounds"]
    assert lower.shape == upper.shape == info["acceleration"].shape == (n,)


def test_check_env_passes_with_margins_and_the_constructor_args_rebuild_it():
    """Margins on Pusher-v5 (native actions): the checker accepts it, and the recorded constructor
    arguments (RecordConstructorArgs, used by gymnasium's spec machinery) include the margins."""
    wrapped = SafeJointsWrapper(gym.make("Pusher-v5"), dq_max=PUSHER_DQ_MAX, action="native", position_margin=0.1,
                                velocity_margin=0.5)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        check_env(wrapped, skip_render_check=True)
    kwargs = wrapped.spec.additional_wrappers[-1].kwargs  # the wrapper's WrapperSpec
    assert kwargs["position_margin"] == 0.1 and kwargs["velocity_margin"] == 0.5
    rebuilt = SafeJointsWrapper(gym.make("Pusher-v5"), **kwargs)
    assert rebuilt.bound_limits == wrapped.bound_limits


class _StepStats(gym.Wrapper):
    """Counts steps and sums ``info["violations"]`` of the wrapper below it."""

    def __init__(self, env):
        super().__init__(env)
        self.steps = 0
        self.violations = 0

    def step(self, action):
        out = self.env.step(action)
        self.steps += 1
        self.violations += out[4]["violations"]
        return out


def _stats_wrapper(env, **kwargs):
    return _StepStats(SafeJointsWrapper(env, **kwargs))


def _train_ppo(n_steps: int, total: int):
    pytest.importorskip("stable_baselines3")
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env

    torch.set_num_threads(1)
    venv = make_vec_env("Pusher-v5", n_envs=2, seed=0, wrapper_class=_stats_wrapper,
                        wrapper_kwargs={"dq_max": PUSHER_DQ_MAX})
    kwargs = {} if n_steps == 2048 else {"n_steps": n_steps, "batch_size": 64, "n_epochs": 2}
    model = PPO("MlpPolicy", venv, seed=0, device="cpu", verbose=0, **kwargs)
    model.learn(total)
    return model, [_find(env, _StepStats) for env in venv.envs]


def _find(env, cls):
    while not isinstance(env, cls):
        env = env.env
    return env


def test_sb3_ppo_learns_2048_steps_through_the_wrapper():
    """``make_vec_env(..., wrapper_class=SafeJointsWrapper)`` + ``PPO.learn(2048)`` with PPO's defaults
    (one 2048-step rollout per env); every step goes through the wrapper and none violates."""
    model, stats = _train_ppo(2048, 2048)
    assert model.num_timesteps >= 2048
    assert model.action_space == Box(-1.0, 1.0, (7,), np.float32)
    assert [s.steps for s in stats] == [2048, 2048]
    assert sum(s.violations for s in stats) == 0


def test_sb3_ppo_short_rollouts():
    """Several short PPO rollouts/updates (n_steps=64): resets between rollouts work through the wrapper."""
    model, stats = _train_ppo(64, 256)
    assert model.num_timesteps == 256
    assert [s.steps for s in stats] == [128, 128]


# ------------------------------ safety of random rollouts
@pytest.mark.parametrize("action", ["acceleration", "native"])
@pytest.mark.parametrize("env_id", ["Pusher-v5", "Reacher-v5"])
def test_random_rollout_never_leaves_the_limits(env_id, action):
    """A few thousand uniformly random actions: no joint outside its nominal range or velocity limit at
    any substep (independent recount), and the wrapper's ``info["violations"]`` agrees step by step.

    On Pusher-v5 a random policy very rarely (about 1 step in 10^4, see benchmarks/safety/wrapper_safety.py)
    drives the wrist into the table hard enough to saturate the motors; what follows such a step in
    its episode is outside the guarantee (test_pusher_pressing_on_the_table_saturates_before_it_violates)
    and is excluded here; Reacher-v5 has no contacts and must never saturate."""
    wrapped, rec = wrap(env_id, action=action)
    stats = random_rollout(wrapped, rec, ROLLOUT_STEPS, seed=1)
    covered = ~stats["after_saturation"]
    assert covered.mean() > 0.95
    if env_id == "Reacher-v5":
        assert covered.all()
    assert stats["recount"][covered].sum() == 0
    np.testing.assert_array_equal(stats["info_violations"], stats["recount"])
    assert len(rec.q) == wrapped.loop.frame_skip  # the recorder ran at every substep of the last step


@pytest.mark.parametrize(("env_id", "dq_max"), [("Pusher-v5", PUSHER_DQ_MAX), ("Reacher-v5", REACHER_DQ_MAX)])
def test_the_recount_sees_violations_of_the_unwrapped_env(env_id, dq_max):
    """The same recount on the raw env under random torques does find violations (so a 0 above means
    something): Pusher-v5 and Reacher-v5 both leave their nominal limits."""
    env = gym.make(env_id)
    rec = SubstepRecorder(env, actuated_joint_names(env.unwrapped.model), dq_max)
    env.reset(seed=1)
    env.action_space.seed(1)
    steps_outside = 0
    for _ in range(1000):
        rec.clear()
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        steps_outside += rec.violations() > 0
        if terminated or truncated:
            env.reset()
    assert steps_outside > 20


def test_info_violations_equals_the_recount_when_there_are_violations():
    """With method="naive" and a policy that always pushes every joint up, Pusher-v5 violates; the
    wrapper's per-step count matches the independent recount exactly (position or velocity, per joint
    and substep)."""
    wrapped, rec = wrap("Pusher-v5", method="naive")
    stats = random_rollout(wrapped, rec, 600, seed=2, policy=lambda w: np.ones(7))
    assert stats["recount"].sum() > 50
    np.testing.assert_array_equal(stats["info_violations"], stats["recount"])


def test_pusher_pressing_on_the_table_saturates_before_it_violates():
    """Known limitation, documented: a policy that always commands +ddq_max drives Pusher-v5's wrist
    into the table. Realising the commanded acceleration against that impact needs far more torque
    than the motors have (ctrlrange ±2), so the controls saturate, and the joints may then leave the
    kernel and violate later in the episode. The guarantee holds as long as the torque suffices: no
    step violates unless a control has saturated earlier in the same episode."""
    wrapped, rec = wrap("Pusher-v5")
    wrapped.reset(seed=0)
    saturated_in_episode = False
    saturated_steps = violating_steps = unexplained = 0
    for _ in range(1000):
        rec.clear()
        _, _, terminated, truncated, info = wrapped.step(np.ones(7))
        saturated_in_episode |= info["saturated"]
        saturated_steps += info["saturated"]
        if rec.violations():
            violating_steps += 1
            unexplained += not saturated_in_episode
        assert info["violations"] == rec.violations()
        if terminated or truncated:
            wrapped.reset()
            saturated_in_episode = False
    assert saturated_steps > 0  # the scenario happens: the wrist does hit the table
    assert unexplained == 0, f"{unexplained} of {violating_steps} violating steps without an earlier saturation"


# ------------------------------ Pusher's start state
def test_pusher_starts_on_its_upper_limits_and_recovers_without_violation():
    """Pusher-v5 resets with elbow and wrist flex exactly at q_max = 0 and |dq| <= 0.005 rad/s, i.e.
    outside the (narrowed) kernel: ``reset_viable`` is False, the first step brakes those joints at
    full -ddq_max whatever the action (Algorithm 4), they move strictly inside at the first substep,
    nothing violates, and the wrapper leaves recovery within a few steps."""
    wrapped, rec = wrap("Pusher-v5")
    model = wrapped.unwrapped.model
    names = actuated_joint_names(model)
    elbow, wrist = names.index("r_elbow_flex_joint"), names.index("r_wrist_flex_joint")
    for seed in range(5):
        _, info = wrapped.reset(seed=seed)
        q0 = wrapped.unwrapped.data.qpos[rec.qadr].copy()
        assert q0[elbow] == rec.hi[elbow] == 0.0 and q0[wrist] == rec.hi[wrist] == 0.0
        assert info["reset_viable"] is False
        ddq_max = wrapped.joint_limits.ddq_max
        recovered_at = None
        for step in range(10):
            rec.clear()
            _, _, _, _, info = wrapped.step(np.ones(7))  # the policy pushes toward the limit
            if step == 0:
                assert info["recovering"] is True
                for j in (elbow, wrist):
                    assert info["acceleration"][j] == pytest.approx(-ddq_max[j], rel=1e-12)
                    assert rec.q[0][j] < 0.0  # strictly inside after the first substep
            assert not info["saturated"]
            assert rec.violations() == 0 and info["violations"] == 0
            q = np.array(rec.q)
            assert np.all(q[:, [elbow, wrist]] <= 0.0)
            if recovered_at is None and not info["recovering"]:
                recovered_at = step
        assert recovered_at is not None and recovered_at <= 3


def test_reacher_starts_viable():
    """Reacher-v5 starts near the middle of its range, at low speed: viable."""
    wrapped, _ = wrap("Reacher-v5", recorder=False)
    for seed in range(5):
        assert wrapped.reset(seed=seed)[1]["reset_viable"] is True


# ------------------------------ projections
def _state_with_nonzero_bounds(wrapped, seed):
    """Reset and step a few random actions so the bounds are not the recovery collapse."""
    wrapped.reset(seed=seed)
    rng = np.random.default_rng(seed)
    for _ in range(5):
        wrapped.step(rng.uniform(-1, 1, wrapped.action_space.shape))


@pytest.mark.parametrize("env_id", ["Pusher-v5", "Reacher-v5"])
def test_scale_projection_maps_the_action_box_onto_the_bounds(env_id):
    """projection="scale": -1 gives the lower bound, +1 the upper bound, 0 the midpoint, and u in
    between the affine interpolation, joint by joint (bounds read before the step)."""
    wrapped, _ = wrap(env_id, recorder=False, projection="scale")
    _state_with_nonzero_bounds(wrapped, seed=4)
    n = wrapped.action_space.shape[0]
    ddq_max = wrapped.joint_limits.ddq_max
    for u in (-np.ones(n), np.ones(n), np.zeros(n), np.linspace(-1, 1, n), np.full(n, 1.5), np.linspace(-3, 2, n)):
        lower, upper = wrapped.current_bounds()
        _, _, _, _, info = wrapped.step(u)
        np.testing.assert_allclose(info["acc_bounds"][0], lower, rtol=0, atol=1e-12)
        np.testing.assert_allclose(info["acc_bounds"][1], upper, rtol=0, atol=1e-12)
        expected = lower + (np.clip(u, -1, 1) + 1.0) / 2.0 * (upper - lower)  # out-of-box actions clipped first
        np.testing.assert_allclose(info["acceleration"], expected, rtol=0, atol=1e-12)
        change = np.linalg.norm(info["acceleration"] - u * ddq_max) / np.linalg.norm(ddq_max)  # clip included
        assert info["intervention"] == pytest.approx(change, rel=1e-9, abs=1e-15)
    assert np.any(upper - lower > 1e-3)  # not a collapsed interval


@pytest.mark.parametrize("env_id", ["Pusher-v5", "Reacher-v5"])
def test_clip_projection_clips_the_scaled_action(env_id):
    """projection="clip": a = clip(u * ddq_max, lower, upper); out-of-box actions are clipped to ±1
    first; the intervention is ||a - u ddq_max|| / ||ddq_max|| with the action as given (the clip to ±1
    is a change too)."""
    wrapped, _ = wrap(env_id, recorder=False)
    _state_with_nonzero_bounds(wrapped, seed=5)
    ddq_max = wrapped.joint_limits.ddq_max
    n = ddq_max.shape[0]
    for u in (np.ones(n), -np.ones(n), np.linspace(-1, 1, n), np.full(n, 0.3), np.full(n, 1.5), np.linspace(-3, 2, n)):
        _, _, _, _, info = wrapped.step(u)
        lower, upper = info["acc_bounds"]
        assert np.all(lower <= upper)
        expected_accel = np.clip(np.clip(u, -1, 1) * ddq_max, lower, upper)
        np.testing.assert_allclose(info["acceleration"], expected_accel, rtol=0, atol=1e-12)
        expected = np.linalg.norm(info["acceleration"] - u * ddq_max) / np.linalg.norm(ddq_max)
        assert info["intervention"] == pytest.approx(expected, rel=1e-9, abs=1e-15)


@pytest.mark.parametrize("projection", ["clip", "scale"])
def test_the_intervention_of_a_huge_action_is_finite(projection):
    """Actions whose square overflows (1e200, the largest float64) give a finite, exact intervention."""
    wrapped = SafeJointsWrapper(gym.make("Reacher-v5"), dq_max=REACHER_DQ_MAX, projection=projection)
    wrapped.reset(seed=0)
    ddq_max = wrapped.joint_limits.ddq_max
    for u in (np.array([1e200, 0.0]), np.array([1.7e308, -1.7e308])):
        _, _, _, _, info = wrapped.step(u)
        assert np.all(np.abs(info["acceleration"]) <= ddq_max)
        scale = ddq_max / np.linalg.norm(ddq_max)
        expected = np.linalg.norm(scale * (info["acceleration"] / ddq_max - u) / 1e300) * 1e300  # (no overflow)
        assert np.isfinite(info["intervention"]) and info["intervention"] == pytest.approx(expected, rel=1e-12)


def test_a_native_control_beyond_ddq_max_is_an_intervention():
    """Native mode, Reacher-v5 at rest: full torque accelerates the joints beyond the estimated ddq_max
    (MuJoCo's own qacc on a copy says by how much); the wrapper clips it and says so."""
    import mujoco

    wrapped = SafeJointsWrapper(gym.make("Reacher-v5"), dq_max=REACHER_DQ_MAX, action="native")
    wrapped.reset(seed=0)
    u = wrapped.unwrapped
    m, d = u.model, mujoco.MjData(u.model)
    d.qpos[:], d.qvel[:], d.ctrl[:] = u.data.qpos, u.data.qvel, 1.0
    mujoco.mj_forward(m, d)
    native = d.qacc[wrapped.selection.dof_adr]
    ddq_max = wrapped.joint_limits.ddq_max
    assert np.any(np.abs(native) > ddq_max)
    _, _, _, _, info = wrapped.step(np.ones(2, np.float32))
    lower, upper = info["acc_bounds"]
    np.testing.assert_allclose(info["acceleration"], np.clip(np.clip(native, -ddq_max, ddq_max), lower, upper),
                               rtol=0, atol=1e-9)
    expected = np.linalg.norm(info["acceleration"] - native) / np.linalg.norm(ddq_max)
    assert expected > 0.1 and info["intervention"] == pytest.approx(expected, rel=1e-9)


# ------------------------------ unlimited joint, subsets
def test_reacher_unlimited_joint_is_bounded_in_velocity_only():
    """Reacher-v5's joint0 has no range: always commanding +1 spins it several turns (far past any
    placeholder range) at up to dq_max, never faster; at rest it gets the full ±ddq_max at any angle."""
    wrapped, rec = wrap("Reacher-v5", make_kwargs={"max_episode_steps": 400})
    model = wrapped.unwrapped.model
    assert not model.jnt_limited[rec.qadr[0]] and model.jnt_limited[1]
    wrapped.reset(seed=0)
    q_all, dq_all = [], []
    for _ in range(300):
        rec.clear()
        _, _, _, _, info = wrapped.step(np.array([1.0, 0.0]))
        assert info["violations"] == 0 and rec.violations() == 0
        q_all += rec.q
        dq_all += rec.dq
    q, dq = np.array(q_all), np.array(dq_all)
    assert q[-1, 0] - q[0, 0] > 4 * np.pi
    assert dq[:, 0].max() <= REACHER_DQ_MAX + TOL
    assert dq[:, 0].max() > 0.98 * REACHER_DQ_MAX
    ddq_max = wrapped.joint_limits.ddq_max
    data = wrapped.unwrapped.data
    for angle in (-50.0, 0.0, 123.4):
        qpos = data.qpos.copy()
        qpos[0] = angle
        qpos[1] = 0.0
        wrapped.unwrapped.set_state(qpos, np.zeros(model.nv))
        lower, upper = wrapped.current_bounds()
        assert upper[0] == pytest.approx(ddq_max[0], rel=1e-12)
        assert lower[0] == pytest.approx(-ddq_max[0], rel=1e-12)


TWO_ARMS = """<mujoco><compiler angle="radian"/><option timestep="0.01"/><worldbody>
  <body name="left"><joint name="left" type="hinge" axis="0 0 1" range="-1 1" damping="0.1"/>
    <geom type="capsule" fromto="0 0 0 0.3 0 0" size="0.03" mass="1" contype="0" conaffinity="0"/></body>
  <body name="right" pos="0 1 0"><joint name="right" type="hinge" axis="0 0 1" range="-1 1"/>
    <geom type="capsule" fromto="0 0 0 0.3 0 0" size="0.03" mass="1" contype="0" conaffinity="0"/></body>
</worldbody><actuator><motor joint="left" ctrlrange="-5 5"/><motor joint="right" ctrlrange="-5 5"/></actuator>
</mujoco>"""


def test_joint_subset_api(tmp_path):
    """``joints=[...]`` on a model of two independent arms: the per-joint info has the subset's size,
    the action space one more entry (the other arm's motor passes through: 0 maps to the middle of
    its control range, 0), the subset's joint gets exactly the commanded acceleration, and the
    other arm's actuator gets zero control."""
    wrapped = SafeJointsWrapper(write_env(tmp_path, TWO_ARMS), dq_max=2.0, ddq_max=5.0, joints=["right"])
    rec = SubstepRecorder(wrapped, ["right"], dq_max=2.0)
    assert wrapped.action_space == Box(-1.0, 1.0, (2,), np.float32)
    assert wrapped.selection.names == ("right",)
    wrapped.reset(seed=0)
    for action in (0.5, -0.5, 1.0):
        rec.clear()
        _, _, _, _, info = wrapped.step(np.array([action, 0.0]))
        assert info["acceleration"].shape == info["acc_bounds"][0].shape == (1,)
        for ctrl in rec.ctrl0:
            assert ctrl[0] == 0.0 and ctrl[1] != 0.0
        np.testing.assert_allclose(np.concatenate(rec.accel), info["acceleration"][0], atol=1e-6)
