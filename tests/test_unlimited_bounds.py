"""Joints without position limits (continuous joints, ``q_min = -inf``, ``q_max = +inf``) in the core.

The bounds of such a joint must be the velocity-only bounds, finite and free of ``inf - inf``, and
must keep ``|dq| <= dq_max`` at every substep of every step for any disturbance ``|w| <= wbar``
(brute force: many random states, commands in the bounds, piecewise-constant random disturbances).
"""

from __future__ import annotations

import numpy as np
import pytest
from helpers import esc

from safe_joints import JointLimits, LimitsError, acc_bounds, is_viable, max_wbar

DT = 0.05
SUBSTEPS = 10


def _mixed() -> JointLimits:
    """Joint 0 continuous, joint 1 limited (the two must not interfere)."""
    return JointLimits([-np.inf, -1.0], [np.inf, 1.0], [2.0, 1.5], [10.0, 8.0])


def test_unlimited_joint_is_accepted_and_reported():
    limits = _mixed()
    assert limits.limited.tolist() == [False, True]
    assert limits.q_range[0] == np.inf
    assert limits[[0]].limited.tolist() == [False]
    assert limits.shrink_positions(0.1).q_min[0] == -np.inf
    assert limits.contains([1e9, 0.0], [1.9, 1.0])


@pytest.mark.parametrize(("q_min", "q_max", "match"), [
    (-np.inf, 1.0, esc("q_min must be finite, or q_min = -inf with q_max = +inf (a joint without position limits). "
                       "Got: -inf at joint 0")),
    (0.0, np.inf, esc("q_max must be finite, or q_min = -inf with q_max = +inf (a joint without position limits). "
                      "Got: inf at joint 0")),
    (np.inf, np.inf, esc("q_min must be finite, or q_min = -inf with q_max = +inf")),
    (np.nan, np.inf, esc("q_min must be finite. Got: nan at joint 0")),
])
def test_one_sided_or_nan_position_limits_are_refused(q_min, q_max, match):
    with pytest.raises(LimitsError, match=match):
        JointLimits(q_min, q_max, 1.0, 10.0)


def test_max_wbar_of_an_unlimited_joint_is_set_by_velocity_and_one_third():
    limits = _mixed()
    w = max_wbar(limits, DT)
    assert np.all(np.isfinite(w))
    alpha_3 = (2.0 - DT * 10.0) / (DT * 10.0)
    assert w[0] == pytest.approx(10.0 * min(1.0 / 3.0, alpha_3))


@pytest.mark.parametrize("method", ["robust", "viability", "naive"])
def test_bounds_are_the_velocity_only_bounds(method):
    limits = _mixed()
    rng = np.random.default_rng(1)
    m = 5000
    q = np.column_stack([rng.uniform(-1e8, 1e8, m), rng.uniform(-1.0, 1.0, m)])
    dq = np.column_stack([rng.uniform(-3.0, 3.0, m), rng.uniform(-1.5, 1.5, m)])
    wbar = 0.9 * max_wbar(limits, DT) if method == "robust" else np.zeros(2)
    b = acc_bounds(q, dq, limits, DT, wbar, method)
    assert np.all(np.isfinite(b.lower)) and np.all(np.isfinite(b.upper)) and np.all(b.lower <= b.upper)
    dq_max, ddq_max, w = 2.0, 10.0, wbar[0]
    inside = np.abs(dq[:, 0]) <= dq_max
    upper = np.minimum((dq_max - dq[:, 0]) / DT - w, ddq_max)
    lower = np.maximum((-dq_max - dq[:, 0]) / DT + w, -ddq_max)
    np.testing.assert_allclose(b.upper[inside, 0], upper[inside], rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(b.lower[inside, 0], lower[inside], rtol=1e-12, atol=1e-9)
    # the bounds do not depend on the position of a continuous joint
    b_far = acc_bounds(np.column_stack([q[:, 0] + 12345.0, q[:, 1]]), dq, limits, DT, wbar, method)
    np.testing.assert_array_equal(b_far.lower[:, 0], b.lower[:, 0])
    if method != "naive":  # too fast: full braking toward the velocity limit (Algorithm 4)
        fast = dq[:, 0] > dq_max
        assert np.all(b.upper[fast, 0] == -ddq_max) and np.all(b.lower[fast, 0] == -ddq_max)


def _rollout(limits: JointLimits, wbar: np.ndarray, rng: np.random.Generator, steps: int, m: int):
    """``m`` joint pairs from random viable states under commands drawn in the bounds and disturbances
    drawn in ``[-wbar, wbar]`` per substep (exact integration of each substep): the largest ``|dq| - dq_max``
    of joint 0 over every substep, and the number of non-finite bounds seen."""
    h = DT / SUBSTEPS
    q = np.column_stack([rng.uniform(-50.0, 50.0, m), rng.uniform(-0.5, 0.5, m)])
    dq = np.column_stack([rng.uniform(-2.0, 2.0, m), np.zeros(m)])
    worst, bad = -np.inf, 0
    for _ in range(steps):
        b = acc_bounds(q, dq, limits, DT, wbar)
        bad += int(np.count_nonzero(~np.isfinite(b.lower)) + np.count_nonzero(~np.isfinite(b.upper)))
        pick = rng.integers(0, 3, size=q.shape)  # lower end, upper end, or inside
        a = np.where(pick == 0, b.lower, np.where(pick == 1, b.upper, rng.uniform(b.lower, b.upper)))
        for _ in range(SUBSTEPS):
            # the worst disturbances push the velocity outward; random ones mix the signs
            w = np.where(rng.random(q.shape) < 0.5, np.sign(dq + 1e-300) * wbar, rng.uniform(-wbar, wbar))
            q = q + h * dq + 0.5 * h * h * (a + w)
            dq = dq + h * (a + w)
            worst = max(worst, float(np.max(np.abs(dq[:, 0]) - limits.dq_max[0])))
    return worst, bad


@pytest.mark.parametrize("fraction", [0.0, 0.5, 1.0])
def test_velocity_stays_within_its_limit_at_every_substep(fraction):
    limits = _mixed()
    wbar = fraction * max_wbar(limits, DT)
    worst, bad = _rollout(limits, wbar, np.random.default_rng(7), steps=60, m=400)
    assert bad == 0
    assert worst <= 1e-9


def test_every_state_within_the_velocity_limit_is_viable():
    limits = _mixed()
    rng = np.random.default_rng(3)
    q = np.column_stack([rng.uniform(-1e6, 1e6, 1000), np.zeros(1000)])
    dq = np.column_stack([rng.uniform(-2.0, 2.0, 1000), np.zeros(1000)])
    assert is_viable(q, dq, limits, max_wbar(limits, DT)).all()
    assert not is_viable([[0.0, 0.0]], [[2.1, 0.0]], limits).any()
