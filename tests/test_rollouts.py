"""Closed-loop rollouts (envs.joint_sim): the robust bounds never let a joint violate its limits.

Reproduces the paper's single-joint tests (Figs. 3-6: always command the upper bound, worst-case
or random disturbance) and the Baxter PD test (Figs. 7-9), and checks every rollout twice: with the
simulator's analytic per-step extremes, and with an independent re-simulation of each step on 100
sub-steps.
"""

from __future__ import annotations

import numpy as np
import pytest
from bruteforce import BAXTER_ARM, BAXTER_DT, LIMIT_SETS, PAPER_DT, PAPER_JOINT

from envs.joint_sim import VIOLATION_TOL, rollout, step_extremes
from safe_joints import JointLimits, ParameterError, is_viable, max_wbar

STEPS = 10_000
PAPER = JointLimits(**PAPER_JOINT)
PAPER_WBAR = 0.33 * 10.0  # 0.33 ddq_max, as in the paper
BAXTER = JointLimits(**BAXTER_ARM)


def fine_resimulation(res, sub: int = 100):
    """Re-integrate every recorded step from its recorded start state on ``sub`` exact sub-steps.

    Returns ``(q_samples, dq_samples)`` of shape ``(steps, sub + 1, n)`` (the sub-step states,
    both ends included), computed by chaining ``sub`` sub-steps of length ``dt / sub`` rather than
    by the closed form over the whole step.
    """
    h = res.dt / sub
    g = res.a + res.w
    q = res.q[:-1].copy()
    dq = res.dq[:-1].copy()
    qs = [q.copy()]
    dqs = [dq.copy()]
    for _ in range(sub):
        q = q + h * dq + 0.5 * h * h * g
        dq = dq + h * g
        qs.append(q.copy())
        dqs.append(dq.copy())
    return np.stack(qs, axis=1), np.stack(dqs, axis=1)


def assert_no_violation(res, wbar_applied):
    """Zero violations by the simulator's own statistics and by the fine re-simulation, commands
    inside the bounds and the box, disturbances within ``wbar_applied``."""
    lim = res.limits
    assert res.pos_violation_steps == 0, f"max position overshoot {res.max_pos_overshoot}"
    assert res.vel_violation_steps == 0, f"max velocity overshoot {res.max_vel_overshoot}"
    qs, dqs = fine_resimulation(res)
    assert np.all(qs <= lim.q_max + VIOLATION_TOL), float((qs - lim.q_max).max())
    assert np.all(qs >= lim.q_min - VIOLATION_TOL), float((lim.q_min - qs).max())
    assert np.all(np.abs(dqs) <= lim.dq_max + VIOLATION_TOL)
    # the chained sub-steps land where the simulator says each step ends
    np.testing.assert_allclose(qs[:, -1], res.q[1:], rtol=0, atol=1e-9)
    np.testing.assert_allclose(dqs[:, -1], res.dq[1:], rtol=0, atol=1e-9)
    assert np.all(res.a >= res.lower) and np.all(res.a <= res.upper)
    # On the kernel boundary the library collapses a crossed interval (lower > upper by less than its
    # relative tolerance 1e-9 * ddq_max) to its midpoint, which may exceed the box by half of that;
    # the exact box is tested in test_bounds_bruteforce.
    assert np.all(np.abs(res.a) <= lim.ddq_max * (1 + 1e-9))
    assert np.all(np.abs(res.w) <= np.asarray(wbar_applied) + 1e-12)


@pytest.mark.parametrize(("disturbance", "command"), [
    ("max", "upper"), ("uniform", "upper"), ("adversarial", "upper"),
    ("max", "bang_bang"), ("uniform", "bang_bang"), ("adversarial", "bang_bang"),
])
def test_robust_single_joint_never_violates(disturbance, command):
    res = rollout(PAPER, PAPER_DT, STEPS, method="robust", wbar=PAPER_WBAR, disturbance=disturbance,
                  command=command, q0=0.0, dq0=0.0, seed=11)
    assert_no_violation(res, PAPER_WBAR)
    if command == "upper":
        # not vacuous: the joint is driven to within a few mm of q_max (paper Figs. 4 and 6)
        assert res.q.max() > PAPER.q_max[0] - 0.05


def test_robust_single_joint_uses_the_disturbance_it_is_told():
    """With ``disturbance="max"`` every step gets ``+w_size``; ``"adversarial"`` pushes along ``dq``."""
    res = rollout(PAPER, PAPER_DT, 200, method="robust", wbar=PAPER_WBAR, disturbance="max")
    np.testing.assert_array_equal(res.w, PAPER_WBAR)
    res = rollout(PAPER, PAPER_DT, 200, method="robust", wbar=PAPER_WBAR, disturbance="adversarial",
                  command="bang_bang", seed=2)
    expected = np.where(res.dq[:-1] < 0, -PAPER_WBAR, PAPER_WBAR)
    np.testing.assert_array_equal(res.w, expected)
    assert res.dq[0, 0] == 0 and res.w[0, 0] == PAPER_WBAR  # sign(0) -> +


@pytest.mark.parametrize("method", ["viability", "naive"])
def test_non_robust_methods_violate_under_worst_case_disturbance(method):
    """Paper Fig. 5 (and the naive method): with ``w = +wbar`` every step, bounds that ignore the
    disturbance let the joint cross ``q_max``; the fine re-simulation sees the same crossings."""
    res = rollout(PAPER, PAPER_DT, STEPS, method=method, wbar=PAPER_WBAR, disturbance="max",
                  command="upper", q0=0.0, dq0=0.0)
    assert res.pos_violation_steps > 0
    qs, _ = fine_resimulation(res)
    assert (qs > PAPER.q_max + VIOLATION_TOL).any(axis=(1, 2)).sum() > 0
    assert res.max_pos_overshoot > 1e-3


def test_violation_statistics_agree_with_fine_sampling():
    """The simulator's continuous-time overshoots bound the sampled ones from above, and exceed them by
    at most the sampling error of a parabola (``|a + w| h² / 8`` with ``h = dt / 100``)."""
    res = rollout(PAPER, PAPER_DT, 3000, method="naive", wbar=PAPER_WBAR, disturbance="uniform",
                  command="bang_bang", seed=5)
    qs, dqs = fine_resimulation(res)
    sampled_up = np.maximum(qs.max(axis=1) - PAPER.q_max, 0.0)
    sampled_lo = np.maximum(PAPER.q_min - qs.min(axis=1), 0.0)
    slack = np.abs(res.a + res.w) * (PAPER_DT / 100) ** 2 / 8 + 1e-12
    assert np.all(sampled_up <= res.pos_over_upper + 1e-12)
    assert np.all(res.pos_over_upper <= sampled_up + slack)
    assert np.all(sampled_lo <= res.pos_over_lower + 1e-12)
    assert np.all(res.pos_over_lower <= sampled_lo + slack)
    sampled_v = np.maximum(np.abs(dqs).max(axis=1) - PAPER.dq_max, 0.0)
    np.testing.assert_allclose(res.vel_over, sampled_v, atol=1e-9)
    assert res.pos_violation_steps > 0 and res.vel_violation_steps > 0  # the case is not vacuous


def test_step_extremes_include_the_vertex():
    """A joint thrown upward peaks inside the step: q = 0, dq = 1, acc = -10, dt = 0.2 peaks at t = 0.1
    with q = 0.05, while both ends are at or below 0."""
    hi, lo = step_extremes(np.array([0.0]), np.array([1.0]), np.array([-10.0]), 0.2)
    np.testing.assert_allclose(hi, [0.05], rtol=1e-12)
    np.testing.assert_allclose(lo, [0.0], atol=1e-12)


# ----------------------------------------------------------------------------------------------
# Baxter PD experiment (paper Sec. IV-B, Figs. 7-9)

KP = 1000.0
KD = 2.0 * np.sqrt(KP)


def _baxter_pd(method):
    q_des = 0.5 * (BAXTER.q_min + BAXTER.q_max)
    q_des[0] = BAXTER.q_max[0] + 0.5  # joint 0: 0.5 rad above its upper limit

    def pd(step, q, dq, lower, upper):
        return KP * (q_des - q) - KD * dq

    wbar = 0.33 * BAXTER.ddq_max
    steps = int(round(3.0 / BAXTER_DT))
    return rollout(BAXTER, BAXTER_DT, steps, method=method, wbar=wbar, disturbance="max", command=pd,
                   q0=0.5 * (BAXTER.q_min + BAXTER.q_max), dq0=0.0), wbar


def test_baxter_disturbance_is_admissible():
    assert np.all(0.33 * BAXTER.ddq_max <= max_wbar(BAXTER, BAXTER_DT))


def test_baxter_pd_robust_never_violates():
    res, wbar = _baxter_pd("robust")
    assert_no_violation(res, wbar)
    assert res.q[:, 0].max() > BAXTER.q_max[0] - 0.05  # joint 0 is pushed right up to its limit


def test_baxter_pd_naive_violates():
    res, _ = _baxter_pd("naive")
    assert res.pos_violation_steps_per_joint[0] > 0
    assert res.vel_violation_steps_per_joint[0] > 0
    qs, _ = fine_resimulation(res)
    assert qs[..., 0].max() > BAXTER.q_max[0] + 1e-3


def test_baxter_pd_viability_violates_less_than_naive():
    naive, _ = _baxter_pd("naive")
    viab, _ = _baxter_pd("viability")
    assert 0 < viab.max_pos_overshoot < naive.max_pos_overshoot


def test_robust_random_commands_on_baxter_never_violate():
    """Uniformly random commands inside the bounds, adversarial disturbance at 0.33 ddq_max."""
    wbar = 0.33 * BAXTER.ddq_max
    rng = np.random.default_rng(4)

    def random_command(step, q, dq, lower, upper):
        return rng.uniform(lower, upper)

    res = rollout(BAXTER, BAXTER_DT, 4000, method="robust", wbar=wbar, disturbance="adversarial",
                  command=random_command, seed=4)
    assert_no_violation(res, wbar)


# ----------------------------------------------------------------------------------------------
# wbar = max_wbar where the position range sets it (alpha_1 binds)


def test_robust_at_max_wbar_from_the_lower_kernel_boundary():
    """Start on the lower kernel boundary, 2**-30 rad above q_min of the 1e-3 rad joint, moving down
    (robustly viable); then ``w = +wbar`` every step with ``wbar = max_wbar``. The forced full
    acceleration plus the disturbance must not carry the joint past ``q_max``."""
    kwargs, dt = LIMIT_SETS["tiny_range"]
    limits = JointLimits(**kwargs)
    wbar = max_wbar(limits, dt)
    A = limits.ddq_max - wbar
    q0 = limits.q_min + 2.0**-30
    dq0 = -np.sqrt(2 * A * (q0 - limits.q_min)) * (1 - 1e-9)
    assert is_viable(q0, dq0, limits, wbar)
    res = rollout(limits, dt, 200, method="robust", wbar=wbar, disturbance="max", command="upper",
                  q0=q0, dq0=dq0)
    assert_no_violation(res, wbar)


@pytest.mark.parametrize("name", list(LIMIT_SETS))
def test_robust_at_max_wbar_with_random_extreme_disturbances(name):
    """On every reference limit set, ``wbar = max_wbar``; each step the disturbance is ``+wbar`` or
    ``-wbar`` at random and the command is uniform in the bounds or one of its ends: no violation."""
    kwargs, dt = LIMIT_SETS[name]
    limits = JointLimits(**kwargs)
    wbar = max_wbar(limits, dt)
    rng = np.random.default_rng(21)

    def extreme_w(step, q, dq, gen):
        return np.where(gen.uniform(size=q.shape) < 0.5, -wbar, wbar)

    def mixed_command(step, q, dq, lower, upper):
        u = rng.uniform(size=q.shape)
        return np.where(u < 0.3, lower, np.where(u > 0.7, upper, rng.uniform(lower, upper)))

    res = rollout(limits, dt, 3000, method="robust", wbar=wbar, disturbance=extreme_w, command=mixed_command,
                  seed=21)
    assert_no_violation(res, wbar)


# ----------------------------------------------------------------------------------------------
# Simulator API


def test_rollout_shapes_and_reproducibility():
    a = rollout(BAXTER, BAXTER_DT, 50, wbar=0.1 * BAXTER.ddq_max, disturbance="uniform", command="bang_bang",
                seed=9)
    b = rollout(BAXTER, BAXTER_DT, 50, wbar=0.1 * BAXTER.ddq_max, disturbance="uniform", command="bang_bang",
                seed=9)
    assert a.q.shape == a.dq.shape == (51, 7)
    for name in ("a", "w", "lower", "upper", "pos_over_upper", "pos_over_lower", "vel_over"):
        assert getattr(a, name).shape == (50, 7)
    np.testing.assert_array_equal(a.q, b.q)
    np.testing.assert_array_equal(a.w, b.w)
    np.testing.assert_array_equal(a.q[0], 0.5 * (BAXTER.q_min + BAXTER.q_max))
    assert a.steps == 50


def test_rollout_callables_and_w_size():
    """A disturbance callable's value is applied as is; a command callable is clipped to the bounds;
    ``w_size`` overrides the magnitude the bounds assume."""
    res = rollout(PAPER, PAPER_DT, 30, wbar=1.0, disturbance=lambda k, q, dq, rng: 0.5 * (-1) ** k,
                  command=lambda k, q, dq, lo, up: 1e6)
    np.testing.assert_array_equal(res.w[:, 0], 0.5 * (-1.0) ** np.arange(30))
    np.testing.assert_array_equal(res.a, res.upper)
    res = rollout(PAPER, PAPER_DT, 30, wbar=1.0, w_size=0.25, disturbance="max")
    np.testing.assert_array_equal(res.w, 0.25)


@pytest.mark.parametrize(("kwargs", "match"), [
    (dict(disturbance="gaussian"), "disturbance must be one of"),
    (dict(command="lower"), "command must be one of"),
    (dict(q0=[0.0, 1.0]), r"q0 must be a scalar or have shape \(1,\)"),
    (dict(w_size=-1.0), "w_size must be non-negative"),
])
def test_rollout_rejects_bad_options(kwargs, match):
    with pytest.raises(ParameterError, match=match):
        rollout(PAPER, PAPER_DT, 10, **kwargs)


@pytest.mark.parametrize("steps", [0, -3, 2.5, True])
def test_rollout_rejects_bad_steps(steps):
    with pytest.raises(ParameterError, match="steps must be a positive integer"):
        rollout(PAPER, PAPER_DT, steps)
