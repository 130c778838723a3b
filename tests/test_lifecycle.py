"""The wrapper's life cycle and the smaller input checks: copies and pickles, a model changed after
wrapping, use after ``close``, degenerate arguments and a disturbance larger than ``wbar``.

Safety claims are checked by :class:`Recorder`, a substep hook of this file that reads ``qpos``/``qvel``
after every physics substep of the env it is given and compares them with the model's ``jnt_range`` and
the ``dq_max`` of the test; it shares nothing with the wrapper's own counting.
"""

from __future__ import annotations

import copy
import re

import cloudpickle
import gymnasium as gym
import mujoco
import numpy as np
import pytest
from helpers import esc
from wrapped_envs import REACHER_DQ_MAX

from safe_joints import (
    DisturbanceBoundWarning,
    DisturbanceTooLargeError,
    JointLimits,
    LifecycleError,
    LimitsError,
    ModelChangedError,
    ParameterError,
    SafeJointsWrapper,
    SubstepHook,
    SubstepLoop,
    UnsupportedEnvError,
    acc_bounds,
)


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


def test_single_joint_name_is_one_joint(hinge_env):
    wrapped = SafeJointsWrapper(hinge_env(), dq_max=1.0, joints="hinge")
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


# ------------------------------ an independent recorder
class Recorder(SubstepHook):
    """Counts, after every substep, actuated joints outside ``jnt_range`` (limited ones) or ``|dq| > dq_max``,
    and keeps the velocities of the last env step's substeps (``dq``, ``(K, n)``)."""

    def __init__(self, env: gym.Env, dq_max: float, tol: float = 1e-9) -> None:
        u = env.unwrapped
        m = u.model
        joints = np.array([int(m.actuator_trnid[a, 0]) for a in range(m.nu)])
        self.qadr, self.dadr = m.jnt_qposadr[joints], m.jnt_dofadr[joints]
        self.lo = np.where(m.jnt_limited[joints] > 0, m.jnt_range[joints, 0], -np.inf)
        self.hi = np.where(m.jnt_limited[joints] > 0, m.jnt_range[joints, 1], np.inf)
        self.dq_max, self.tol = dq_max, tol
        self.violating_substeps, self.substeps, self.dq = 0, 0, []
        self.data = u.data
        SubstepLoop.attach(env).add(self)

    def begin_step(self) -> np.ndarray:
        self.dq = []
        return self.data.qvel[self.dadr].copy()

    def end_substep(self, model, data, substep):
        q, dq = data.qpos[self.qadr], data.qvel[self.dadr]
        out = (q < self.lo - self.tol) | (q > self.hi + self.tol) | (np.abs(dq) > self.dq_max + self.tol)
        self.violating_substeps += int(out.any())
        self.substeps += 1
        self.dq.append(dq.copy())


def rollout(env: gym.Env, recorder: Recorder, steps: int, seed: int) -> tuple[int, float]:
    """Random actions for ``steps`` steps; returns ``(sum of info["violations"], largest |realised - commanded|
    acceleration)`` where the realised one is the recorder's per-substep velocity change over h (rad/s²)."""
    env.reset(seed=seed)
    env.action_space.seed(seed)
    h = env.unwrapped.model.opt.timestep
    reported, worst = 0, 0.0
    for _ in range(steps):
        dq0 = recorder.begin_step()
        _, _, terminated, truncated, info = env.step(env.action_space.sample())
        reported += info["violations"]
        if not info["saturated"]:
            dq = np.vstack([dq0, *recorder.dq])
            applied = info["acceleration"] + info.get("disturbance", 0.0)  # the test's own disturbance adds up
            worst = max(worst, float(np.abs(np.diff(dq, axis=0) / h - applied).max()))
        if terminated or truncated:
            env.reset()
    return reported, worst


# ------------------------------ copies and pickles
COPIES = {"deepcopy": copy.deepcopy, "cloudpickle": lambda env: cloudpickle.loads(cloudpickle.dumps(env))}


@pytest.mark.parametrize("action", ["acceleration", "native"])
@pytest.mark.parametrize("how", sorted(COPIES))
def test_a_copy_is_protected(how, action):
    """A copy (and a pickle round trip) of a wrapped Reacher-v5 keeps 0 violations and realises its actions;
    so does the original afterwards."""
    env = SafeJointsWrapper(gym.make("Reacher-v5"), dq_max=REACHER_DQ_MAX, action=action)
    env.reset(seed=0)
    env.step(env.action_space.sample())
    twin = COPIES[how](env)
    for wrapped in (twin, env):
        recorder = Recorder(wrapped, REACHER_DQ_MAX)
        reported, worst = rollout(wrapped, recorder, 300, seed=1)
        assert recorder.substeps == 300 * wrapped.unwrapped.frame_skip
        assert (recorder.violating_substeps, reported) == (0, 0)
        assert worst < 1e-6


@pytest.mark.parametrize("how", sorted(COPIES))
def test_a_copy_of_a_stack_keeps_its_disturbance_and_monitor(how, hinge_env):
    """Monitor, disturbance and wrapper on one env (a Gymnasium env, and an env that is copied by value):
    the copy's disturbance is applied, its monitor counts every substep, and no joint leaves its limits."""
    from envs import DisturbanceWrapper, SubstepViolationMonitor

    for inner, dq_max in ((gym.make("Reacher-v5"), REACHER_DQ_MAX), (hinge_env(), 1.0)):
        monitored = SubstepViolationMonitor(inner, dq_max=dq_max)
        env = SafeJointsWrapper(DisturbanceWrapper(monitored, {"type": "uniform", "wbar": 0.5}), dq_max=dq_max,
                                wbar=0.5)
        twin = COPIES[how](env)
        assert len(SubstepLoop.attach(twin).hooks) == 3
        recorder = Recorder(twin, dq_max)
        reported, worst = rollout(twin, recorder, 200, seed=2)
        monitor = twin.env.env
        assert isinstance(monitor, SubstepViolationMonitor)
        assert monitor.total_substeps == recorder.substeps == 200 * twin.unwrapped.frame_skip
        assert (recorder.violating_substeps, monitor.total_violations, reported) == (0, 0, 0)
        assert worst < 1e-6
        twin.reset(seed=3)
        _, _, _, _, info = twin.step(twin.action_space.sample())
        assert np.abs(info["disturbance"]).max() > 0


# ------------------------------ a disturbance larger than wbar
@pytest.mark.parametrize("order", ["disturbance_inside", "disturbance_outside"])
def test_a_disturbance_beyond_wbar_warns(order):
    from envs import DisturbanceWrapper

    spec = {"type": "uniform", "wbar": [2.0, 0.5]}
    message = esc("the disturbance attached to the same env must be at most wbar for the guarantee to hold. Got: "
                  "joint 'joint0': 2 > 1 rad/s²") + "$"
    with pytest.warns(DisturbanceBoundWarning, match=message):
        if order == "disturbance_inside":
            env = SafeJointsWrapper(DisturbanceWrapper(gym.make("Reacher-v5"), spec), dq_max=REACHER_DQ_MAX, wbar=1.0)
        else:
            env = DisturbanceWrapper(SafeJointsWrapper(gym.make("Reacher-v5"), dq_max=REACHER_DQ_MAX, wbar=1.0), spec)
        env.reset(seed=0)


def test_a_disturbance_within_wbar_does_not_warn():
    import warnings

    from envs import DisturbanceWrapper

    with warnings.catch_warnings():
        warnings.simplefilter("error", DisturbanceBoundWarning)
        env = SafeJointsWrapper(DisturbanceWrapper(gym.make("Reacher-v5"), {"type": "uniform", "wbar": 1.0}),
                                dq_max=REACHER_DQ_MAX, wbar=1.0)
        env.reset(seed=0)
        env.step(env.action_space.sample())


# ------------------------------ a model changed after wrapping
def _wrapped_reacher(**kwargs) -> SafeJointsWrapper:
    return SafeJointsWrapper(gym.make("Reacher-v5"), dq_max=REACHER_DQ_MAX, **kwargs)


def _scale_timestep(env, factor):
    env.unwrapped.model.opt.timestep *= factor


def _set_frame_skip(env, value):
    env.unwrapped.frame_skip = value


def _scale_gear(env, factor):
    env.unwrapped.model.actuator_gear[:, 0] *= factor


def _scale_damping(env, factor):
    env.unwrapped.model.dof_damping[:] = factor * np.maximum(env.unwrapped.model.dof_damping, 0.1)


def _replace_model_and_data(env, _):
    u = env.unwrapped
    u.model = mujoco.MjModel.from_xml_path(u.fullpath)
    u.data = mujoco.MjData(u.model)


def _replace_data(env, _):
    u = env.unwrapped
    u.data = mujoco.MjData(u.model)


CHANGES = {
    "timestep": (_scale_timestep, 4.0, "opt.timestep"),
    "frame_skip": (_set_frame_skip, 5, "frame_skip"),
    "gear": (_scale_gear, 0.5, "actuator_gear"),
    "damping": (_scale_damping, 20.0, "dof_damping"),
    "model_and_data": (_replace_model_and_data, None, "env.unwrapped.model"),
    "data": (_replace_data, None, "env.unwrapped.data"),
}


@pytest.mark.parametrize("action", ["acceleration", "native"])
@pytest.mark.parametrize("change", sorted(CHANGES))
def test_a_model_changed_before_reset_is_read_at_reset(change, action, hinge_env):
    """Domain randomisation: the model changed between episodes; after reset the wrapper uses the new
    timestep, frame_skip, gear, damping or model/data objects: 0 violations, accelerations realised.

    Reacher-v5 (RK4), except for the damping: under RK4 it is a passive force read at every stage, under
    Euler (the one-hinge env) the integrator treats it implicitly and the controller compensates it."""
    if change == "damping":
        env, dq_max = SafeJointsWrapper(hinge_env(attrs='range="-1 1" damping="0.05"'), dq_max=1.0,
                                        action=action), 1.0
    else:
        env, dq_max = _wrapped_reacher(action=action), REACHER_DQ_MAX
    env.reset(seed=0)
    env.step(env.action_space.sample())
    apply, value, _ = CHANGES[change]
    apply(env, value)
    recorder = Recorder(env, dq_max)
    reported, worst = rollout(env, recorder, 300, seed=1)
    u = env.unwrapped
    assert env.dt == pytest.approx(u.model.opt.timestep * u.frame_skip)
    assert recorder.substeps == 300 * u.frame_skip
    assert (recorder.violating_substeps, reported) == (0, 0)
    assert worst < 1e-6


def _disable_actuator_group(env, group):
    env.unwrapped.model.opt.disableactuator |= 1 << group


def _narrow_ctrlrange(env, factor):
    env.unwrapped.model.actuator_ctrlrange[:] *= factor


def _set_density(env, value):
    env.unwrapped.model.opt.density = value


def _set_delay(env, value):
    env.unwrapped.model.actuator_delay[:] = value


MID_EPISODE = {**CHANGES, "disableactuator": (_disable_actuator_group, 3, "opt.disableactuator"),
               "ctrlrange": (_narrow_ctrlrange, 0.5, "actuator_ctrlrange"),
               "density": (_set_density, 1.2, "opt.density"), "delay": (_set_delay, 0.01, "actuator_delay")}


@pytest.mark.parametrize("change", sorted(MID_EPISODE))
def test_a_model_changed_mid_episode_raises(change):
    """Scalars, objects and every array the wrapper was built from are compared at every step."""
    env = _wrapped_reacher()
    env.reset(seed=0)
    env.step(env.action_space.sample())
    apply, value, what = MID_EPISODE[change]
    apply(env, value)
    with pytest.raises(ModelChangedError, match=r"the env's model must not change during an episode \(call reset"
                                                 rf"\(\) to re-read it\)\. Got: {re.escape(what)}"):
        env.step(env.action_space.sample())
    if change == "delay":  # re-read at reset: a control delay cannot be inverted, so the rebuild refuses it
        with pytest.raises(UnsupportedEnvError, match="must have no control delay. Got: delay 0.01"):
            env.reset(seed=1)
        return
    env.reset(seed=1)
    env.step(env.action_space.sample())  # fine again after reset


def test_the_mid_episode_watch_sees_one_changed_byte_of_every_field():
    """The compiled byte comparison: flipping any one byte of any watched field is seen, and restoring it is not."""
    from safe_joints.engine.model_watch import BUILD_FIELDS, ModelWatch

    env = _wrapped_reacher()
    env.reset(seed=0)
    watch = ModelWatch(env.unwrapped)
    assert watch.change() is None
    m = env.unwrapped.model
    for name in BUILD_FIELDS:
        raw = np.asarray(getattr(m, name)).view(np.uint8).reshape(-1)
        for at in {0, raw.size - 1} if raw.size else ():
            raw[at] ^= 0x10
            assert watch.change() == f"{name} changed", name
            raw[at] ^= 0x10
            assert watch.change() is None, name


def test_masses_randomised_at_reset_need_no_rebuild():
    """Masses are read by the inverse dynamics at every substep: the accelerations stay realised."""
    env = _wrapped_reacher()
    env.reset(seed=0)
    env.unwrapped.model.body_mass[1:] *= 1.5
    recorder = Recorder(env, REACHER_DQ_MAX)
    reported, worst = rollout(env, recorder, 200, seed=1)
    assert (recorder.violating_substeps, reported) == (0, 0)
    assert worst < 1e-6


# ------------------------------ use after close
def test_step_and_reset_after_close_raise():
    env = _wrapped_reacher()
    env.reset(seed=0)
    env.close()
    with pytest.raises(LifecycleError, match=esc("step() must not be called after close() (its substep hook is "
                                                 "detached: wrap the env again). Got: a closed SafeJointsWrapper")):
        env.step(env.action_space.sample())
    with pytest.raises(LifecycleError, match=esc("reset() must not be called after close()")):
        env.reset()
    env.close()  # closing twice is harmless


def test_a_copy_of_a_closed_wrapper_is_closed():
    env = _wrapped_reacher()
    env.close()
    with pytest.raises(LifecycleError, match=esc("step() must not be called after close()")):
        copy.deepcopy(env).step(env.action_space.sample())


@pytest.mark.parametrize("kind", ["monitor", "disturbance"])
def test_monitor_and_disturbance_after_close_raise(kind):
    from envs import DisturbanceWrapper, SubstepViolationMonitor

    if kind == "monitor":
        env, name = SubstepViolationMonitor(gym.make("Reacher-v5"), dq_max=REACHER_DQ_MAX), "SubstepViolationMonitor"
    else:
        env, name = DisturbanceWrapper(gym.make("Reacher-v5"), {"type": "uniform", "wbar": 1.0}), "DisturbanceWrapper"
    env.reset(seed=0)
    env.close()
    with pytest.raises(LifecycleError, match=esc(f"step() must not be called after close() (its substep hook is "
                                                 f"detached: wrap the env again). Got: a closed {name}")):
        env.step(env.action_space.sample())
    with pytest.raises(LifecycleError, match=esc("reset() must not be called after close()")):
        env.reset()
