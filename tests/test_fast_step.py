"""The per-step fast paths: the wrapper's one compiled call and the loop's cached compiled step.

A cached compiled step is reused only while the hooks, their work and the control callback are
what it was built for: every way of changing them must make the next step run the new hooks.
"""

from __future__ import annotations

import warnings

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import envs  # noqa: F401  (registers SafeJoints/ ids)
from envs import DisturbanceWrapper, SubstepViolationMonitor
from safe_joints import ActionError, ModelChangedError, ParameterError, SafeJointsWrapper, SubstepHook
from safe_joints.engine import flat as _flat
from safe_joints.engine.model_watch import _OPTION_OFFSETS

CASES = [("Reacher-v5", dict(dq_max=5.0)), ("Pusher-v5", dict(dq_max=1.0, velocity_margin=0.2))]


class _Counter(SubstepHook):
    """A Python hook (no compiled work): counts its substeps."""

    def __init__(self) -> None:
        self.substeps = 0

    def end_substep(self, model, data, substep):
        self.substeps += 1


def _wrapped(env_id: str, kwargs: dict, action: str = "acceleration") -> SafeJointsWrapper:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        env = SafeJointsWrapper(gym.make(env_id), action=action, **kwargs)
    env.reset(seed=0)
    return env


@pytest.mark.parametrize("env_id,kwargs", CASES)
@pytest.mark.parametrize("action", ["acceleration", "native"])
def test_the_wrapper_step_setup_is_flattened(env_id, kwargs, action):
    env = _wrapped(env_id, kwargs, action)
    env.step(np.zeros(env.action_space.shape))
    assert _flat.flatten(env._setup) is not None  # else every step unboxes the whole NamedTuple (~4 µs)


@pytest.mark.parametrize("env_id", ["SafeJoints/SingleJoint-v0", "SafeJoints/ArmReach-v0", "SafeJoints/PandaReach-v0"])
def test_the_step_setup_of_the_projects_envs_is_flattened(env_id):
    env = _wrapped(env_id, {})
    env.step(np.zeros(env.action_space.shape))
    assert _flat.flatten(env._setup) is not None


@pytest.mark.parametrize("env_id,kwargs", CASES)
def test_a_hook_added_or_removed_after_the_step_was_cached_is_followed(env_id, kwargs):
    env = _wrapped(env_id, kwargs)
    loop, k = env.loop, env.unwrapped.frame_skip
    zero = np.zeros(env.action_space.shape)
    for _ in range(3):
        env.step(zero)
    compiled = loop.compiled_steps
    assert compiled == 3 and loop._fast is not None
    counter = _Counter()
    loop.add(counter)
    for _ in range(2):
        env.step(zero)
    assert counter.substeps == 2 * k and loop.compiled_steps == compiled  # the Python hook ran: not compiled
    loop.remove(counter)
    env.step(zero)
    assert counter.substeps == 2 * k and loop.compiled_steps == compiled + 1
    loop.hooks.insert(0, counter)  # the list changed in place, not through add()
    env.step(zero)
    assert counter.substeps == 3 * k and loop.compiled_steps == compiled + 1


@pytest.mark.parametrize("env_id,kwargs", CASES)
def test_a_monitor_added_after_the_step_was_cached_records_every_substep(env_id, kwargs):
    env = _wrapped(env_id, kwargs)
    zero = np.zeros(env.action_space.shape)
    env.step(zero)
    monitor = SubstepViolationMonitor(env, dq_max=1e-6)  # a joint moving at all violates
    rng = np.random.default_rng(0)
    for _ in range(4):
        monitor.step(rng.uniform(-1, 1, env.action_space.shape))
    k = env.unwrapped.frame_skip
    assert monitor.total_substeps == 4 * k and monitor.total_violating_substeps == 4 * k
    assert env.loop.compiled_steps == 5  # the monitor describes its work: still compiled


@pytest.mark.parametrize("env_id,kwargs", CASES)
def test_compiled_false_after_the_step_was_cached_runs_from_python(env_id, kwargs):
    env = _wrapped(env_id, kwargs)
    zero = np.zeros(env.action_space.shape)
    env.step(zero)
    env.loop.compiled = False
    env.step(zero)
    assert env.loop.compiled_steps == 1
    env.loop.compiled = True
    env.step(zero)
    assert env.loop.compiled_steps == 2


@pytest.mark.parametrize("env_id,kwargs", CASES)
def test_a_python_callback_installed_after_the_step_was_cached_runs_at_every_stage(env_id, kwargs):
    env = _wrapped(env_id, kwargs)
    zero = np.zeros(env.action_space.shape)
    env.step(zero)
    calls = []
    stages = 4 if env.loop.integrator == "RK4" else 1
    mujoco.set_mjcb_control(lambda m, d: calls.append(d.time))
    try:
        for _ in range(3):
            env.step(zero)
    finally:
        mujoco.set_mjcb_control(None)
    assert len(calls) == 3 * env.unwrapped.frame_skip * stages
    env.step(zero)
    assert len(calls) == 3 * env.unwrapped.frame_skip * stages and env.loop._fast is not None


def test_a_disturbance_with_the_wrapper_is_reused_compiled_and_its_samples_change_every_step():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        base = gym.make("SafeJoints/SingleJoint-v0")
        lim = base.unwrapped.joint_limits
        env = SafeJointsWrapper(DisturbanceWrapper(base, {"type": "uniform", "wbar_fraction": 0.33}),
                                wbar=0.33 * lim.ddq_max)
    env.reset(seed=0)
    samples = []
    for _ in range(5):
        _, _, _, _, info = env.step(np.zeros(env.action_space.shape))
        samples.append(info["disturbance"])
    assert env.loop.compiled_steps == 5 and env.loop._fast is not None and len(env.loop._fast.hooks) == 2
    assert all(not np.array_equal(a, b) for a, b in zip(samples, samples[1:]))  # drawn anew at every step


@pytest.mark.parametrize("env_id,kwargs", CASES)
def test_the_compiled_count_equals_an_independent_count(env_id, kwargs):
    env = _wrapped(env_id, kwargs)
    sel, lim = env.selection, env.joint_limits
    rng = np.random.default_rng(1)
    env.unwrapped.data.qvel[sel.dof_adr] = 1.5 * lim.dq_max  # start outside the velocity limits: counted
    for _ in range(20):
        _, _, _, _, info = env.step(rng.uniform(-1, 1, env.action_space.shape))
        q, dq = env.controller.q_log, env.controller.dq_log
        outside = (np.abs(dq) > lim.dq_max + 1e-9) | (sel.limited & ((q > lim.q_max + 1e-9) | (q < lim.q_min - 1e-9)))
        assert env.controller.violations == info["violations"] == int(outside.sum())


class _LongerAction(gym.ActionWrapper):
    """An env whose action space is not the model's controls (8 more entries, dropped)."""

    def __init__(self, env):
        super().__init__(env)
        nu = env.action_space.shape[0]
        self.action_space = gym.spaces.Box(-1.0, 1.0, (nu + 8,), np.float32)

    def action(self, action):
        return action[: self.env.action_space.shape[0]]


def test_native_actions_need_an_action_space_of_the_models_controls():
    with pytest.raises(ParameterError, match=r"action='native' needs the env's action space to hold the model's "
                                             r"controls, shape \(2,\)\. Got: shape \(10,\)"):
        SafeJointsWrapper(_LongerAction(gym.make("Reacher-v5")), dq_max=5.0, action="native")


@pytest.mark.parametrize("compiled", [True, False])
def test_a_model_change_is_reported_before_a_non_finite_native_action(compiled):
    env = _wrapped("Pusher-v5", dict(dq_max=1.0), "native")
    env.loop.compiled = compiled
    env.unwrapped.model.actuator_gear[0, 0] *= 2
    with pytest.raises(ModelChangedError, match=r"Got: actuator_gear changed"):
        env.step(np.full(env.action_space.shape, np.nan))


@pytest.mark.skipif(_OPTION_OFFSETS is None, reason="mjOption scalars compared from Python on this MuJoCo build")
def test_a_sign_change_of_an_option_scalar_is_a_named_model_change():
    env = _wrapped("Reacher-v5", dict(dq_max=5.0))
    assert env.unwrapped.model.opt.density == 0.0
    env.unwrapped.model.opt.density = -0.0  # equal by !=, different bytes
    with pytest.raises(ModelChangedError, match=r"Got: the bytes of an mjOption scalar changed"):
        env.step(np.zeros(env.action_space.shape))


def test_a_longer_action_is_refused_with_the_shape_the_step_was_built_for():
    env = _wrapped("Reacher-v5", dict(dq_max=5.0), "native")
    with pytest.raises(ActionError, match=r"action must have shape \(2,\)\. Got: shape \(3,\)"):
        env.step(np.zeros(3))


def test_the_small_solver_matches_numpy_and_reports_singular_matrices():
    """solve_in_place (no allocation: native conversion, tree solves) against numpy's LU solve on random
    well-conditioned systems up to 12 x 12, pivoting included; a rank-deficient matrix is refused."""
    from safe_joints.core.linalg import solve_in_place, solve_small

    rng = np.random.default_rng(3)
    for trial in range(300):
        n = int(rng.integers(1, 13))
        A = rng.normal(size=(n, n)) + (np.eye(n) * n if trial % 2 else 0.0)  # odd trials diagonally dominant
        if abs(np.linalg.det(A)) < 1e-3:
            continue
        b = rng.normal(size=n)
        want = np.linalg.solve(A, b)
        x, work = b.copy(), A.copy()
        assert solve_in_place(work, x)
        np.testing.assert_allclose(x, want, rtol=1e-8, atol=1e-8)
        np.testing.assert_allclose(solve_small(A, b), want, rtol=1e-8, atol=1e-8)
    singular = np.array([[1.0, 2.0], [2.0, 4.0]])
    assert solve_small(singular, np.ones(2)) is None
    assert not solve_in_place(singular.copy(), np.ones(2))
    # a NaN in the pivot column is taken as the pivot (numpy's argmax would pick it): NaN out, not "singular"
    assert np.isnan(solve_small(np.array([[0.0, 1.0], [np.nan, 1.0]]), np.ones(2))).all()


def test_acc_bounds_are_a_fresh_two_row_array_at_every_step():
    """info["acc_bounds"]: a (2, n) array, rows lower and upper, which the next step does not overwrite."""
    env = _wrapped("Pusher-v5", dict(dq_max=1.0))
    first = env.step(np.zeros(7, np.float32))[4]
    bounds, accel = first["acc_bounds"].copy(), first["acceleration"].copy()
    assert isinstance(first["acc_bounds"], np.ndarray) and first["acc_bounds"].shape == (2, 7)
    lower, upper = first["acc_bounds"]
    assert np.all(lower <= accel) and np.all(accel <= upper)
    for _ in range(3):
        env.step(np.ones(7, np.float32))
    np.testing.assert_array_equal(first["acc_bounds"], bounds)
    np.testing.assert_array_equal(first["acceleration"], accel)


def test_the_loop_steps_again_after_a_hook_raised():
    """The loop's step token comes back when a step raises: the next step runs (no ConcurrentStepError)."""
    class Failing(SubstepHook):
        def apply(self, model, data):
            raise RuntimeError("hook failed")

    env = _wrapped("Pusher-v5", dict(dq_max=1.0))
    failing = Failing()
    env.loop.add(failing)
    with pytest.raises(RuntimeError, match="hook failed"):
        env.step(np.zeros(7, np.float32))
    env.loop.remove(failing)
    env.reset(seed=1)
    for _ in range(3):
        assert env.step(np.zeros(7, np.float32))[4]["violations"] == 0


def test_the_model_watch_names_the_first_changed_field_tails_included():
    """first_changed compares 8-byte words then the tail bytes of each field: a change in the last
    byte of a field whose size is not a multiple of 8 is found, and the first changed field is named."""
    from safe_joints.engine.model_watch import first_changed

    fields_now = [np.arange(13, dtype=np.uint8), np.arange(16, dtype=np.uint8), np.arange(5, dtype=np.uint8)]
    offsets = np.cumsum([0] + [-(-f.nbytes // 8) * 8 for f in fields_now])
    saved = np.zeros(int(offsets[-1]) // 8, dtype=np.int64)
    for f, at in zip(fields_now, offsets):
        saved.view(np.uint8)[at:at + f.nbytes] = f
    table = np.array([(f.ctypes.data, f.nbytes, at) for f, at in zip(fields_now, offsets)], dtype=np.int64)
    assert first_changed(table, saved) == -1
    fields_now[2][4] ^= 1  # the last (tail) byte of the third field
    assert first_changed(table, saved) == 2
    fields_now[0][12] ^= 0x80  # the tail of the first field too: the first is named
    assert first_changed(table, saved) == 0
    fields_now[0][12] ^= 0x80
    fields_now[1][3] ^= 4  # a word of the second field
    assert first_changed(table, saved) == 1


class _ReplacePassThrough(gym.ActionWrapper):
    """Between the safety wrapper and the env: hands the env a new array whose first control is replaced."""

    def __init__(self, env: gym.Env, value: float) -> None:
        super().__init__(env)
        self.value = value

    def action(self, action):
        out = np.array(action, dtype=np.float64)
        out[0] = self.value
        return out


def test_controls_changed_by_an_inner_wrapper_reach_the_simulation_on_the_compiled_step():
    """The compiled step copies the wrapper's own control array into data.ctrl; a control array that an
    inner wrapper replaced must be the one simulated (here the pass-through shoulder-pan motor's)."""
    inner = _ReplacePassThrough(gym.make("Pusher-v5"), value=0.3)
    env = SafeJointsWrapper(inner, dq_max=1.0, ddq_max=5.0, joints=list(range(1, 7)))  # joint 0 passes through
    env.reset(seed=0)
    data, rng = env.unwrapped.data, np.random.default_rng(0)
    for k in range(6):
        inner.value = 0.05 * (k + 1)
        env.step(rng.uniform(-1, 1, env.action_space.shape).astype(np.float32))
        assert data.ctrl[0] == inner.value
    assert env.loop.compiled_steps >= 5


@pytest.mark.parametrize("env_id,kwargs", CASES)
def test_hooks_see_the_steps_controls_in_data_ctrl_at_begin_compiled(env_id, kwargs):
    """A hook's begin_compiled runs before the compiled step: data.ctrl must already hold the controls the
    env was handed (acceleration mode: all 0 here, not the last substep's controls of the step before)."""
    env = _wrapped(env_id, kwargs)
    monitor = SubstepViolationMonitor(env, dq_max=10.0)
    hook = next(h for h in env.loop.hooks if h is not env.controller)
    seen, begin = [], hook.begin_compiled

    def recording(model, data, n_frames):
        seen.append(data.ctrl.copy())
        begin(model, data, n_frames)

    hook.begin_compiled = recording
    rng = np.random.default_rng(0)
    for _ in range(5):
        monitor.step(rng.uniform(-1, 1, env.action_space.shape).astype(np.float32))
        assert np.any(env.unwrapped.data.ctrl != 0.0)  # the controller's controls of the last substep
    assert len(seen) >= 4 and all(np.all(ctrl == 0.0) for ctrl in seen)
