"""``JointLimits`` (validation, immutability, helpers) and ``max_wbar`` (paper eqs. 20-24)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from bruteforce import BAXTER_ARM, LIMIT_SETS
from helpers import esc

from safe_joints import JointLimits, LimitsError, SafeJointsError, max_wbar

PAPER = JointLimits(-2.0, 2.0, 5.0, 10.0)
BAXTER = JointLimits(**BAXTER_ARM)


# ----------------------------------------------------------------------------------------------
# Validation


INVALID = [
    ("q_min_equals_q_max", dict(q_min=1.0, q_max=1.0), esc("q_min must be below q_max. Got: q_min = 1.0, q_max = 1.0 "
                                                            "at joint 0")),
    ("q_min_above_q_max", dict(q_min=[0.0, 2.0], q_max=[1.0, 1.0]),
     esc("q_min must be below q_max. Got: q_min = 2.0, q_max = 1.0 at joint 1")),
    ("dq_max_zero", dict(dq_max=0.0), esc("dq_max must be positive. Got: 0.0 at joint 0")),
    ("dq_max_negative", dict(dq_max=[1.0, 1.0, 1.0, -1.0], q_min=[0.0] * 4, q_max=[1.0] * 4),
     esc("dq_max must be positive. Got: -1.0 at joint 3")),
    ("ddq_max_zero", dict(ddq_max=0.0), esc("ddq_max must be positive. Got: 0.0 at joint 0")),
    ("ddq_max_negative", dict(ddq_max=-10.0), esc("ddq_max must be positive. Got: -10.0 at joint 0")),
    ("q_min_nan", dict(q_min=np.nan), esc("q_min must be finite. Got: nan at joint 0")),
    ("q_max_inf", dict(q_max=[1.0, np.inf], q_min=[0.0, 0.0]),
     esc("q_max must be finite, or q_min = -inf with q_max = +inf (a joint without position limits). "
         "Got: inf at joint 1")),
    ("q_min_minus_inf", dict(q_min=-np.inf), esc("q_min must be finite, or q_min = -inf with q_max = +inf (a joint "
                                                 "without position limits). Got: -inf at joint 0")),
    ("dq_max_nan", dict(dq_max=np.nan), esc("dq_max must be finite. Got: nan at joint 0")),
    ("ddq_max_inf", dict(ddq_max=np.inf), esc("ddq_max must be finite. Got: inf at joint 0")),
    ("mismatched_lengths", dict(q_min=[0.0, 0.0], q_max=[1.0, 1.0, 1.0]),
     esc("q_min, q_max, dq_max and ddq_max must have one length n. Got: lengths {'q_min': 2, 'q_max': 3}")),
    ("two_d", dict(q_min=np.zeros((2, 2))), esc("q_min must be a scalar or a 1-D array. Got: shape (2, 2)")),
    ("two_d_ddq_max", dict(ddq_max=[[10.0]]), esc("ddq_max must be a scalar or a 1-D array. Got: shape (1, 1)")),
    ("not_a_number", dict(dq_max="fast"), esc("dq_max must be a number or a 1-D array of numbers. Got: 'fast'")),
    ("empty", dict(q_min=[], q_max=[], dq_max=[], ddq_max=[]),
     esc("limits must describe at least one joint. Got: n = 0")),
]


def _make(**changes):
    kwargs = dict(q_min=-1.0, q_max=1.0, dq_max=1.0, ddq_max=10.0)
    kwargs.update(changes)
    return JointLimits(**kwargs)


@pytest.mark.parametrize(("changes", "match"), [c[1:] for c in INVALID], ids=[c[0] for c in INVALID])
def test_invalid_limits_raise(changes, match):
    with pytest.raises(LimitsError, match=match) as info:
        _make(**changes)
    assert isinstance(info.value, SafeJointsError) and isinstance(info.value, ValueError)


def test_finiteness_is_checked_before_ordering_and_sign():
    """A NaN limit is reported as not finite, not as a misleading ordering/sign error."""
    with pytest.raises(LimitsError, match="q_max must be finite"):
        _make(q_max=np.nan)
    with pytest.raises(LimitsError, match="ddq_max must be finite"):
        _make(ddq_max=np.nan)


# ----------------------------------------------------------------------------------------------
# Construction, immutability


def test_scalars_broadcast_against_arrays():
    lim = JointLimits(-1.0, [1.0, 2.0, 3.0], 2.0, [10, 20, 30])
    assert lim.n == len(lim) == 3
    for f in ("q_min", "q_max", "dq_max", "ddq_max"):
        arr = getattr(lim, f)
        assert arr.shape == (3,) and arr.dtype == np.float64
    np.testing.assert_array_equal(lim.q_min, [-1.0, -1.0, -1.0])
    np.testing.assert_array_equal(lim.q_range, [2.0, 3.0, 4.0])
    assert JointLimits(-2, 2, 5, 10).n == 1


def test_fields_cannot_be_reassigned():
    with pytest.raises(dataclasses.FrozenInstanceError):
        PAPER.q_max = np.array([3.0])


@pytest.mark.parametrize("field", ["q_min", "q_max", "dq_max", "ddq_max"])
def test_arrays_are_read_only(field):
    with pytest.raises(ValueError, match="read-only"):
        getattr(BAXTER, field)[0] = 0.0


def test_input_arrays_are_copied():
    q_max = np.array([1.0, 2.0])
    lim = JointLimits(0.0, q_max, 1.0, 1.0)
    q_max[0] = 100.0
    assert lim.q_max[0] == 1.0
    assert q_max.flags.writeable  # the caller's array is left alone


def test_equality_and_hash():
    a = JointLimits(**BAXTER_ARM)
    assert a == BAXTER and hash(a) == hash(BAXTER)
    assert a != BAXTER.replace(dq_max=3.0)
    assert {a: 1}[BAXTER] == 1


def test_contains():
    inside = BAXTER.contains(0.5 * (BAXTER.q_min + BAXTER.q_max), np.zeros(7))
    assert inside.shape == () and bool(inside)
    q = np.tile(0.5 * (BAXTER.q_min + BAXTER.q_max), (3, 1))
    dq = np.zeros((3, 7))
    q[1, 2] = BAXTER.q_max[2] + 1e-6
    dq[2, 6] = -BAXTER.dq_max[6] * 1.001
    np.testing.assert_array_equal(BAXTER.contains(q, dq), [True, False, False])
    assert BAXTER.contains(q[1], dq[1], atol=1e-5)


# ----------------------------------------------------------------------------------------------
# Indexing, replace, shrink_positions


@pytest.mark.parametrize(("index", "expected"), [
    (2, [2]), (-1, [6]), (slice(1, 4), [1, 2, 3]), ([0, 6], [0, 6]),
    (np.array([True, False, True, False, False, False, True]), [0, 2, 6]),
])
def test_indexing_selects_joints(index, expected):
    sub = BAXTER[index]
    assert isinstance(sub, JointLimits) and sub.n == len(expected)
    for f in ("q_min", "q_max", "dq_max", "ddq_max"):
        np.testing.assert_array_equal(getattr(sub, f), getattr(BAXTER, f)[expected])


def test_indexing_to_no_joint_is_rejected():
    with pytest.raises(LimitsError, match=esc("limits must describe at least one joint")):
        BAXTER[3:3]


def test_replace():
    new = PAPER.replace(dq_max=7.0, q_min=-3.0)
    np.testing.assert_array_equal(new.dq_max, [7.0])
    np.testing.assert_array_equal(new.q_min, [-3.0])
    np.testing.assert_array_equal(new.q_max, PAPER.q_max)
    np.testing.assert_array_equal(PAPER.dq_max, [5.0])  # the original is unchanged


@pytest.mark.parametrize(("changes", "match"), [
    (dict(dq_max=-1.0), esc("dq_max must be positive. Got: -1.0 at joint 0")),
    (dict(q_min=5.0), esc("q_min must be below q_max. Got: q_min = 5.0, q_max = 2.0 at joint 0")),
    (dict(q_max=[1.0, 2.0]), esc("must have one length n")),
    (dict(velocity=1.0), esc("replace() fields must be among ('q_min', 'q_max', 'dq_max', 'ddq_max'). "
                             "Got: ['velocity']")),
])
def test_replace_validates(changes, match):
    with pytest.raises(LimitsError, match=match):
        PAPER.replace(**changes)


def test_shrink_positions():
    new = BAXTER.shrink_positions(0.1)
    np.testing.assert_allclose(new.q_min, BAXTER.q_min + 0.1)
    np.testing.assert_allclose(new.q_max, BAXTER.q_max - 0.1)
    np.testing.assert_array_equal(new.dq_max, BAXTER.dq_max)
    per_joint = BAXTER.shrink_positions(np.arange(7) * 0.01)
    np.testing.assert_allclose(per_joint.q_range, BAXTER.q_range - 2 * np.arange(7) * 0.01)


@pytest.mark.parametrize(("margin", "match"), [
    (-0.1, esc("margin must be finite and non-negative. Got:")),
    (np.nan, esc("margin must be finite and non-negative. Got:")),
    (2.0, esc("margin must be smaller than half the position range. Got: margin 2.0 for range 4.0 at joint 0")),
    (2.5, esc("margin must be smaller than half the position range")),
])
def test_shrink_positions_validates(margin, match):
    with pytest.raises(LimitsError, match=match):
        PAPER.shrink_positions(margin)


@pytest.mark.parametrize("margin", [[0.1, 0.1, 0.1], "wide"])
def test_shrink_positions_rejects_malformed_margins_with_a_typed_error(margin):
    """A margin of the wrong shape or type is bad input too: it must raise a ``LimitsError`` (a
    ``SafeJointsError``), like every other invalid argument."""
    with pytest.raises(LimitsError, match="margin must"):
        BAXTER.shrink_positions(margin)


# ----------------------------------------------------------------------------------------------
# max_wbar


def _bisect_largest(ok, lo, hi, iters=200):
    """Largest ``x`` in ``[lo, hi]`` with ``ok(x)``, assuming ``ok`` is true at ``lo`` and monotone."""
    for _ in range(iters):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if ok(mid) else (lo, mid)
    return lo


def test_max_wbar_of_the_paper_single_joint():
    """Paper joint (q in [-2, 2], dq_max 5, ddq_max 10, dt 0.1): alpha_1 solves eq. (20) as printed,
    ``q_r >= dt² (ddq_max + 2w + w² / (ddq_max - w))`` -> 0.974 (the figure quoted in the notes); the
    simulated worst case (:func:`_worst_first_step_is_recoverable`) gives the smaller 39/41 = 0.951;
    alpha_3 = (dq_max - dt ddq_max) / (dt ddq_max) = 4.0. Either way alpha = 1/3 and
    max_wbar = ddq_max / 3."""
    dt, acc, q_r = 0.1, 10.0, 4.0
    w1 = _bisect_largest(lambda w: q_r >= dt**2 * (acc + 2 * w + w * w / (acc - w)), 0.0, acc * (1 - 1e-12))
    alpha_1_printed = w1 / acc
    w_sim = _bisect_largest(lambda w: _worst_first_step_is_recoverable(PAPER, dt, w), 0.0, acc * (1 - 1e-9), 100)
    alpha_3 = (5.0 - dt * acc) / (dt * acc)
    assert alpha_1_printed == pytest.approx(0.974, abs=5e-4)
    assert w_sim / acc == pytest.approx(39 / 41, rel=1e-6)
    assert alpha_3 == pytest.approx(4.0)
    np.testing.assert_allclose(max_wbar(PAPER, dt), min(w_sim / acc, 1 / 3, alpha_3) * acc, rtol=1e-12)
    np.testing.assert_allclose(max_wbar(PAPER, dt), [10.0 / 3.0], rtol=1e-12)


def test_max_wbar_returns_a_fresh_array():
    w = max_wbar(BAXTER, 0.05)
    w[:] = 99.0
    np.testing.assert_allclose(max_wbar(BAXTER, 0.05), BAXTER.ddq_max / 3, rtol=1e-12)


def test_max_wbar_when_the_velocity_limit_binds():
    """From ``(q_max, 0)`` full braking with ``w = -wbar`` reaches ``-dt (ddq_max + wbar)`` after one
    step, which must stay within ``dq_max``: ``wbar <= dq_max / dt - ddq_max`` = 12 - 10 = 2."""
    kwargs, dt = LIMIT_SETS["slow_joint"]
    np.testing.assert_allclose(max_wbar(JointLimits(**kwargs), dt), [2.0], rtol=1e-12)


def test_max_wbar_of_baxter_is_a_third_of_ddq_max():
    np.testing.assert_allclose(max_wbar(BAXTER, 0.05), BAXTER.ddq_max / 3, rtol=1e-12)


def test_max_wbar_is_zero_at_the_dt_threshold_and_grows_with_range():
    """At ``q_max - q_min = dt² ddq_max`` no disturbance is admissible; a longer range admits more,
    up to the cap ``ddq_max / 3``."""
    dt = 0.1
    ranges = (0.1 * (1 + 1e-9), 0.105, 0.11, 0.12, 1.0)
    w = [float(max_wbar(JointLimits(0.0, r, 5.0, 10.0), dt)[0]) for r in ranges]
    assert w[0] == pytest.approx(0.0, abs=1e-6)
    assert all(a < b for a, b in zip(w[:3], w[1:4], strict=True))
    assert w[-1] == pytest.approx(10.0 / 3.0, rel=1e-12)


def _worst_first_step_is_recoverable(limits: JointLimits, dt: float, w: float) -> bool:
    """The binding case of the paper's Sec. III-B, simulated: the joint sits on the upper kernel boundary
    an instant before ``(q_max, 0)``, so the only safe command is full braking ``-ddq_max``; the
    disturbance ``-w`` adds to it for the whole step. The state reached must be robustly viable on the
    lower side: within ``dq_max``, and full acceleration ``+ddq_max`` against the worst disturbance
    ``-w`` (applied ``ddq_max - w``), held step after step, must stop the joint before ``q_min``."""
    acc = float(limits.ddq_max[0])
    g = -(acc + w)
    q = float(limits.q_max[0]) + 0.5 * dt * dt * g
    dq = dt * g
    if abs(dq) > limits.dq_max[0]:
        return False
    brake = acc - w
    lowest = q
    while dq < 0:
        t_v = min(-dq / brake, dt)
        lowest = min(lowest, q + t_v * dq + 0.5 * t_v * t_v * brake)
        q, dq = q + dt * dq + 0.5 * dt * dt * brake, dq + dt * brake
    return lowest >= limits.q_min[0]


POSITION_LIMITED = {
    "tiny_range": LIMIT_SETS["tiny_range"],
    "short_joint": (dict(q_min=0.0, q_max=1.0, dq_max=5.0, ddq_max=10.0), 0.25),
    "short_joint_2": (dict(q_min=-0.15, q_max=0.15, dq_max=3.0, ddq_max=10.0), 0.15),
    "paper": (dict(q_min=-2.0, q_max=2.0, dq_max=5.0, ddq_max=10.0), 0.1),
}


@pytest.mark.parametrize("name", list(POSITION_LIMITED))
def test_max_wbar_keeps_the_worst_case_first_step_recoverable(name):
    """``max_wbar`` must not exceed the largest disturbance for which the binding case of the
    discrete-time analysis (see :func:`_worst_first_step_is_recoverable`) stays recoverable, and
    (capped by 1/3 and alpha_3 as in eq. 24) it should equal it. The bisection uses only simulation."""
    kwargs, dt = POSITION_LIMITED[name]
    limits = JointLimits(**kwargs)
    acc = float(limits.ddq_max[0])
    w_true = _bisect_largest(lambda w: _worst_first_step_is_recoverable(limits, dt, w), 0.0, acc * (1 - 1e-9), 100)
    expected = min(w_true, acc / 3)
    got = float(max_wbar(limits, dt)[0])
    assert got <= expected * (1 + 1e-9), (
        f"max_wbar = {got:.6g} (alpha {got / acc:.6f}) exceeds the largest recoverable disturbance "
        f"{w_true:.6g} (alpha {w_true / acc:.6f})")
    assert got == pytest.approx(expected, rel=1e-6)
