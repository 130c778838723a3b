"""``acc_bounds`` against the safe set of accelerations built by brute force from its definition.

The brute force (:mod:`bruteforce`) integrates each step exactly and checks every constraint; it
shares no formula with the library. States are sampled uniformly in the box and, mostly, on or
near the robust kernel boundary, at the position limits and at the velocity limits, then filtered
with ``is_viable``. Tolerance on the bounds: ``1e-6 * ddq_max``.
"""

from __future__ import annotations

import functools
import zlib

import numpy as np
import pytest
from bruteforce import LIMIT_SETS, JointParams, is_safe, is_safe_naive, safe_interval, sample_states
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from safe_joints import Constraint, JointLimits, acc_bounds, acc_bounds_with_active, is_viable, max_wbar

STATES_PER_CASE = 3500  # joint-states per (limit set, wbar): > 10,000 per limit set over 3 wbar values
WBAR_FRACTIONS = (0.0, 0.5, 1.0)
REL_TOL = 1e-6  # of ddq_max
CASES = [(name, frac) for name in LIMIT_SETS for frac in WBAR_FRACTIONS]


def _limits(name: str) -> tuple[JointLimits, float]:
    kwargs, dt = LIMIT_SETS[name]
    return JointLimits(**kwargs), dt


@functools.cache
def _case(name: str, frac: float):
    """Viable sampled joint-states of a case, the library's robust bounds and the brute-force set.

    Returns a dict of 1-D arrays over the kept joint-states (each joint is independent, so a joint
    of a multi-joint state is kept when it is viable on its own) and the raw ``(S, n)`` samples.
    """
    limits, dt = _limits(name)
    wbar = max_wbar(limits, dt) * frac
    rng = np.random.default_rng(zlib.crc32(f"{name}/{frac}".encode()))
    rows = -(-STATES_PER_CASE // limits.n)
    q, dq = sample_states(limits, wbar, dt, rng, rows)
    bounds = acc_bounds(q, dq, limits, dt, wbar)
    viable = np.stack([is_viable(q[:, j:j + 1], dq[:, j:j + 1], limits[j], wbar[j]) for j in range(limits.n)], -1)
    keep = viable.ravel()
    params = JointParams.from_limits(limits, wbar, q.shape).take(keep)
    lower, upper = bounds.lower.ravel()[keep], bounds.upper.ravel()[keep]
    qk, dqk = q.ravel()[keep], dq.ravel()[keep]
    truth = safe_interval(qk, dqk, params, dt, seeds=(lower, upper, 0.5 * (lower + upper)))
    return dict(limits=limits, dt=dt, wbar=wbar, q=qk, dq=dqk, p=params, lower=lower, upper=upper, truth=truth,
                q_raw=q, dq_raw=dq, viable_raw=viable)


def _describe(c, idx, limit=5) -> str:
    lines = []
    for i in idx[:limit]:
        lines.append(
            f"  q={c['q'][i]!r} dq={c['dq'][i]!r} (q_min={c['p'].q_min[i]}, q_max={c['p'].q_max[i]}, "
            f"wbar={c['p'].wbar[i]:.6g}): library [{c['lower'][i]!r}, {c['upper'][i]!r}], "
            f"brute force [{c['truth'].lower[i]!r}, {c['truth'].upper[i]!r}]"
        )
    return "\n".join(lines)


@pytest.mark.parametrize(("name", "frac"), CASES)
def test_sampling_covers_many_viable_states(name, frac):
    """The samplers must produce enough viable joint-states, many of them on the kernel boundary."""
    c = _case(name, frac)
    assert c["q"].size >= 0.75 * STATES_PER_CASE
    A = c["p"].ddq_max - c["p"].wbar
    on_upper = np.abs(c["dq"] - np.sqrt(2 * A * (c["p"].q_max - c["q"]))) <= 1e-6 * c["p"].dq_max
    on_lower = np.abs(c["dq"] + np.sqrt(2 * A * (c["q"] - c["p"].q_min))) <= 1e-6 * c["p"].dq_max
    assert (on_upper | on_lower).sum() >= 0.1 * c["q"].size


@pytest.mark.parametrize(("name", "frac"), CASES)
def test_safe_set_is_one_nonempty_interval(name, frac):
    """For every robustly viable state some command is safe (the kernel is robustly invariant when
    ``wbar <= max_wbar``), and the safe commands on the grid form one interval."""
    c = _case(name, frac)
    t = c["truth"]
    empty = np.flatnonzero(t.empty)
    assert empty.size == 0, (
        f"{empty.size} of {t.empty.size} robustly viable states have no safe command at "
        f"wbar = {frac} * max_wbar = {np.unique(c['p'].wbar)}:\n" + _describe(c, empty)
    )
    split = np.flatnonzero(~t.one_interval)
    assert split.size == 0, f"safe set not one interval for {split.size} states:\n" + _describe(c, split)


@pytest.mark.parametrize(("name", "frac"), CASES)
def test_robust_bounds_match_bruteforce(name, frac):
    """Where a safe command exists, ``[lower, upper]`` lies inside the brute-force safe interval and
    both ends agree with it to ``1e-6 * ddq_max`` (the bounds are safe *and* tight)."""
    c = _case(name, frac)
    t = c["truth"]
    has = ~t.empty
    tol = REL_TOL * c["p"].ddq_max
    assert np.all(np.isfinite(c["lower"])) and np.all(np.isfinite(c["upper"]))
    outside = np.flatnonzero(has & ((c["lower"] < t.lower - tol) | (c["upper"] > t.upper + tol)))
    assert outside.size == 0, f"{outside.size} bounds leave the safe set:\n" + _describe(c, outside)
    loose = np.flatnonzero(has & ((np.abs(c["lower"] - t.lower) > tol) | (np.abs(c["upper"] - t.upper) > tol)))
    assert loose.size == 0, f"{loose.size} bounds are not tight:\n" + _describe(c, loose)


@pytest.mark.parametrize(("name", "frac"), CASES)
def test_bounds_never_leave_the_acceleration_box(name, frac):
    """``-ddq_max <= lower <= upper <= ddq_max`` exactly (no rounding excess), on the same boundary-heavy
    samples, viable or not."""
    c = _case(name, frac)
    b = acc_bounds(c["q_raw"], c["dq_raw"], c["limits"], c["dt"], c["wbar"])
    ddq = c["limits"].ddq_max
    bad = np.flatnonzero(((b.lower < -ddq) | (b.upper > ddq) | (b.lower > b.upper)).ravel())
    q, dq = c["q_raw"].ravel(), c["dq_raw"].ravel()
    lo, up = b.lower.ravel(), b.upper.ravel()
    assert bad.size == 0, f"{bad.size} bounds outside [-ddq_max, ddq_max], e.g. " + "; ".join(
        f"q={q[i]!r} dq={dq[i]!r} -> [{lo[i]!r}, {up[i]!r}]" for i in bad[:3])


@pytest.mark.parametrize("name", list(LIMIT_SETS))
def test_viability_method_equals_robust_without_disturbance(name):
    """``method="viability"`` is the robust method with ``wbar = 0``: identical bounds, hence matching
    the brute force at ``wbar = 0`` (checked again here, independently of the robust call)."""
    c = _case(name, 0.0)
    robust = acc_bounds(c["q_raw"], c["dq_raw"], c["limits"], c["dt"], 0.0)
    viab = acc_bounds(c["q_raw"], c["dq_raw"], c["limits"], c["dt"], method="viability")
    np.testing.assert_array_equal(viab.lower, robust.lower)
    np.testing.assert_array_equal(viab.upper, robust.upper)
    keep = c["viable_raw"].ravel()
    t = c["truth"]
    tol = REL_TOL * c["p"].ddq_max
    assert np.all(np.abs(viab.lower.ravel()[keep] - t.lower) <= tol)
    assert np.all(np.abs(viab.upper.ravel()[keep] - t.upper) <= tol)


@pytest.mark.parametrize(("name", "frac"), [(n, f) for n in ("paper", "baxter", "tiny_range") for f in (0.5, 1.0)])
def test_bounds_safe_for_intermediate_disturbances(name, frac):
    """The extreme commands and the midpoint are safe for every w in a fine grid of ``[-wbar, wbar]``
    (not only the two extremes the brute force relies on), checked on a finer time grid."""
    c = _case(name, frac)
    has = ~c["truth"].empty
    p = c["p"].take(has)
    q, dq = c["q"][has], c["dq"][has]
    w_fracs = tuple(np.linspace(-1.0, 1.0, 9))
    for a in (c["lower"][has], c["upper"][has], 0.5 * (c["lower"][has] + c["upper"][has])):
        ok = is_safe(a, q, dq, p, c["dt"], w_fractions=w_fracs, n_t=65, rtol=1e-9)
        assert ok.all(), f"unsafe for some w at {np.flatnonzero(~ok)[:5]} (q={q[~ok][:3]}, dq={dq[~ok][:3]})"


@pytest.mark.parametrize("name", ["paper", "baxter"])
def test_naive_method_matches_one_step_bruteforce(name):
    """``method="naive"`` (paper eq. 2) is the exact set of commands keeping the *end* of the step
    within the limits, wherever that set is not empty."""
    limits, dt = _limits(name)
    rng = np.random.default_rng(7)
    rows = -(-3000 // limits.n)
    q = rng.uniform(limits.q_min, limits.q_max, (rows, limits.n))
    dq = rng.uniform(-limits.dq_max, limits.dq_max, (rows, limits.n))
    b = acc_bounds(q, dq, limits, dt, method="naive")
    p = JointParams.from_limits(limits, 0.0, q.shape)
    truth = safe_interval(q.ravel(), dq.ravel(), p, dt, safe_fn=lambda a, q, dq, p, dt: is_safe_naive(a, q, dq, p, dt))
    has = ~truth.empty
    assert has.mean() > 0.5
    tol = REL_TOL * p.ddq_max[has]
    np.testing.assert_array_less(np.abs(b.lower.ravel()[has] - truth.lower[has]), tol)
    np.testing.assert_array_less(np.abs(b.upper.ravel()[has] - truth.upper[has]), tol)


# ----------------------------------------------------------------------------------------------
# Property tests on random limits


@st.composite
def _problems(draw, max_joints=3):
    n = draw(st.integers(1, max_joints))
    f = st.floats(0.0, 1.0)
    rows = [[draw(f) for _ in range(6)] for _ in range(n)]
    u = np.array(rows)
    q_min = -10.0 + 20.0 * u[:, 0]
    q_range = 10.0 ** (-3.0 + 6.0 * u[:, 1])
    dq_max = 10.0 ** (-1.0 + 2.5 * u[:, 2])
    ddq_max = 10.0 ** (-0.5 + 2.5 * u[:, 3])
    limits = JointLimits(q_min, q_min + q_range, dq_max, ddq_max)
    dt_max = float(np.min(np.minimum(np.sqrt(q_range / ddq_max), dq_max / ddq_max)))
    dt = dt_max * draw(st.floats(0.01, 0.99))
    wbar = max_wbar(limits, dt) * u[:, 4]
    seed = draw(st.integers(0, 2**32 - 1))
    return limits, dt, wbar, seed


def _random_states(limits, shape, rng):
    """States in a box 20 % wider than the limits (so some are outside the kernel), shape ``(*shape, n)``."""
    full = tuple(shape) + (limits.n,)
    span = limits.q_range
    q = rng.uniform(limits.q_min - 0.2 * span, limits.q_max + 0.2 * span, full)
    dq = rng.uniform(-1.5 * limits.dq_max, 1.5 * limits.dq_max, full)
    return q, dq


HYP = settings(max_examples=60, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])


@HYP
@given(problem=_problems(), method=st.sampled_from(["robust", "viability", "naive"]))
def test_bounds_are_finite_ordered_and_in_the_box(problem, method):
    limits, dt, wbar, seed = problem
    q, dq = _random_states(limits, (200,), np.random.default_rng(seed))
    b = acc_bounds(q, dq, limits, dt, wbar, method=method)
    assert b.lower.shape == b.upper.shape == q.shape
    assert np.all(np.isfinite(b.lower)) and np.all(np.isfinite(b.upper))
    assert np.all(b.lower <= b.upper)
    assert np.all(b.lower >= -limits.ddq_max) and np.all(b.upper <= limits.ddq_max)


@HYP
@given(problem=_problems(), batch=st.sampled_from([(), (3,), (2, 3)]))
def test_batch_shapes_and_per_state_agreement(problem, batch):
    """Bounds of a ``(*batch, n)`` batch equal the bounds of each state computed alone, the bounds of
    each joint computed with its own limits alone, and broadcasting ``q`` against ``dq`` equals
    broadcasting by hand."""
    limits, dt, wbar, seed = problem
    rng = np.random.default_rng(seed)
    q, dq = _random_states(limits, batch, rng)
    b = acc_bounds(q, dq, limits, dt, wbar)
    assert b.lower.shape == b.upper.shape == q.shape
    b2, codes = acc_bounds_with_active(q, dq, limits, dt, wbar)
    np.testing.assert_array_equal(b2.lower, b.lower)
    np.testing.assert_array_equal(b2.upper, b.upper)
    assert codes.lower.shape == codes.upper.shape == q.shape
    assert set(np.unique(np.concatenate([codes.lower.ravel(), codes.upper.ravel()]))) <= {int(c) for c in Constraint}
    rec = (codes.lower == Constraint.RECOVERY) | (codes.upper == Constraint.RECOVERY)
    assert np.all(codes.lower[rec] == codes.upper[rec])
    # recovery: one command, inside the box (full braking unless the other side's bound stops it first,
    # tests/test_recovery.py)
    assert np.all(b.lower[rec] == b.upper[rec]) and np.all(np.abs(b.lower[rec]) <= np.broadcast_to(
        limits.ddq_max, q.shape)[rec])
    for idx in np.ndindex(*batch):
        one = acc_bounds(q[idx], dq[idx], limits, dt, wbar)
        np.testing.assert_array_equal(one.lower, b.lower[idx])
        np.testing.assert_array_equal(one.upper, b.upper[idx])
    for j in range(limits.n):
        alone = acc_bounds(q[..., j:j + 1], dq[..., j:j + 1], limits[j], dt, wbar[j])
        np.testing.assert_array_equal(alone.lower[..., 0], b.lower[..., j])
        np.testing.assert_array_equal(alone.upper[..., 0], b.upper[..., j])
    # q of shape (k, 1, n) against dq of shape (m, n) -> (k, m, n)
    qk, _ = _random_states(limits, (2, 1), rng)
    _, dqm = _random_states(limits, (3,), rng)
    got = acc_bounds(qk, dqm, limits, dt, wbar)
    qb, dqb = np.broadcast_arrays(qk, dqm)
    want = acc_bounds(qb.copy(), dqb.copy(), limits, dt, wbar)
    assert got.lower.shape == (2, 3, limits.n)
    np.testing.assert_array_equal(got.lower, want.lower)
    np.testing.assert_array_equal(got.upper, want.upper)


@HYP
@given(problem=_problems())
def test_scalar_wbar_equals_per_joint_array(problem):
    limits, dt, wbar, seed = problem
    w = float(np.min(wbar))
    q, dq = _random_states(limits, (50,), np.random.default_rng(seed))
    a = acc_bounds(q, dq, limits, dt, w)
    b = acc_bounds(q, dq, limits, dt, np.full(limits.n, w))
    np.testing.assert_array_equal(a.lower, b.lower)
    np.testing.assert_array_equal(a.upper, b.upper)


@HYP
@given(problem=_problems(max_joints=1))
def test_bounds_of_viable_states_are_safe_on_random_limits(problem):
    """On random limits, the two ends and the midpoint of the bounds of viable states are safe by the
    definition (to a relative slack of 1e-9)."""
    limits, dt, wbar, seed = problem
    rng = np.random.default_rng(seed)
    q, dq = sample_states(limits, wbar, dt, rng, 300)
    keep = is_viable(q, dq, limits, wbar)
    q, dq = q[keep], dq[keep]
    b = acc_bounds(q, dq, limits, dt, wbar)
    p = JointParams.from_limits(limits, wbar, q.shape)
    for a in (b.lower, b.upper, 0.5 * (b.lower + b.upper)):
        ok = is_safe(a.ravel(), q.ravel(), dq.ravel(), p, dt, rtol=1e-9)
        assert ok.all(), f"unsafe: q={q.ravel()[~ok][:3]}, dq={dq.ravel()[~ok][:3]}, a={a.ravel()[~ok][:3]}"


# ----------------------------------------------------------------------------------------------
# is_viable against braking rollouts


def _braking_peak(q, dq, accel, dt, max_steps=100_000):
    """Highest position reached from ``(q, dq)`` (arrays) under a constant applied acceleration
    ``accel < 0`` held step after step (exact integration; the vertex of each step is included),
    until the velocity is no longer positive."""
    q = np.array(q, dtype=np.float64)
    dq = np.array(dq, dtype=np.float64)
    peak = q.copy()
    for _ in range(max_steps):
        moving = dq > 0
        if not moving.any():
            break
        t_v = np.clip(-dq / accel, 0.0, dt)
        peak = np.where(moving, np.maximum(peak, q + t_v * dq + 0.5 * t_v * t_v * accel), peak)
        q = np.where(moving, q + dt * dq + 0.5 * dt * dt * accel, q)
        dq = np.where(moving, dq + dt * accel, dq)
    return peak


@pytest.mark.parametrize("name", ["paper", "baxter", "huge_range", "dt_0.5"])
@pytest.mark.parametrize("frac", WBAR_FRACTIONS)
def test_is_viable_matches_worst_case_braking(name, frac):
    """Just inside the upper kernel boundary, full braking with the worst disturbance (applied
    acceleration ``-(ddq_max - wbar)``) stops before ``q_max``; just outside (``dq`` 1e-6 above
    ``sqrt(2 A (q_max - q))``) it crosses ``q_max``. ``is_viable`` must agree with both; the lower
    side is checked on the mirrored states."""
    limits, dt = _limits(name)
    wbar = max_wbar(limits, dt) * frac
    A = limits.ddq_max - wbar
    rng = np.random.default_rng(3)
    rows = 400
    # distances to q_max for which the boundary velocity is below dq_max (so only the curve matters)
    d_top = np.minimum(limits.q_range, limits.dq_max**2 / (2 * A)) / (1 + 1e-5)
    D = d_top * rng.uniform(1e-3, 1.0, (rows, limits.n))
    v_edge = np.sqrt(2 * A * D)
    for sign in (1.0, -1.0):  # upper side, then the mirrored lower side
        q = limits.q_max - D if sign > 0 else limits.q_min + D
        for scale, inside in ((1 - 1e-6, True), (1 + 1e-6, False)):
            dq = sign * v_edge * scale
            for j in range(limits.n):  # each joint on its own, so one joint cannot mask another
                viable = is_viable(q[:, j:j + 1], dq[:, j:j + 1], limits[j], wbar[j])
                assert np.all(viable == inside), f"joint {j}: is_viable wrong for {np.sum(viable != inside)} states"
            # braking rollout in the mirrored frame where the threatened limit is "up"
            x = sign * q
            x_lim = limits.q_max if sign > 0 else -limits.q_min
            peak = _braking_peak(x, sign * dq, -A, dt)
            if inside:
                assert np.all(peak <= x_lim), "braking from inside the kernel crossed the limit"
            else:
                assert np.all(peak > x_lim), "braking from outside the kernel did not cross the limit"
