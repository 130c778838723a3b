"""Brute-force safe acceleration sets of one joint, built from the definition of a safe control step.

Nothing here uses the formulas of :mod:`safe_joints.core.bounds`: a commanded acceleration ``a`` is tested
by integrating the step exactly and checking every constraint, and the set of safe ``a`` is found
by scanning a dense grid and bisecting its two ends.

Definition (one joint; state ``(q, dq)`` at the start of a step of length ``dt``). The command
``a`` is *safe* iff ``|a| <= ddq_max`` and, for every disturbance ``w`` tested (by default
``-wbar`` and ``+wbar``, the worst cases because every constraint is monotone in ``w``), with the
applied acceleration ``g = a + w`` and ``q(t) = q + t dq + t² g / 2``:

* ``q_min <= q(t) <= q_max`` for ``t`` on a grid of ``[0, dt]`` and at the vertex of the parabola
  (``t = -dq / g`` clipped to ``[0, dt]``), which makes the check exact in continuous time;
* ``|dq + dt g| <= dq_max`` (velocity is linear in ``t``, so the end of the step suffices);
* the next state is in the robust viability kernel with braking capability ``A = ddq_max - wbar``:
  ``-sqrt(2 A (q1 - q_min)) <= dq1 <= sqrt(2 A (q_max - q1))``, tested in the squared form
  (``dq1 <= 0`` or ``dq1² <= 2 A (q_max - q1)``, and its mirror) to avoid the infinite slope of the
  square root at the limits.

Every comparison accepts a slack of ``rtol`` times the magnitudes of the terms it is computed
from (a few ulps by default), so rounding does not make a boundary state look unsafe. Units: rad, rad/s, rad/s², s.

All functions take 1-D arrays of one common length ``S`` (one entry per joint-state) or arrays
broadcastable against them; the per-joint limits are given as arrays too, so joints with different
limits can be mixed in one call.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

EPS = float(np.finfo(np.float64).eps)
TIGHT_RTOL = 16.0 * EPS


@dataclass(frozen=True)
class JointParams:
    """Per-element limits and disturbance bound, each an array broadcastable to ``(S,)``.

    ``q_min``, ``q_max`` (rad), ``dq_max`` (rad/s), ``ddq_max`` (rad/s²), ``wbar`` (rad/s²,
    the disturbance bound assumed by the kernel and by the worst-case disturbances).
    """

    q_min: np.ndarray
    q_max: np.ndarray
    dq_max: np.ndarray
    ddq_max: np.ndarray
    wbar: np.ndarray

    @classmethod
    def from_limits(cls, limits, wbar, shape) -> JointParams:
        """Broadcast a ``JointLimits`` of ``n`` joints and ``wbar`` (scalar or ``(n,)``) to ``shape``
        (ending in ``n``) and flatten: every field becomes a 1-D array of ``prod(shape)`` entries."""
        def flat(x):
            return np.broadcast_to(np.asarray(x, dtype=np.float64), shape).ravel().copy()

        return cls(flat(limits.q_min), flat(limits.q_max), flat(limits.dq_max), flat(limits.ddq_max), flat(wbar))

    def take(self, mask) -> JointParams:
        """The entries selected by a boolean mask or index array (fields must be 1-D)."""
        return JointParams(*(np.asarray(getattr(self, f))[mask] for f in ("q_min", "q_max", "dq_max", "ddq_max",
                                                                           "wbar")))


def step_is_safe(a, q, dq, w, p: JointParams, dt: float, *, n_t: int = 9, rtol: float = TIGHT_RTOL) -> np.ndarray:
    """Whether the command ``a`` is safe from ``(q, dq)`` for ONE disturbance value ``w``.

    ``a``, ``q``, ``dq``, ``w`` and the fields of ``p`` broadcast together; returns a bool array of
    the broadcast shape. ``n_t`` is the number of grid times in ``[0, dt]`` (both ends included) at
    which the position is checked, in addition to the vertex of the parabola. Each inequality
    accepts a slack of ``rtol`` times the magnitudes of the terms it is computed from (its rounding
    error, including that of ``a`` and ``w`` themselves), so the slack shrinks with the distance to
    the limit. A slack in absolute position units
    would not do: when the position peaks very early in the step it is almost insensitive to ``a``,
    and a fixed slack would admit a wide range of unsafe commands.
    """
    a = np.asarray(a, dtype=np.float64)
    g = a + w
    g_mag = np.abs(a) + np.abs(w)  # rounding of a and w is relative to these, not to |g|
    room_up = p.q_max - q  # distance to the upper limit at t = 0
    room_lo = q - p.q_min
    ok = np.abs(a) <= p.ddq_max * (1.0 + rtol)
    with np.errstate(divide="ignore", invalid="ignore"):
        t_vertex = np.where(g != 0.0, -dq / np.where(g != 0.0, g, 1.0), 0.0)
    t_vertex = np.clip(t_vertex, 0.0, dt)
    times = [t for t in np.linspace(0.0, dt, n_t)] + [t_vertex]
    for t in times:
        lin, quad = t * dq, 0.5 * t * t * g
        disp = lin + quad
        slack = rtol * (np.abs(lin) + 0.5 * t * t * g_mag)
        ok = ok & (room_up - disp >= -rtol * np.abs(room_up) - slack)
        ok = ok & (room_lo + disp >= -rtol * np.abs(room_lo) - slack)
    # velocity at the end of the step
    dq1 = dq + dt * g
    dq1_err = rtol * (np.abs(dq) + dt * g_mag)
    ok = ok & (np.abs(dq1) <= p.dq_max * (1.0 + rtol) + dq1_err)
    # next state in the robust kernel, squared form
    lin, quad = dt * dq, 0.5 * dt * dt * g
    up1 = room_up - (lin + quad)
    lo1 = room_lo + (lin + quad)
    quad_mag = 0.5 * dt * dt * g_mag
    up1_err = rtol * (np.abs(room_up) + np.abs(lin) + quad_mag)
    lo1_err = rtol * (np.abs(room_lo) + np.abs(lin) + quad_mag)
    brake = p.ddq_max - p.wbar
    sq_err = 2.0 * np.abs(dq1) * dq1_err + dq1_err * dq1_err + rtol * dq1 * dq1
    ok = ok & ((dq1 <= dq1_err) | (dq1 * dq1 <= 2.0 * brake * (up1 + up1_err) + sq_err))
    ok = ok & ((dq1 >= -dq1_err) | (dq1 * dq1 <= 2.0 * brake * (lo1 + lo1_err) + sq_err))
    return ok


def is_safe(a, q, dq, p: JointParams, dt: float, *, w_fractions=(-1.0, 1.0), n_t: int = 9,
            rtol: float = TIGHT_RTOL) -> np.ndarray:
    """Whether ``a`` is safe for every disturbance ``w = f * wbar``, ``f`` in ``w_fractions``."""
    ok = None
    for f in w_fractions:
        s = step_is_safe(a, q, dq, f * p.wbar, p, dt, n_t=n_t, rtol=rtol)
        ok = s if ok is None else ok & s
    return ok


def is_safe_naive(a, q, dq, p: JointParams, dt: float, rtol: float = TIGHT_RTOL) -> np.ndarray:
    """The one-step (naive, paper eq. 2) notion of safety without disturbance: ``|a| <= ddq_max``,
    ``q1`` within the position limits and ``|dq1| <= dq_max`` at the end of the step only."""
    a = np.asarray(a, dtype=np.float64)
    lin, quad = dt * dq, 0.5 * dt * dt * a
    room_up, room_lo = p.q_max - q, q - p.q_min
    slack = rtol * (np.abs(lin) + np.abs(quad))
    dq1 = dq + dt * a
    dq1_err = rtol * (np.abs(dq) + np.abs(dt * a))
    return ((np.abs(a) <= p.ddq_max * (1.0 + rtol)) & (room_up - (lin + quad) >= -rtol * np.abs(room_up) - slack)
            & (room_lo + (lin + quad) >= -rtol * np.abs(room_lo) - slack)
            & (np.abs(dq1) <= p.dq_max * (1.0 + rtol) + dq1_err))


@dataclass(frozen=True)
class SafeInterval:
    """Brute-force safe set of each of ``S`` joint-states (all arrays ``(S,)``).

    ``lower``/``upper``: ends of the safe interval, rad/s² (NaN where ``empty``); ``empty``: no safe
    command was found; ``one_interval``: the safe grid points form one contiguous run (True where
    fewer than two grid points are safe); ``grid_count``: number of safe grid points.
    """

    lower: np.ndarray
    upper: np.ndarray
    empty: np.ndarray
    one_interval: np.ndarray
    grid_count: np.ndarray


def safe_interval(q, dq, p: JointParams, dt: float, *, safe_fn=None, n_grid: int = 401, n_bisect: int = 56,
                  seeds=(), chunk: int = 2048) -> SafeInterval:
    """Scan ``a`` on ``n_grid`` points of ``[-ddq_max, ddq_max]``, then bisect both ends.

    ``q``, ``dq``: ``(S,)``; ``p``: fields ``(S,)``. ``safe_fn(a, q, dq, p, dt)`` decides safety
    (default :func:`is_safe`). ``seeds``: extra candidate commands (arrays ``(S,)``), tried only
    where no grid point is safe, so that very thin safe sets are still located. Both ends are
    bisected ``n_bisect`` times (the bracket is at most ``2 ddq_max`` wide, so 56 halvings reach
    the float resolution); the returned ends are on the safe side.
    """
    if safe_fn is None:
        safe_fn = is_safe
    q = np.asarray(q, dtype=np.float64)
    dq = np.asarray(dq, dtype=np.float64)
    S = q.shape[0]
    unit = np.linspace(-1.0, 1.0, n_grid)
    first = np.zeros(S, dtype=np.int64)
    last = np.zeros(S, dtype=np.int64)
    count = np.zeros(S, dtype=np.int64)
    for start in range(0, S, chunk):
        sl = slice(start, start + chunk)
        pc = p.take(sl)
        grid = pc.ddq_max[:, None] * unit[None, :]
        grid[:, 0], grid[:, -1] = -pc.ddq_max, pc.ddq_max
        pc2 = JointParams(*(getattr(pc, f)[:, None] for f in ("q_min", "q_max", "dq_max", "ddq_max", "wbar")))
        ok = safe_fn(grid, q[sl, None], dq[sl, None], pc2, dt)
        count[sl] = ok.sum(axis=1)
        first[sl] = np.argmax(ok, axis=1)
        last[sl] = n_grid - 1 - np.argmax(ok[:, ::-1], axis=1)
    have_grid = count > 0
    one_interval = ~have_grid | (count == last - first + 1)

    ddq = p.ddq_max

    def grid_point(k):
        x = ddq * unit[np.clip(k, 0, n_grid - 1)]
        x = np.where(k <= 0, -ddq, x)
        return np.where(k >= n_grid - 1, ddq, x)

    anchor = np.where(have_grid, grid_point(first), np.nan)
    anchor_hi = np.where(have_grid, grid_point(last), np.nan)
    for seed in seeds:
        seed = np.clip(np.asarray(seed, dtype=np.float64), -ddq, ddq)
        use = ~have_grid & np.isnan(anchor) & safe_fn(seed, q, dq, p, dt)
        anchor = np.where(use, seed, anchor)
        anchor_hi = np.where(use, seed, anchor_hi)
    empty = np.isnan(anchor)

    # Lower end: bracket [unsafe, safe]; an anchor at -ddq_max is the end itself.
    lo_in = np.where(empty, 0.0, anchor)
    lo_out = np.where(have_grid, grid_point(first - 1), -ddq)
    lo_at_box = lo_in <= -ddq
    hi_in = np.where(empty, 0.0, anchor_hi)
    hi_out = np.where(have_grid, grid_point(last + 1), ddq)
    hi_at_box = hi_in >= ddq
    for _ in range(n_bisect):
        mid = 0.5 * (lo_in + lo_out)
        s = safe_fn(mid, q, dq, p, dt)
        lo_in, lo_out = np.where(s, mid, lo_in), np.where(s, lo_out, mid)
        mid = 0.5 * (hi_in + hi_out)
        s = safe_fn(mid, q, dq, p, dt)
        hi_in, hi_out = np.where(s, mid, hi_in), np.where(s, hi_out, mid)
    lower = np.where(lo_at_box, -ddq, lo_in)
    upper = np.where(hi_at_box, ddq, hi_in)
    lower = np.where(empty, np.nan, lower)
    upper = np.where(empty, np.nan, upper)
    return SafeInterval(lower, upper, empty, one_interval, count)


def sample_states(limits, wbar, dt: float, rng: np.random.Generator, size: int):
    """``(q, dq)``, each ``(size, n)``: a mix of states uniform in the box and states on or near the
    robust kernel boundary, at the position limits and at the velocity limits.

    Every joint column is drawn independently; ``wbar`` (scalar or ``(n,)``) sets the kernel's
    braking capability ``A = ddq_max - wbar``; ``dt`` (s) places the states reached after a few
    steps of full acceleration. Some samples fall just outside the kernel (rounding
    on the boundary): callers filter with ``is_viable``.
    """
    n = limits.n
    wbar = np.broadcast_to(np.asarray(wbar, dtype=np.float64), (n,))
    q = np.empty((size, n))
    dq = np.empty((size, n))
    rel_choices = np.array([0.0, 1e-15, 1e-12, 1e-9, 1e-6, 1e-4, 1e-2, 0.1])
    for j in range(n):
        lo, hi = limits.q_min[j], limits.q_max[j]
        rng_q = hi - lo
        vmax, A = limits.dq_max[j], limits.ddq_max[j] - wbar[j]

        def v_up(x, hi=hi, A=A, vmax=vmax):
            return np.minimum(vmax, np.sqrt(2.0 * A * np.maximum(hi - x, 0.0)))

        def v_lo(x, lo=lo, A=A, vmax=vmax):
            return np.minimum(vmax, np.sqrt(2.0 * A * np.maximum(x - lo, 0.0)))

        family = rng.integers(0, 8, size)
        u = rng.uniform(0.0, 1.0, size)
        rel = rng.choice(rel_choices, size)
        near = rng_q * 10.0 ** rng.uniform(-14.0, -1.0, size)  # tiny distances to a limit
        qj = lo + u * rng_q
        dqj = rng.uniform(-vmax, vmax, size)  # family 0: uniform in the box
        # 1, 2: on/just inside the upper / lower kernel boundary, anywhere in the range
        m = family == 1
        dqj[m] = v_up(qj[m]) * (1.0 - rel[m])
        m = family == 2
        dqj[m] = -v_lo(qj[m]) * (1.0 - rel[m])
        # 3, 4: very close to q_max / q_min, on the boundary or uniform in the viable velocities
        for fam, sign in ((3, 1.0), (4, -1.0)):
            m = family == fam
            qj[m] = hi - near[m] if sign > 0 else lo + near[m]
            top, bot = v_up(qj[m]), -v_lo(qj[m])
            on_boundary = rng.uniform(size=m.sum()) < 0.5
            inner = bot + rng.uniform(size=m.sum()) * (top - bot)
            edge = (top if sign > 0 else bot) * (1.0 - rel[m])
            dqj[m] = np.where(on_boundary, edge, inner)
        # 5: exactly at a limit, at rest or moving away from it
        m = family == 5
        at_max = rng.uniform(size=m.sum()) < 0.5
        qj[m] = np.where(at_max, hi, lo)
        away = rng.choice([0.0, 0.0, 1e-9, 0.5, 1.0], m.sum())
        dqj[m] = np.where(at_max, -away * v_lo(np.full(m.sum(), hi)), away * v_up(np.full(m.sum(), lo)))
        # 6: at the velocity limit where the kernel allows it (the corner included)
        m = family == 6
        reach = vmax * vmax / (2.0 * A)
        if rng_q > 2.0 * reach:
            qj[m] = lo + reach + u[m] * (rng_q - 2.0 * reach)
            corner = rng.uniform(size=m.sum()) < 0.2
            qj[m] = np.where(corner, hi - reach, qj[m])
            dqj[m] = vmax * (1.0 - rel[m])
        else:
            dqj[m] = v_up(qj[m]) * (1.0 - rel[m])
        # 7: states reached from rest at a limit by full acceleration towards the other side with
        # the disturbance helping (the worst case of the discrete-time analysis, paper Sec. III-B)
        m = family == 7
        k = rng.integers(1, 4, m.sum())
        tk = k * dt
        g = limits.ddq_max[j] + wbar[j]
        at_max = rng.uniform(size=m.sum()) < 0.5
        dist = np.minimum(0.5 * g * tk * tk, rng_q)
        speed = np.minimum(g * tk, vmax)
        qj[m] = np.where(at_max, hi - dist, lo + dist)
        dqj[m] = np.where(at_max, -speed, speed)
        q[:, j] = qj
        dq[:, j] = dqj
    return q, dq



# Reference limit sets shared by the tests: name -> (JointLimits arguments, dt in s).
PAPER_JOINT = dict(q_min=-2.0, q_max=2.0, dq_max=5.0, ddq_max=10.0)
PAPER_DT = 0.1
BAXTER_ARM = dict(
    q_min=[-1.7016, -2.147, -3.0541, -0.05, -3.059, -1.5707, -3.059],
    q_max=[1.7016, 1.047, 3.0541, 2.618, 3.059, 2.094, 3.059],
    dq_max=[2.0, 2.0, 2.0, 2.0, 4.0, 4.0, 4.0],
    ddq_max=[12.0, 2.0, 30.0, 30.0, 30.0, 30.0, 30.0],
)
BAXTER_DT = 0.05
LIMIT_SETS = {
    "paper": (PAPER_JOINT, PAPER_DT),  # max_wbar set by alpha <= 1/3
    "baxter": (BAXTER_ARM, BAXTER_DT),
    # 1e-3 rad of range: the position range sets max_wbar (alpha_1 binds)
    "tiny_range": (dict(q_min=1.0, q_max=1.001, dq_max=1.0, ddq_max=10.0), 0.008),
    "huge_range": (dict(q_min=-500.0, q_max=500.0, dq_max=5.0, ddq_max=10.0), 0.1),
    # dq_max close to dt * ddq_max: the velocity limit sets max_wbar (alpha_3 binds)
    "slow_joint": (dict(q_min=-2.0, q_max=2.0, dq_max=1.2, ddq_max=10.0), 0.1),
    "dt_1e-4": (PAPER_JOINT, 1e-4),
    "dt_0.5": (dict(q_min=-2.0, q_max=2.0, dq_max=5.0, ddq_max=4.0), 0.5),
}
