"""A user's ``mujoco.set_mjcb_control`` callback, and wrapped envs stepped from several threads.

MuJoCo's control callback is one process-wide pointer; the wrapper's RK4 stages run from it too
(``safe_joints.engine.dispatch``). A foreign callback, installed before or after wrapping, must still run
at every stage of every substep (``frame_skip x 4`` calls per step under RK4, ``frame_skip``
otherwise), before the controller, on every path; envs stepped concurrently from several threads
must follow exactly the trajectories of a sequential run; one env stepped from two threads at once
raises. The independent recorder (``benchmarks/safety/callback_recorder.py``) counts calls and violations
per substep and injects its own bounded disturbance.
"""

from __future__ import annotations

import ctypes
import threading

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import envs
from benchmarks.safety import callback_recorder as recorder_module  # noqa: E402 - the repository root via conftest
from safe_joints import ConcurrentStepError, SafeJointsWrapper, SubstepHook, SubstepLoop
from safe_joints.engine import dispatch as _dispatch
from safe_joints.engine import mjlib as _mjlib


@pytest.fixture(autouse=True)
def _no_callback_left():
    yield
    mujoco.set_mjcb_control(None)


def _implicitfast_single_joint():
    env = gym.make("SafeJoints/SingleJoint-v0")
    env.unwrapped.model.opt.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    return env


ENVS = {  # name -> (make raw env, wrapper kwargs, stages per substep)
    "Reacher-v5 (RK4)": (lambda: gym.make("Reacher-v5"), {"dq_max": 5.0}, 4),
    "SingleJoint-v0 (RK4) + disturbance": (
        lambda: envs.DisturbanceWrapper(gym.make("SafeJoints/SingleJoint-v0"), {"type": "uniform", "wbar": 2.0}),
        {"wbar": 2.0}, 4),
    "Pusher-v5 (Euler)": (lambda: gym.make("Pusher-v5"), {"dq_max": 1.0, "position_margin": 0.1,
                                                           "velocity_margin": 0.5}, 1),
    "SingleJoint-v0 (implicitfast)": (_implicitfast_single_joint, {}, 1),
    "Pusher-v5 (Euler) native actions": (
        lambda: gym.make("Pusher-v5"), {"dq_max": 1.0, "position_margin": 0.1, "velocity_margin": 0.5,
                                        "action": "native"}, 1),
    "Reacher-v5 (RK4) native actions": (lambda: gym.make("Reacher-v5"), {"dq_max": 5.0, "action": "native"}, 4),
}


class _Counter:
    def __init__(self, data):
        self.data, self.calls, self.others = data, 0, 0

    def __call__(self, m, d):
        if d is self.data:
            self.calls += 1
        else:
            self.others += 1


@pytest.mark.parametrize("name", list(ENVS))
@pytest.mark.parametrize("installed", ["before wrapping", "after wrapping", "ctypes, after wrapping"])
@pytest.mark.parametrize("compiled", [True, False])
def test_a_foreign_callback_runs_at_every_stage_of_every_substep(name, installed, compiled):
    make, kwargs, stages = ENVS[name]
    raw = make()
    counter = _Counter(raw.unwrapped.data)
    if installed == "before wrapping":
        mujoco.set_mjcb_control(counter)
    env = SafeJointsWrapper(raw, **kwargs)
    SubstepLoop.attach(env).compiled = compiled
    env.reset(seed=0)
    env.step(env.action_space.sample())  # the dispatcher is installed now (RK4)
    keep = None
    if installed == "after wrapping":
        mujoco.set_mjcb_control(counter)
    elif installed.startswith("ctypes"):
        keep = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_void_p)(
            lambda m, d: setattr(counter, "calls", counter.calls + (d == raw.unwrapped.data._address)))
        mujoco.set_mjcb_control(keep)
    counter.calls = 0
    for _ in range(10):
        _, _, _, _, info = env.step(env.action_space.sample())
        assert info["violations"] == 0
    assert counter.calls == 10 * env.unwrapped.frame_skip * stages
    assert mujoco.get_mjcb_control() is (keep if keep is not None else counter)  # the user's object, unchanged
    # a C callback leaves the step compiled; a Python one makes the loop call MuJoCo from Python (see below)
    assert (SubstepLoop.attach(env).compiled_steps >= 10) == (compiled and keep is not None)


@pytest.mark.parametrize("name", ["Reacher-v5 (RK4)", "Pusher-v5 (Euler)"])
def test_an_exception_in_a_python_callback_reaches_the_caller(name):
    make, kwargs, _ = ENVS[name]
    env = SafeJointsWrapper(make(), **kwargs)
    env.reset(seed=0)
    env.step(env.action_space.sample())

    def failing(m, d):
        raise RuntimeError("user callback failed")

    mujoco.set_mjcb_control(failing)
    with pytest.raises(RuntimeError, match="user callback failed"):
        env.step(env.action_space.sample())
    mujoco.set_mjcb_control(None)
    env.reset(seed=0)
    _, _, _, _, info = env.step(env.action_space.sample())
    assert info["violations"] == 0


@pytest.mark.parametrize("name", ["Reacher-v5 (RK4)", "Pusher-v5 (Euler)"])
def test_the_controller_computes_its_controls_after_the_foreign_callback(name):
    """A callback that writes garbage into every control changes nothing: the controller runs after it."""
    make, kwargs, _ = ENVS[name]

    def rollout(callback):
        env = SafeJointsWrapper(make(), **kwargs)
        mujoco.set_mjcb_control(callback)
        env.reset(seed=4)
        env.action_space.seed(4)
        states = []
        for _ in range(40):
            env.step(env.action_space.sample())
            states.append(np.concatenate([env.unwrapped.data.qpos, env.unwrapped.data.qvel]))
        mujoco.set_mjcb_control(None)
        return np.array(states)

    def garbage(m, d):
        calls.append(1)
        d.ctrl[:] = 1e3

    calls = []
    clean = rollout(None)
    dirty = rollout(garbage)
    assert len(calls) > 0
    np.testing.assert_array_equal(clean, dirty)


@pytest.mark.parametrize("env_id", recorder_module.ENVS)
def test_an_independent_recorder_counts_every_call_and_no_violation(env_id):
    """The recorder injects |w| <= wbar (its own draws, at every stage); robust bounds keep every substep
    inside the nominal limits (Pusher-v5 with its training margins; saturated steps are counted apart)."""
    recorders = recorder_module.Recorders()
    env, rec = recorder_module.make_env(env_id, 0.5, recorders, seed=1)
    recorders.install()
    result = recorder_module.run_env(env, rec, 300, seed=1)
    assert result["steps_with_other_count"] == 0
    assert result["calls"] == 300 * result["expected_per_step"]
    assert result["time_errors"] == 0 and result["max_w_over_wbar"] == 1.0
    assert result["violations"] == 0 and result["wrapper_violations"] == 0


@pytest.mark.parametrize("seed", [0, 1])
def test_pusher_without_contacts_never_saturates_nor_violates_under_the_recorder(seed):
    """Table contacts are Pusher-v5's only force beyond its motors: with MuJoCo's contacts disabled, random and
    full-acceleration pushes toward the limits under the recorder's disturbance (uniform, seed 0; toward the
    limit, seed 1) never saturate a motor and never leave the nominal limits."""
    recorders = recorder_module.Recorders()
    env, rec = recorder_module.make_env("Pusher-v5", 0.5, recorders, seed=seed, contacts=False)
    assert env.unwrapped.model.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CONTACT
    recorders.install()
    result = recorder_module.run_env(env, rec, 1200, seed=seed)  # three 200-step blocks of pushes
    assert result["calls"] == 1200 * 5 and result["steps_with_other_count"] == 0
    assert result["time_errors"] == 0 and result["max_w_over_wbar"] > 0.99  # the disturbance was injected (at wbar)
    assert result["saturated_steps"] == 0
    assert result["violations"] == 0 and result["wrapper_violations"] == 0


def test_the_dispatcher_adopts_a_new_callback_and_survives_its_removal():
    raw = gym.make("Reacher-v5")
    other = mujoco.MjModel.from_xml_string('<mujoco><option integrator="RK4"/><worldbody><body><joint type="hinge"/>'
                                           '<geom size=".1" mass="1"/></body></worldbody></mujoco>')
    other_data = mujoco.MjData(other)
    env = SafeJointsWrapper(raw, dq_max=5.0)
    env.reset(seed=0)
    env.step(env.action_space.sample())
    assert _mjlib.CONTROL_CALLBACK.value == _dispatch.dispatcher_address()
    counter = _Counter(raw.unwrapped.data)
    mujoco.set_mjcb_control(counter)  # replaces the dispatcher's pointer
    assert _mjlib.CONTROL_CALLBACK.value != _dispatch.dispatcher_address()
    env.step(env.action_space.sample())
    assert _mjlib.CONTROL_CALLBACK.value == _dispatch.dispatcher_address() and counter.calls == 8
    mujoco.mj_step(other, other_data)  # another model, not wrapped: only the user's callback acts on it
    assert counter.others == 4
    mujoco.set_mjcb_control(None)
    for _ in range(5):
        _, _, _, _, info = env.step(env.action_space.sample())
    assert counter.calls == 8 and _dispatch.foreign() == 0 and info["violations"] == 0


# ---------------------------------------------------------------------------------------------- threads
def _thread_envs():
    """Two wrapped RK4 envs with their recorders (SingleJoint-v0 disturbed by DisturbanceWrapper, the
    recorder only watching; Reacher-v5 disturbed by the recorder)."""
    recorders = recorder_module.Recorders()
    single = SafeJointsWrapper(envs.DisturbanceWrapper(gym.make("SafeJoints/SingleJoint-v0"),
                                                       {"type": "uniform", "wbar": 2.0}), wbar=2.0)
    reacher = SafeJointsWrapper(gym.make("Reacher-v5"), dq_max=5.0, wbar=1.0)
    pairs = []
    for env, wbar in ((single, 0.0), (reacher, 1.0)):
        rec = recorder_module.Recorder(env.unwrapped, env.selection.names, env.joint_limits.dq_max, wbar, seed=2)
        pairs.append((env, recorders.add(rec)))
    return recorders, pairs


def _run(env, rec, steps, out):
    env.reset(seed=11)
    env.action_space.seed(11)
    rec.episode_start()
    for _ in range(steps):
        rec.active = True
        _, _, terminated, truncated, info = env.step(env.action_space.sample())
        rec.active = False
        out.append(np.concatenate([env.unwrapped.data.qpos, env.unwrapped.data.qvel, env.unwrapped.data.ctrl,
                                   [info["violations"]]]))
        if terminated or truncated:
            rec.check_state()
            env.reset()
            rec.episode_start()
    rec.check_state()


@pytest.mark.parametrize("as_c_function", [False, True])  # True: the steps stay wholly compiled
def test_envs_stepped_from_two_threads_follow_the_sequential_trajectories(as_c_function):
    steps = 300
    recorders, pairs = _thread_envs()
    recorders.install(as_c_function)
    sequential = [[], []]
    for i, (env, rec) in enumerate(pairs):
        _run(env, rec, steps, sequential[i])
    mujoco.set_mjcb_control(None)
    recorders, pairs = _thread_envs()
    recorders.install(as_c_function)
    threaded = [[], []]
    threads = [threading.Thread(target=_run, args=(env, rec, steps, threaded[i])) for i, (env, rec) in enumerate(pairs)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for i, (env, rec) in enumerate(pairs):
        assert len(threaded[i]) == steps
        np.testing.assert_array_equal(np.array(threaded[i]), np.array(sequential[i]))
        assert rec.calls == steps * env.unwrapped.frame_skip * 4
        assert rec.violations == 0 and np.array(threaded[i])[:, -1].sum() == 0
        assert (SubstepLoop.attach(env).compiled_steps == steps) == as_c_function


class _Blocking(SubstepHook):
    """Holds the first stage of a step until released (a Python stage hook)."""

    def __init__(self):
        self.entered, self.release = threading.Event(), threading.Event()

    def apply(self, model, data):
        if not self.entered.is_set():
            self.entered.set()
            self.release.wait(30)


def test_one_env_stepped_from_two_threads_at_once_raises():
    env = SafeJointsWrapper(gym.make("SafeJoints/SingleJoint-v0"))
    hook = _Blocking()
    SubstepLoop.attach(env).add(hook)
    env.reset(seed=0)
    first = threading.Thread(target=env.step, args=(np.ones(1, dtype=np.float32),))
    first.start()
    assert hook.entered.wait(30)
    try:
        with pytest.raises(ConcurrentStepError, match="env must be stepped from one thread at a time. Got: "):
            env.step(np.ones(1, dtype=np.float32))
        with pytest.raises(ConcurrentStepError, match="env must be stepped from one thread at a time"):
            env.unwrapped.do_simulation(np.zeros(1), 1)  # the loop itself refuses too
    finally:
        hook.release.set()
        first.join()
    env.step(np.ones(1, dtype=np.float32))  # and works again afterwards


@pytest.mark.parametrize("name", ["Reacher-v5 (RK4)", "SingleJoint-v0 (RK4) + disturbance"])
def test_steps_alternating_with_and_without_a_python_callback_match_the_python_path(name):
    """With a Python callback a step runs its stages from a refilled context; the next compiled step
    must not reuse that context's contents (arrays of the other path)."""
    make, kwargs, _ = ENVS[name]

    def rollout(compiled):
        env = SafeJointsWrapper(make(), **kwargs)
        SubstepLoop.attach(env).compiled = compiled
        env.reset(seed=5)
        env.action_space.seed(5)
        states = []
        for k in range(40):
            mujoco.set_mjcb_control((lambda m, d: None) if k % 2 else None)
            env.step(env.action_space.sample())
            states.append(np.concatenate([env.unwrapped.data.qpos, env.unwrapped.data.qvel, env.unwrapped.data.ctrl]))
            [np.ones(100) for _ in range(200)]  # reuse freed memory, as a dangling address would see
        mujoco.set_mjcb_control(None)
        assert SubstepLoop.attach(env).compiled_steps == (20 if compiled else 0)
        return np.array(states)

    np.testing.assert_array_equal(rollout(True), rollout(False))
