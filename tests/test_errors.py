"""Bad input to the numeric functions raises the documented typed errors with the documented messages.

Messages follow ``"<name> must <expectation>. Got: <value>"``; every error is a
:class:`safe_joints.SafeJointsError` and therefore a ``ValueError``.
"""

from __future__ import annotations

import numpy as np
import pytest
from helpers import esc

from safe_joints import (
    DisturbanceTooLargeError,
    JointLimits,
    LimitsError,
    ParameterError,
    SafeJointsError,
    StateError,
    acc_bounds,
    acc_bounds_with_active,
    check_dt,
    is_viable,
    max_wbar,
)

ONE = JointLimits(-2.0, 2.0, 5.0, 10.0)  # paper single joint; max_wbar(ONE, 0.1) = 10/3
TWO = JointLimits([-1.0, -1.0], [1.0, 1.0], [5.0, 5.0], [10.0, 10.0])
DT = 0.1
Z1 = [0.0]


# (id, call, error type, regex on the message)
BOUNDS_CASES = [
    ("q_nan", lambda f: f([np.nan], Z1, ONE, DT), StateError, esc("q must be finite. Got: nan at index (0,)")),
    ("dq_inf", lambda f: f(Z1, [np.inf], ONE, DT), StateError, esc("dq must be finite. Got: inf at index (0,)")),
    ("dq_minus_inf", lambda f: f(Z1, [-np.inf], ONE, DT), StateError,
     esc("dq must be finite. Got: -inf at index (0,)")),
    ("q_nan_in_batch", lambda f: f([[0.0], [np.nan]], Z1, ONE, DT), StateError,
     esc("q must be finite. Got: nan at index (1, 0)")),
    ("dq_nan_second_joint", lambda f: f([0.0, 0.0], [0.0, np.nan], TWO, DT), StateError,
     esc("dq must be finite. Got: nan at index (1,)")),
    ("q_wrong_last_dim", lambda f: f([0.0, 0.0], Z1, ONE, DT), StateError,
     esc("q must have shape (..., 1). Got: shape (2,)")),
    ("dq_wrong_last_dim", lambda f: f([0.0, 0.0], [0.0], TWO, DT), StateError,
     esc("dq must have shape (..., 2). Got: shape (1,)")),
    ("q_scalar", lambda f: f(0.0, 0.0, ONE, DT), StateError, esc("q must have shape (..., 1). Got: shape ()")),
    ("q_not_numbers", lambda f: f("abc", Z1, ONE, DT), StateError,
     esc("q must be an array of numbers of shape (..., 1). Got: 'abc'")),
    ("q_ragged", lambda f: f([[0.0], [0.0, 1.0]], Z1, ONE, DT), StateError, esc("q must be an array of numbers")),
    ("not_broadcastable", lambda f: f(np.zeros((2, 2)), np.zeros((3, 2)), TWO, DT), StateError,
     esc("q and dq must broadcast together. Got: shapes (2, 2) and (3, 2)")),
    ("dt_zero", lambda f: f(Z1, Z1, ONE, 0.0), ParameterError,
     esc("dt must be a positive finite number of seconds. Got: 0.0")),
    ("dt_negative", lambda f: f(Z1, Z1, ONE, -0.1), ParameterError,
     esc("dt must be a positive finite number of seconds")),
    ("dt_nan", lambda f: f(Z1, Z1, ONE, np.nan), ParameterError, esc("dt must be a positive finite number of seconds")),
    ("dt_inf", lambda f: f(Z1, Z1, ONE, np.inf), ParameterError, esc("dt must be a positive finite number of seconds")),
    ("dt_none", lambda f: f(Z1, Z1, ONE, None), ParameterError, esc("Got: None")),
    ("dt_word", lambda f: f(Z1, Z1, ONE, "fast"), ParameterError, esc("Got: 'fast'")),
    ("dt_array", lambda f: f(Z1, Z1, ONE, np.array([0.1])), ParameterError,
     esc("dt must be a positive finite number of seconds")),
    ("dt_too_long_for_range", lambda f: f(Z1, Z1, ONE, 1.0), LimitsError,
     esc("q_max - q_min must be at least dt² * ddq_max = 10 for dt = 1.0. Got: 4 at joint 0")),
    ("dt_too_long_for_dq_max", lambda f: f(Z1, Z1, JointLimits(-2, 2, 0.5, 10), DT), LimitsError,
     esc("dq_max must be at least dt * ddq_max = 1 for dt = 0.1. Got: 0.5 at joint 0")),
    ("wbar_negative", lambda f: f(Z1, Z1, ONE, DT, -1.0), ParameterError,
     esc("wbar must be finite and non-negative. Got: -1.0 at joint 0")),
    ("wbar_negative_naive", lambda f: f(Z1, Z1, ONE, DT, -1.0, method="naive"), ParameterError,
     esc("wbar must be finite and non-negative. Got: -1.0 at joint 0")),
    ("wbar_nan", lambda f: f(Z1, Z1, ONE, DT, np.nan), ParameterError,
     esc("wbar must be finite and non-negative. Got: nan at joint 0")),
    ("wbar_inf", lambda f: f(Z1, Z1, ONE, DT, np.inf), ParameterError,
     esc("wbar must be finite and non-negative. Got: inf at joint 0")),
    ("wbar_negative_second_joint", lambda f: f([0.0, 0.0], [0.0, 0.0], TWO, DT, [0.5, -0.5]), ParameterError,
     esc("wbar must be finite and non-negative. Got: -0.5 at joint 1")),
    ("wbar_wrong_shape", lambda f: f(Z1, Z1, ONE, DT, [1.0, 2.0]), ParameterError,
     esc("wbar must be a scalar or have shape (1,). Got: shape (2,)")),
    ("wbar_2d", lambda f: f(Z1, Z1, ONE, DT, np.array([[1.0]])), ParameterError,
     esc("wbar must be a scalar or have shape (1,). Got: shape (1, 1)")),
    ("wbar_word", lambda f: f(Z1, Z1, ONE, DT, "x"), ParameterError,
     esc("wbar must be a non-negative number or an array of shape (1,). Got: 'x'")),
    ("wbar_above_max", lambda f: f(Z1, Z1, ONE, DT, 5.0), DisturbanceTooLargeError,
     esc("wbar must be at most max_wbar(limits, dt) = 3.333333333 at joint 0 (dt = 0.1). Got: 5")),
    ("wbar_just_above_max", lambda f: f(Z1, Z1, ONE, DT, 10 / 3 * 1.001), DisturbanceTooLargeError,
     esc("wbar must be at most max_wbar(limits, dt)")),
    ("wbar_above_max_second_joint", lambda f: f([0.0, 0.0], [0.0, 0.0], TWO, DT, [0.1, 5.0]),
     DisturbanceTooLargeError, esc("at joint 1 (dt = 0.1). Got: 5")),
    ("method_unknown", lambda f: f(Z1, Z1, ONE, DT, method="fancy"), ParameterError,
     esc("method must be one of ('robust', 'viability', 'naive'). Got: 'fancy'")),
    ("method_none", lambda f: f(Z1, Z1, ONE, DT, method=None), ParameterError, esc("Got: None")),
    ("method_case", lambda f: f(Z1, Z1, ONE, DT, method="Robust"), ParameterError, esc("Got: 'Robust'")),
    ("limits_dict", lambda f: f(Z1, Z1, {"q_min": -1.0}, DT), LimitsError,
     esc("limits must be a safe_joints.JointLimits. Got: dict")),
    ("limits_none", lambda f: f(Z1, Z1, None, DT), LimitsError,
     esc("limits must be a safe_joints.JointLimits. Got: NoneType")),
]


@pytest.mark.parametrize("func", [acc_bounds, acc_bounds_with_active], ids=["acc_bounds", "with_active"])
@pytest.mark.parametrize(("call", "error", "match"), [c[1:] for c in BOUNDS_CASES], ids=[c[0] for c in BOUNDS_CASES])
def test_acc_bounds_rejects_bad_input(func, call, error, match):
    with pytest.raises(error, match=match) as info:
        call(func)
    assert isinstance(info.value, SafeJointsError) and isinstance(info.value, ValueError)


def test_wbar_exactly_max_wbar_is_accepted():
    w = float(max_wbar(ONE, DT)[0])
    b = acc_bounds(Z1, Z1, ONE, DT, w)
    assert np.all(np.isfinite(b.lower))


def test_non_robust_methods_do_not_check_wbar_against_max_wbar():
    """``wbar`` is documented as used by the robust method only."""
    b = acc_bounds(Z1, Z1, ONE, DT, 100.0, method="viability")
    np.testing.assert_array_equal(b.lower, acc_bounds(Z1, Z1, ONE, DT, method="viability").lower)


VIABLE_CASES = [
    ("q_nan", lambda: is_viable([np.nan], Z1, ONE), StateError, esc("q must be finite. Got: nan at index (0,)")),
    ("dq_inf", lambda: is_viable(Z1, [np.inf], ONE), StateError, esc("dq must be finite. Got: inf at index (0,)")),
    ("q_wrong_shape", lambda: is_viable([0.0, 1.0], Z1, ONE), StateError,
     esc("q must have shape (..., 1). Got: shape (2,)")),
    ("not_broadcastable", lambda: is_viable(np.zeros((2, 1)), np.zeros((3, 1)), ONE), StateError,
     esc("q and dq must broadcast together")),
    ("wbar_negative", lambda: is_viable(Z1, Z1, ONE, -1.0), ParameterError,
     esc("wbar must be finite and non-negative. Got: -1.0 at joint 0")),
    ("wbar_wrong_shape", lambda: is_viable(Z1, Z1, ONE, [1.0, 2.0]), ParameterError,
     esc("wbar must be a scalar or have shape (1,). Got: shape (2,)")),
    ("wbar_at_ddq_max", lambda: is_viable(Z1, Z1, ONE, 10.0), DisturbanceTooLargeError,
     esc("wbar must be below ddq_max = 10.0. Got: 10.0 at joint 0")),
    ("limits_wrong_type", lambda: is_viable(Z1, Z1, "limits"), LimitsError,
     esc("limits must be a safe_joints.JointLimits. Got: str")),
]


@pytest.mark.parametrize(("call", "error", "match"), [c[1:] for c in VIABLE_CASES], ids=[c[0] for c in VIABLE_CASES])
def test_is_viable_rejects_bad_input(call, error, match):
    with pytest.raises(error, match=match) as info:
        call()
    assert isinstance(info.value, SafeJointsError) and isinstance(info.value, ValueError)


def test_is_viable_rejects_a_nan_tolerance():
    """``tol`` is a slack on every inequality; NaN makes every comparison false, so every state would be
    silently reported non-viable. Bad input must raise a ``ParameterError`` rather than give a wrong
    answer."""
    with pytest.raises(ParameterError, match="tol"):
        is_viable(Z1, Z1, ONE, tol=np.nan)


@pytest.mark.parametrize(("call", "error", "match"), [
    (lambda: max_wbar(ONE, 0.0), ParameterError, esc("dt must be a positive finite number of seconds. Got: 0.0")),
    (lambda: max_wbar(ONE, "x"), ParameterError, esc("Got: 'x'")),
    (lambda: max_wbar("limits", DT), LimitsError, esc("limits must be a safe_joints.JointLimits. Got: str")),
    (lambda: max_wbar(ONE, 1.0), LimitsError, esc("q_max - q_min must be at least dt² * ddq_max")),
    (lambda: check_dt(ONE, 1.0), LimitsError, esc("q_max - q_min must be at least dt² * ddq_max = 10 for dt = 1.0")),
    (lambda: check_dt(JointLimits([-2, -2], [2, 2], [5, 0.5], 10), DT), LimitsError,
     esc("dq_max must be at least dt * ddq_max = 1 for dt = 0.1. Got: 0.5 at joint 1")),
])
def test_max_wbar_and_check_dt_reject_bad_input(call, error, match):
    with pytest.raises(error, match=match) as info:
        call()
    assert isinstance(info.value, SafeJointsError) and isinstance(info.value, ValueError)


def test_limits_exactly_at_the_dt_thresholds_are_accepted():
    """``q_max - q_min == dt² ddq_max`` and ``dq_max == dt ddq_max`` are admissible without disturbance
    (dt = 0.5, ddq_max = 4: range 1, dq_max 2); just below either threshold is not."""
    check_dt(JointLimits(0.0, 1.0, 2.0, 4.0), 0.5)
    assert max_wbar(JointLimits(0.0, 1.0, 2.0, 4.0), 0.5) == pytest.approx([0.0], abs=1e-12)
    with pytest.raises(LimitsError, match=esc("q_max - q_min must be at least")):
        check_dt(JointLimits(0.0, 0.999, 2.0, 4.0), 0.5)
    with pytest.raises(LimitsError, match=esc("dq_max must be at least")):
        check_dt(JointLimits(0.0, 1.0, 1.999, 4.0), 0.5)


@pytest.mark.parametrize("dt", ["0.1", True, None, [0.1]])
def test_dt_must_be_a_real_number_not_a_string_or_bool(dt):
    limits = JointLimits(-2.0, 2.0, 5.0, 10.0)
    with pytest.raises(ParameterError, match=r"dt must be a positive finite number of seconds\. Got: "):
        acc_bounds([0.0], [0.0], limits, dt)
