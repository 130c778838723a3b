"""Corner cases of ``acc_bounds``: states at and beyond the limits, extreme ``dt``, ``wbar`` and ranges,
and which constraint is reported active.

Expected values are derived from the definition of a safe step (see each docstring) or checked
against the brute-force safe set of :mod:`bruteforce`.
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from bruteforce import LIMIT_SETS, PAPER_DT, PAPER_JOINT, JointParams, safe_interval

from safe_joints import Constraint, JointLimits, acc_bounds, acc_bounds_with_active, is_viable, max_wbar

PAPER = JointLimits(**PAPER_JOINT)
PAPER_MAX_WBAR = float(max_wbar(PAPER, PAPER_DT)[0])
WBARS = (0.0, 0.5 * PAPER_MAX_WBAR, PAPER_MAX_WBAR)


def _one(q, dq, limits=PAPER, dt=PAPER_DT, wbar=0.0, method="robust"):
    """Bounds and codes of a single-joint state as Python scalars ``(lower, upper, code_lo, code_up)``."""
    b, c = acc_bounds_with_active([q], [dq], limits, dt, wbar, method=method)
    return float(b.lower[0]), float(b.upper[0]), int(c.lower[0]), int(c.upper[0])


def _bruteforce(q, dq, limits=PAPER, dt=PAPER_DT, wbar=0.0):
    p = JointParams.from_limits(limits, wbar, (1, limits.n))
    t = safe_interval(np.array([q], dtype=float), np.array([dq], dtype=float), p, dt)
    return float(t.lower[0]), float(t.upper[0])


# ----------------------------------------------------------------------------------------------
# At the position limits, at rest


@pytest.mark.parametrize("wbar", WBARS)
def test_at_q_max_at_rest(wbar):
    """At ``(q_max, 0)`` the position stays below ``q_max`` over the step for ``w = +wbar`` iff
    ``a + wbar <= 0``: the upper bound is exactly ``-wbar`` (position constraint). With 4 rad of
    range behind it, full braking ``-ddq_max`` is safe (``w = -wbar`` gives ``dq1 = -dt (ddq_max +
    wbar) >= -dq_max`` and a next state deep inside the kernel), so the lower bound is ``-ddq_max``."""
    lo, up, c_lo, c_up = _one(2.0, 0.0, wbar=wbar)
    assert np.isfinite(lo) and np.isfinite(up)
    assert up == pytest.approx(-wbar, abs=1e-12)
    assert lo == -10.0
    assert c_up == Constraint.POSITION and c_lo == Constraint.ACCELERATION


@pytest.mark.parametrize("wbar", WBARS)
def test_at_q_min_at_rest(wbar):
    """Mirror of :func:`test_at_q_max_at_rest`: bounds ``[+wbar, ddq_max]``."""
    lo, up, c_lo, c_up = _one(-2.0, 0.0, wbar=wbar)
    assert lo == pytest.approx(wbar, abs=1e-12)
    assert up == 10.0
    assert c_lo == Constraint.POSITION and c_up == Constraint.ACCELERATION


@pytest.mark.parametrize("method", ["viability", "naive"])
def test_at_q_max_at_rest_without_disturbance(method):
    """Without disturbance the upper bound at ``(q_max, 0)`` is 0 (both the continuous-time and the
    end-of-step position constraints give ``a <= 0``)."""
    lo, up, _, _ = _one(2.0, 0.0, method=method)
    assert up == 0.0
    assert lo == -10.0


@pytest.mark.parametrize("frac", [0.0, 0.5, 1.0])
def test_every_baxter_joint_at_its_upper_limit_at_rest(frac):
    """On every joint of the Baxter arm the upper bound at ``(q_max, 0)`` is ``-wbar``; the lower bound
    matches the brute-force safe set."""
    kwargs, dt = LIMIT_SETS["baxter"]
    limits = JointLimits(**kwargs)
    wbar = max_wbar(limits, dt) * frac
    b = acc_bounds(limits.q_max, np.zeros(limits.n), limits, dt, wbar)
    np.testing.assert_allclose(b.upper, -wbar, rtol=0, atol=1e-12)
    p = JointParams.from_limits(limits, wbar, (limits.n,))
    truth = safe_interval(limits.q_max.copy(), np.zeros(limits.n), p, dt)
    assert np.all(np.abs(b.lower - truth.lower) <= 1e-6 * limits.ddq_max), (b.lower, truth.lower)


@pytest.mark.parametrize("dq", [0.0, -0.0, -1e-300, 1e-300, -1e-9, 1e-13])
@pytest.mark.parametrize("q", [2.0, np.nextafter(2.0, 0.0), np.nextafter(2.0, 3.0), -2.0, np.nextafter(-2.0, 0.0)])
def test_at_a_limit_with_tiny_velocities_is_finite(q, dq):
    """0/0 and divisions by ``q_max - q`` near a limit must not produce NaN or inf."""
    for wbar in WBARS:
        for method in ("robust", "viability", "naive"):
            lo, up, _, _ = _one(q, dq, wbar=wbar, method=method)
            assert np.isfinite(lo) and np.isfinite(up), (q, dq, wbar, method)
            assert -10.0 <= lo <= up <= 10.0


# ----------------------------------------------------------------------------------------------
# Outside the limits / the kernel: Algorithm 4 (full braking, code RECOVERY)


OUTSIDE = [
    # (q, dq, expected command): beyond q_max (moving out, at rest, moving back in) -> brake down
    (2.04, 1.0, -10.0), (2.04, 0.0, -10.0), (2.04, -1.0, -10.0),
    (-2.04, -1.0, 10.0), (-2.04, 0.0, 10.0), (-2.04, 1.0, 10.0),
    # faster than dq_max in mid-range -> brake against the velocity
    (0.0, 5.05, -10.0), (0.0, -5.05, 10.0),
    # inside the position range but above the kernel curve sqrt(2 A (q_max - q)) (A <= 10)
    (1.9, np.sqrt(2 * 10.0 * 0.1) * 1.01, -10.0), (-1.9, -np.sqrt(2 * 10.0 * 0.1) * 1.01, 10.0),
]


@pytest.mark.parametrize(("q", "dq", "expected"), OUTSIDE)
@pytest.mark.parametrize("wbar", WBARS)
@pytest.mark.parametrize("method", ["robust", "viability"])
def test_states_outside_the_kernel_get_full_braking(q, dq, expected, wbar, method):
    lo, up, c_lo, c_up = _one(q, dq, wbar=wbar, method=method)
    assert lo == up == expected
    assert c_lo == c_up == Constraint.RECOVERY
    assert not is_viable([q], [dq], PAPER, wbar if method == "robust" else 0.0)


def test_outside_the_robust_kernel_but_inside_the_nominal_one():
    """``dq`` between ``sqrt(2 (ddq_max - wbar) D)`` and ``sqrt(2 ddq_max D)``: the robust method
    brakes fully, the non-robust viability method still returns an ordinary interval."""
    wbar = PAPER_MAX_WBAR
    D = 0.5
    dq = 0.5 * (np.sqrt(2 * (10.0 - wbar) * D) + np.sqrt(2 * 10.0 * D))
    lo, up, c_lo, c_up = _one(2.0 - D, dq, wbar=wbar)
    assert lo == up == -10.0 and c_up == Constraint.RECOVERY
    lo, up, c_lo, c_up = _one(2.0 - D, dq, method="viability")
    assert lo < up and Constraint.RECOVERY not in (c_lo, c_up)
    assert (lo, up) == pytest.approx(_bruteforce(2.0 - D, dq), abs=1e-5)


def test_crossed_interval_on_the_kernel_boundary_stays_inside_the_box():
    """Exactly on the kernel boundary (``dq = ±sqrt(2 A D)`` in floating point), only full braking is
    safe and rounding may cross the two bounds; the result must still be inside
    ``[-ddq_max, ddq_max]`` (documented contract), not just within rounding of it."""
    for wbar in WBARS:
        A = 10.0 - wbar
        q = np.linspace(-1.95, 1.95, 2001)
        dq_up = np.minimum(np.sqrt(2 * A * (2.0 - q)), 5.0)
        dq_lo = -np.minimum(np.sqrt(2 * A * (q + 2.0)), 5.0)
        for dq in (dq_up, dq_lo):
            b = acc_bounds(q[:, None], dq[:, None], PAPER, PAPER_DT, wbar)
            bad = np.flatnonzero((b.lower < -10.0) | (b.upper > 10.0))
            assert bad.size == 0, (
                f"wbar={wbar}: {bad.size} results outside the box, e.g. q={q[bad[0]]!r}, dq={dq[bad[0]]!r} -> "
                f"[{b.lower.ravel()[bad[0]]!r}, {b.upper.ravel()[bad[0]]!r}]")


# ----------------------------------------------------------------------------------------------
# Extreme dt, wbar and ranges


EXTREME_SETS = {
    "dt_1e-4": LIMIT_SETS["dt_1e-4"],
    "dt_0.5": LIMIT_SETS["dt_0.5"],
    "tiny_range": LIMIT_SETS["tiny_range"],
    "huge_range": LIMIT_SETS["huge_range"],
    "huge_offset": (dict(q_min=1000.0, q_max=2000.0, dq_max=5.0, ddq_max=10.0), 0.1),
}


@pytest.mark.parametrize("name", list(EXTREME_SETS))
@pytest.mark.parametrize("frac", [0.0, 1.0])
@pytest.mark.parametrize("method", ["robust", "viability", "naive"])
def test_extreme_settings_give_finite_ordered_bounds(name, frac, method):
    kwargs, dt = EXTREME_SETS[name]
    limits = JointLimits(**kwargs)
    wbar = max_wbar(limits, dt) * frac
    rng = np.random.default_rng(0)
    span = limits.q_range
    q = np.concatenate([rng.uniform(limits.q_min - 0.1 * span, limits.q_max + 0.1 * span, (2000, 1)),
                        np.full((3, 1), limits.q_min), np.full((3, 1), limits.q_max)])
    dq = np.concatenate([rng.uniform(-1.2 * limits.dq_max, 1.2 * limits.dq_max, (2000, 1)),
                         np.array([[0.0], [1e-12], [-1e-12]]), np.array([[0.0], [1e-12], [-1e-12]])])
    b = acc_bounds(q, dq, limits, dt, wbar, method=method)
    assert np.all(np.isfinite(b.lower)) and np.all(np.isfinite(b.upper))
    assert np.all(b.lower <= b.upper)
    assert np.all(b.lower >= -limits.ddq_max * (1 + 1e-9)) and np.all(b.upper <= limits.ddq_max * (1 + 1e-9))


@pytest.mark.parametrize("name", list(EXTREME_SETS))
def test_at_rest_mid_range_the_acceleration_box_is_active(name):
    """Far from every limit at rest, the whole box ``[-ddq_max, ddq_max]`` is safe, for any admissible
    ``wbar`` (the ranges were chosen so that a step of full acceleration stays far from the limits)."""
    kwargs, dt = EXTREME_SETS[name]
    limits = JointLimits(**kwargs)
    for wbar in (0.0, float(max_wbar(limits, dt)[0])):
        mid = 0.5 * (limits.q_min[0] + limits.q_max[0])
        lo, up, c_lo, c_up = _one(mid, 0.0, limits, dt, wbar)
        bf = _bruteforce(mid, 0.0, limits, dt, wbar)
        assert (lo, up) == pytest.approx(bf, abs=1e-6 * limits.ddq_max[0])
        if bf == (-limits.ddq_max[0], limits.ddq_max[0]):
            assert c_lo == c_up == Constraint.ACCELERATION


# ----------------------------------------------------------------------------------------------
# Active-constraint codes (paper Fig. 2 regions), each value checked against the brute force


@pytest.mark.parametrize(("q", "dq", "side", "code"), [
    (0.0, 0.0, "upper", Constraint.ACCELERATION),  # region 4: mid-range at rest
    (1.0, 3.0, "upper", Constraint.VIABILITY),  # region 5: heading fast towards q_max
    (2.0 - 1e-4, 0.01, "upper", Constraint.POSITION),  # region 2: the position peaks inside the step
    (-1.0, 5.0, "upper", Constraint.VELOCITY),  # region 3: at dq_max, far from q_max
    (-1.0, -3.0, "lower", Constraint.VIABILITY),  # mirror of region 5
    (-2.0, 0.0, "lower", Constraint.POSITION),
    (1.0, -5.0, "lower", Constraint.VELOCITY),
])
def test_active_constraint_codes(q, dq, side, code):
    wbar = 3.3
    lo, up, c_lo, c_up = _one(q, dq, wbar=wbar)
    assert (c_up if side == "upper" else c_lo) == code
    assert (lo, up) == pytest.approx(_bruteforce(q, dq, wbar=wbar), abs=1e-5)


def test_velocity_bound_at_dq_max_is_minus_wbar():
    """At ``dq = dq_max`` the end-of-step velocity ``dq_max + dt (a + wbar)`` stays within ``dq_max`` iff
    ``a <= -wbar``; far from ``q_max`` that is the binding constraint."""
    for wbar in WBARS:
        lo, up, _, c_up = _one(-1.0, 5.0, wbar=wbar)
        assert up == pytest.approx(-wbar, abs=1e-12)
        assert c_up == Constraint.VELOCITY


def test_codes_have_the_shape_of_the_bounds():
    q = np.zeros((4, 3, 1))
    b, c = acc_bounds_with_active(q, q, PAPER, PAPER_DT, 1.0)
    assert c.lower.shape == c.upper.shape == b.lower.shape == (4, 3, 1)
    assert c.lower.dtype == np.int8


def test_broadcasting_q_against_dq_emits_no_warning():
    """``q`` of shape ``(n,)`` against ``dq`` of shape ``(k, n)`` is documented broadcasting; it must
    not emit warnings. Run in a fresh interpreter: numba inspects an argument's flags (and numpy then
    warns about the writeable ``np.broadcast_arrays`` view) only the first time it meets an array
    type, so inside a long test session an earlier call would hide the warning."""
    code = textwrap.dedent("""
        import warnings
        import numpy as np
        warnings.simplefilter("error")
        from safe_joints import JointLimits, acc_bounds, is_viable
        limits = JointLimits(1.0, 1.001, 1.0, 10.0)
        b = acc_bounds(np.array([1.0005]), np.array([[0.0]]), limits, 0.008)
        v = is_viable(np.array([1.0005]), np.array([[0.0]]), limits)
        assert b.lower.shape == (1, 1) and v.shape == (1,)
    """)
    root = Path(__file__).resolve().parents[1]
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(root), os.environ.get("PYTHONPATH", "")]))
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
