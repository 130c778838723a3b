"""calibrate_wbar: the measured disturbance, the recommendation, its admissibility and its errors.

The disturbances here are injected by this file's own substep hook (not envs.disturbances), and
violations are counted by the independent envs.SubstepViolationMonitor.
"""

from __future__ import annotations

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import envs
from safe_joints import (
    DisturbanceTooLargeError,
    JointLimits,
    ParameterError,
    SafeJointsWrapper,
    SubstepHook,
    SubstepLoop,
    WbarCalibration,
    calibrate_wbar,
    max_wbar,
)
from safe_joints.core.admissible import limits_admitting

ARM = "SafeJoints/ArmReach-v0"
ARM_DDQ = np.array([12.0, 2.0, 30.0, 30.0, 30.0, 30.0, 30.0])


class Push(SubstepHook):
    """Adds ``(M + h D) w`` with ``w ~ U[-w_true, w_true]`` per actuated dof, one draw per substep
    (held over the RK4 stages); ``h D`` is the damping Euler integrates implicitly."""

    def __init__(self, env, w_true, seed=123):
        self.loop = SubstepLoop.attach(env)
        m = self.loop.model
        self.dofs = m.jnt_dofadr[m.actuator_trnid[:, 0]]
        self.w_true, self.rng = np.asarray(w_true, dtype=float), np.random.default_rng(seed)
        self.w, self.added, self.force = np.zeros(m.nv), np.zeros(m.nv), np.zeros(m.nv)
        euler = int(m.opt.integrator) == int(mujoco.mjtIntegrator.mjINT_EULER)
        self.implicit = m.opt.timestep * m.dof_damping if euler else np.zeros(m.nv)
        self.time, self.drawn = np.inf, []
        self.loop.add(self)

    def begin_substep(self, model, data, substep):
        if data.time < self.time:  # a reset zeroed qfrc_applied
            self.added[:] = 0.0
        self.time = data.time
        self.w[self.dofs] = self.rng.uniform(-self.w_true, self.w_true)
        self.drawn.append(self.w[self.dofs].copy())

    def apply(self, model, data):
        data.qfrc_applied -= self.added
        mujoco.mj_mulM(model, data, self.force, self.w)
        self.added[:] = self.force + self.implicit * self.w
        data.qfrc_applied += self.added


@pytest.mark.parametrize(("env_id", "kwargs", "w_true", "steps"), [
    (ARM, {}, 0.2 * ARM_DDQ, 2000),                      # Euler
    ("Reacher-v5", {"dq_max": 5.0}, np.array([5.0, 3.0]), 2000),  # RK4
])
def test_recommended_wbar_brackets_an_injected_disturbance(env_id, kwargs, w_true, steps):
    env = gym.make(env_id)
    push = Push(env, w_true)
    cal = calibrate_wbar(env, steps=steps, seed=1, **kwargs)
    assert cal.integrator == ("Euler" if env_id == ARM else "RK4")
    assert cal.steps == steps and cal.substeps + cal.excluded == steps * env.unwrapped.frame_skip
    # the measurement is exact: never above what was injected, and a fine sample reaches close to it
    assert np.all(cal.max_abs_w <= w_true * (1 + 1e-8) + 1e-9)
    assert np.all(cal.max_abs_w >= 0.99 * w_true)
    assert np.all(cal.max_abs_w <= np.abs(np.array(push.drawn)).max(axis=0) * (1 + 1e-8) + 1e-9)
    assert np.all((cal.recommended_wbar >= w_true) & (cal.recommended_wbar <= 2 * w_true))
    assert np.allclose(cal.recommended_wbar, 1.25 * cal.max_abs_w)
    assert np.all(np.diff(cal.quantiles, axis=0) >= 0) and np.all(cal.quantiles[-1] <= cal.max_abs_w)
    assert cal.all_admissible and not cal.problems()
    assert not push.loop.hooks[1:]  # the calibration detached its wrapper and recorder
    SafeJointsWrapper(env, wbar=cal.recommended_wbar, **kwargs)  # the wrapper accepts it


def test_without_disturbance_nothing_is_measured():
    cal = calibrate_wbar(gym.make(ARM), steps=200)
    assert cal.max_abs_w.max() < 1e-9 and cal.excluded == 0 and cal.all_admissible
    assert np.allclose(cal.max_wbar, max_wbar(SafeJointsWrapper(gym.make(ARM)).bound_limits, 0.05))


def _violating_substeps(scale, wbar, policy, steps, seed=5):
    env = SafeJointsWrapper(envs.ModelMismatchWrapper(gym.make(ARM), mass_scale=scale, damping_scale=scale), wbar=wbar)
    monitor = envs.SubstepViolationMonitor(env, dq_max=env.joint_limits.dq_max)
    rng = np.random.default_rng(seed)
    monitor.reset(seed=seed)
    target = np.ones(7)
    for k in range(steps):
        if policy == "random":
            action = rng.uniform(-1, 1, 7)
        else:  # full acceleration toward a limit chosen at random, re-chosen every 25 steps
            if k % 25 == 0:
                target = rng.choice([-1.0, 1.0], 7)
            action = target
        _, _, terminated, truncated, _ = monitor.step(action.astype(np.float32))
        if terminated or truncated:
            monitor.reset()
    return monitor.summary()["violating_substeps"]


@pytest.mark.parametrize("scale", [0.8, 1.2])
def test_calibrated_wbar_absorbs_a_model_mismatch(scale):
    cal = calibrate_wbar(envs.ModelMismatchWrapper(gym.make(ARM), mass_scale=scale, damping_scale=scale),
                         steps=2000, seed=2)
    assert cal.all_admissible and np.all(cal.max_abs_w > 0.05)
    assert _violating_substeps(scale, 0.0, "adversarial", 1500) > 0
    for policy in ("random", "adversarial"):
        assert _violating_substeps(scale, cal.recommended_wbar, policy, 1500) == 0


def test_inadmissible_names_the_joint_and_fixes_that_work():
    env = gym.make(ARM)
    w_true = 0.2 * ARM_DDQ
    w_true[1] = 0.6  # s1: recommended 0.75 > max_wbar = ddq_max / 3 = 0.667
    Push(env, w_true)
    cal = calibrate_wbar(env, steps=600, seed=3)
    assert cal.admissible.tolist() == [True, False, True, True, True, True, True]
    (problem,) = cal.problems()
    assert problem.startswith("joint 's1': recommended wbar 0.7") and "exceeds max_wbar 0.6667" in problem
    assert "ddq_max in [2.2" in problem
    with pytest.raises(DisturbanceTooLargeError, match=r"the measured wbar must be at most max_wbar on every joint\. "
                                                       r"Got: joint 's1'"):
        cal.check()
    ddq = ARM_DDQ.copy()
    ddq[1] = cal.ddq_max_low[1]
    SafeJointsWrapper(gym.make(ARM), wbar=cal.recommended_wbar, ddq_max=ddq)  # admissible now
    ddq[1] = 0.999 * cal.ddq_max_low[1]
    with pytest.raises(DisturbanceTooLargeError, match="wbar must be at most"):
        SafeJointsWrapper(gym.make(ARM), wbar=cal.recommended_wbar, ddq_max=ddq)


def test_strict_raises():
    env = gym.make(ARM)
    Push(env, np.where(np.arange(7) == 1, 0.6, 0.0))
    with pytest.raises(DisturbanceTooLargeError, match="joint 's1'"):
        calibrate_wbar(env, steps=300, strict=True)


def test_fixes_match_max_wbar_on_random_limits():
    rng = np.random.default_rng(0)
    dt, checked = 0.05, 0
    for _ in range(300):
        ddq = rng.uniform(1, 40, 1)
        rng_ = rng.uniform(dt * dt * ddq * 1.01, 4.0)
        dq = rng.uniform(dt * ddq * 1.01, 6.0)
        lim = JointLimits(-rng_ / 2, rng_ / 2, dq, ddq)
        w = rng.uniform(0, 0.5) * ddq
        low, high, dq_need, q_need = limits_admitting(lim, lim, np.array([True]), dt, 0.0, np.zeros(1), w)
        if np.isfinite(low[0]):
            checked += 1
            for x in (low, high, 0.5 * (low + high)):
                assert max_wbar(JointLimits(lim.q_min, lim.q_max, dq, x), dt)[0] >= w[0] * (1 - 1e-9)
            for x in (low * (1 - 1e-6), high * (1 + 1e-6)):
                if x[0] < min(rng_[0] / dt**2, dq[0] / dt):  # beyond: no disturbance at all is admissible
                    assert max_wbar(JointLimits(lim.q_min, lim.q_max, dq, x), dt)[0] < w[0]
        if np.isfinite(dq_need[0]):
            assert max_wbar(JointLimits(lim.q_min, lim.q_max, np.maximum(dq_need, dq), ddq), dt)[0] >= w[0] * (1 - 1e-9)
        if np.isfinite(q_need[0]):
            half = np.maximum(q_need, rng_) / 2
            assert max_wbar(JointLimits(-half, half, dq, ddq), dt)[0] >= w[0] * (1 - 1e-9)
    assert checked > 50


def test_json_round_trip(tmp_path):
    env = gym.make(ARM)
    Push(env, 0.1 * ARM_DDQ)
    cal = calibrate_wbar(env, steps=100)
    path = cal.save(tmp_path / "calibration.json")
    back = WbarCalibration.from_json(path)
    assert back.joints == cal.joints and back.steps == 100 and back.quantile_levels == (0.5, 0.99, 0.999)
    for name in ("max_abs_w", "recommended_wbar", "max_wbar", "quantiles", "admissible", "dq_max_needed"):
        assert np.array_equal(getattr(back, name), getattr(cal, name), equal_nan=name != "admissible")
    assert WbarCalibration.from_json(cal.to_json()).to_dict() == cal.to_dict()
    assert "recommended" in cal.table() and "s1" in cal.table()


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"steps": 0}, r"steps must be a positive integer\. Got: 0"),
    ({"steps": 2.5}, r"steps must be a positive integer\. Got: 2.5"),
    ({"margin": 0.9}, r"margin must be a finite number >= 1\. Got: 0.9"),
    ({"margin": float("nan")}, r"margin must be a finite number >= 1\. Got: nan"),
    ({"policy": "random"}, r"policy must be a callable obs -> action or None\. Got: 'random'"),
    ({"seed": 1.5}, r"seed must be an integer or None\. Got: 1.5"),
    ({"method": "naive"}, r"method must be 'robust' \(the calibration probes the robust wrapper\)\. Got: 'naive'"),
    ({"quantiles": (0.5, 1.0)}, r"quantiles must be levels in \(0, 1\)\. Got: \(0.5, 1.0\)"),
])
def test_argument_errors(kwargs, match):
    with pytest.raises(ParameterError, match=match):
        calibrate_wbar(gym.make(ARM), **kwargs)


def test_bad_json_errors(tmp_path):
    with pytest.raises(ParameterError, match="calibration data must be JSON"):
        WbarCalibration.from_json("{not json")
    with pytest.raises(ParameterError, match="calibration file must be readable"):
        WbarCalibration.from_json(tmp_path / "missing.json")
    with pytest.raises(ParameterError, match=r"calibration data must be a dict written by WbarCalibration\.to_dict"):
        WbarCalibration.from_json('{"joints": ["a"]}')


def test_policy_is_used():
    seen = []

    def policy(obs):
        seen.append(obs)
        return np.zeros(7, dtype=np.float32)

    cal = calibrate_wbar(gym.make(ARM), steps=20, policy=policy)
    assert len(seen) == 20 and cal.steps == 20


def test_cli_writes_json_and_training_takes_it(tmp_path, capsys):
    from train import calibrate as cli
    from train.make import make_env, prepare
    from train.run import build_parser, config_from_args

    out = tmp_path / "cal" / "calibration.json"  # --out is a folder; the file inside has a fixed name
    assert cli.main(["--env", ARM, "--stress", "mismatch=0.2", "--steps", "150", "--out", str(out.parent)]) == 0
    printed = capsys.readouterr().out
    assert "recommended" in printed and "max_wbar" in printed and f"wrote {out}" in printed
    wbar = cli.wbar_from_calibration(out)
    assert cli.wbar_from_calibration(out.parent) == wbar  # the --out folder names the same file
    cal = WbarCalibration.from_json(out)
    assert list(wbar) == list(cal.joints) and cal.steps == 150 and cal.max_abs_w.min() > 0
    args = build_parser("ppo").parse_args(["--env", ARM, "--disturbance", "none", "--wbar-from", str(out.parent),
                                      "--out", str(tmp_path), "--n-envs", "1"])
    cfg = prepare(config_from_args(args))
    assert cfg.wbar == wbar and np.allclose(cfg.limits["wbar"], cal.recommended_wbar)
    env = make_env(cfg, sb3_monitor=False)
    safety = env
    while not isinstance(safety, SafeJointsWrapper):
        safety = safety.env
    assert np.allclose(safety.wbar, cal.recommended_wbar)
    env.close()


def test_cli_errors(tmp_path, capsys):
    from train import calibrate as cli

    with pytest.raises(ParameterError, match=r"--stress must be NAME=X .* or a YAML mapping\. Got: 'mismatch'"):
        cli.parse_stress("mismatch")
    with pytest.raises(ParameterError, match=r"--stress mismatch= must be a number\. Got: 'mismatch=big'"):
        cli.parse_stress("mismatch=big")
    assert cli.parse_stress("{type: action_delay, delay: 2}") == {"type": "action_delay", "delay": 2}
    assert cli.main(["--env", ARM, "--steps", "0", "--out", str(tmp_path / "x")]) == 2
    assert "steps must be a positive integer" in capsys.readouterr().err
    bad = tmp_path / "bad.json"
    env = gym.make(ARM)
    Push(env, np.where(np.arange(7) == 1, 0.6, 0.0))
    calibrate_wbar(env, steps=200).save(bad)
    with pytest.raises(ParameterError, match=r"--wbar-from must name an admissible calibration\. Got: .*joint 's1'"):
        cli.wbar_from_calibration(bad)


def test_wbar_setting_errors():
    from train.config import load_config
    from train.make import resolve_limits

    with pytest.raises(ParameterError, match=r"wbar must map joint names to finite wbar >= 0 \(rad/s², absolute; .*"
                                             r"Got: \{'s0': -1.0\}"):
        load_config(ARM, {"wbar": {"s0": -1.0}})
    with pytest.raises(ParameterError, match=r"wrapper_wbar was renamed: pass wbar \(the robust wrapper's "
                                             r"absolute per-joint bound, \{joint: rad/s\^2\}\)\. "
                                             r"Got: wrapper_wbar=\{'s0': 1.0\}"):
        load_config(ARM, {"wrapper_wbar": {"s0": 1.0}})
    cfg = load_config(ARM, {"wbar": {"s0": 1.0}})
    with pytest.raises(ParameterError, match=r"wbar must give every controlled joint .*Got: no value for "
                                             r"\['s1', 'e0', 'e1', 'w0', 'w1', 'w2'\]"):
        resolve_limits(cfg)
