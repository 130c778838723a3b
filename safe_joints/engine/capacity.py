"""The actuators' capacity at the state: where in its range each joint's actuator can give every torque
the bounds may ask for (:func:`held_range`).

At a state ``(q, dq)`` the bounds may ask for any accelerations ``|a| <= ddq_max`` (recovery
included), which the inverse dynamics turns into the actuator torques ``tau = S a + load`` (``S`` the
inertia the controlled joints feel, ``load`` the bias, passive and tree forces:
:func:`~safe_joints.engine.dynamics.state_terms`), up to the ``frictionloss`` it cancels.
:func:`torque_demand` bounds those torques per joint over the whole state set the bounds allow
(positions in the joint range, ``|dq| <= dq_max``, all joints accelerating at once with the worst
signs): :class:`SampledStates`, then a local ascent from the worst of them (:meth:`SampledStates.climb`).
A position servo's target is clipped to its ``ctrlrange``, so the torque it can give depends on the
position (:func:`~safe_joints.engine.actuators.capacity_range`, exact): :func:`held_range` narrows the
range the bounds keep such a joint in to where its actuator covers that demand at every velocity.
docs/theory.md ("The actuators' capacity at the state") derives it and says why it is sound.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import mujoco
import numpy as np
import numpy.typing as npt

from ..core.checks import as_count, as_positive
from ..core.errors import LimitsError, UnsupportedEnvError
from .actuators import capacity_range, implicit_diagonal, torque_limit
from .dynamics import state_terms
from .selection import JointSelection

__all__ = ["HeldRange", "SampledStates", "held_range", "torque_demand"]


class Terms(NamedTuple):
    """The torque terms of the controlled joints at one state (:meth:`SampledStates.terms`), ``(n,)``
    unless stated: ``inertia`` ``(n, n)`` (kg m², the inertia the joints feel), ``load`` (N m, the torque
    of zero acceleration), ``friction`` (N m, the ``frictionloss`` the inverse dynamics may cancel: the
    joint's own and its share of the uncontrolled tree dofs', ``|K| frictionloss_tree``), ``gravcomp``
    (N m, the gravity compensation an ``actuatorgravcomp`` joint's actuator applies on top of its force)."""

    inertia: np.ndarray
    load: np.ndarray
    friction: np.ndarray
    gravcomp: np.ndarray


class SampledStates:
    """States of the controlled joints (the other dofs at ``qpos0`` and at rest): positions over the whole
    range (a random corner of it for one sample in three; ``[-pi, pi]`` for a continuous joint), velocity
    directions ``u`` in ``[-1, 1]^n`` (a vertex for every other sample, where Coriolis and centrifugal
    forces are largest); a state's velocity is ``u dq_max``."""

    def __init__(self, model: mujoco.MjModel, sel: JointSelection, samples: int, seed: int) -> None:
        rng = np.random.default_rng(seed)
        self.low = np.where(sel.limited, sel.q_low, -np.pi)
        self.high = np.where(sel.limited, sel.q_high, np.pi)
        self.q = np.empty((samples, sel.n))
        self.u = np.empty((samples, sel.n))
        for k in range(samples):
            corner = np.where(rng.random(sel.n) < 0.5, self.low, self.high)
            self.q[k] = corner if k % 3 == 2 else rng.uniform(self.low, self.high)
            self.u[k] = rng.choice([-1.0, 1.0], sel.n) if k % 2 else rng.uniform(-1.0, 1.0, sel.n)
        self.rng = rng  # (the local searches go on with the same stream: reproducible per seed)
        self.model, self.sel, self.data = model, sel, mujoco.MjData(model)
        self.implicit = implicit_diagonal(model)
        self.full = np.zeros((model.nv, model.nv))

    def terms(self, q: np.ndarray, dq: np.ndarray) -> Terms:
        """The :class:`Terms` at positions ``q`` (rad) and velocities ``dq`` (rad/s), ``(n,)`` each."""
        m, d, sel = self.model, self.data, self.sel
        d.qpos[:], d.qvel[:] = m.qpos0, 0.0
        d.qpos[sel.qpos_adr], d.qvel[sel.dof_adr] = q, dq
        inertia, coupling, load, _ = state_terms(m, d, sel, self.implicit, self.full)
        friction = m.dof_frictionloss[sel.dof_adr] + np.abs(coupling) @ m.dof_frictionloss[sel.tree_dofs]
        return Terms(inertia, load, friction, sel.actuators.gravcomp * d.qfrc_gravcomp[sel.dof_adr])

    def climb(self, score: Callable[[Terms], float], q: np.ndarray, u: np.ndarray, dq_max: np.ndarray,
              steps: int) -> tuple[np.ndarray, np.ndarray, float]:
        """``(q, u, score)`` of the worst state found by a local ascent of ``score`` from ``(q, u)``:
        ``steps`` Gaussian moves of ``q`` (a tenth of the range, shrinking to 1/200 of it, kept in the
        range), each ``u_j`` flipped with probability ``1/n`` and, every other move, moved by a Gaussian
        step of the same size (kept in ``[-1, 1]``); an improvement is kept."""
        n = q.shape[0]
        best = score(self.terms(q, u * dq_max))
        width = self.high - self.low
        for i in range(steps):
            sigma = 0.1 * 0.05 ** (i / max(1, steps - 1))
            q2 = np.clip(q + self.rng.normal(0.0, sigma, n) * width, self.low, self.high)
            u2 = np.where(self.rng.random(n) < 1.0 / n, -u, u)
            if i % 2:
                u2 = np.clip(u2 + self.rng.normal(0.0, 2.0 * sigma, n), -1.0, 1.0)
            value = score(self.terms(q2, u2 * dq_max))
            if value > best:
                q, u, best = q2, u2, value
        return q, u, best


def _sides(t: Terms, ddq_max: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The smallest and largest torque of each actuator's own force law for any ``|a| <= ddq_max`` at
    the state of ``t``: ``load - gravcomp -+ (|S| ddq_max + friction)``, N m, ``(n,)`` each."""
    reach = np.abs(t.inertia) @ ddq_max + t.friction
    own = t.load - t.gravcomp
    return own - reach, own + reach


def torque_demand(model: mujoco.MjModel, sel: JointSelection, ddq_max: npt.ArrayLike, dq_max: npt.ArrayLike, *,
                  joints: npt.ArrayLike | None = None, samples: int = 256, seed: int = 0, starts: int = 4,
                  steps: int = 40) -> tuple[np.ndarray, np.ndarray]:
    """``(low, high)``, N m, ``(n,)`` each: the smallest and largest torque each controlled joint's
    actuator (its own force law, gravity compensation taken off) may have to give for accelerations
    ``|a| <= ddq_max`` (rad/s², all joints at once) at positions in the joint ranges and velocities
    ``|dq| <= dq_max`` (rad/s).

    The extremes over ``samples`` :class:`SampledStates`; for the joints ``joints`` (indices; default
    all) each side is then searched further: a local ascent of ``steps`` moves
    (:meth:`SampledStates.climb`) from each of its ``starts`` worst samples. A search, not a bound: a
    state between the ones tried can need a little more (the reserve of the torque checks covers it).
    """
    ddq_max = np.broadcast_to(np.asarray(ddq_max, dtype=np.float64), (sel.n,))
    dq_max = np.broadcast_to(np.asarray(dq_max, dtype=np.float64), (sel.n,))
    states = SampledStates(model, sel, samples, seed)
    pairs = [_sides(states.terms(states.q[k], states.u[k] * dq_max), ddq_max) for k in range(samples)]
    lows, highs = np.array([p[0] for p in pairs]), np.array([p[1] for p in pairs])
    low, high = lows.min(axis=0), highs.max(axis=0)
    for j in range(sel.n) if joints is None else np.asarray(joints, dtype=np.intp):
        for side, values in ((0, -lows[:, j]), (1, highs[:, j])):
            sign = 1.0 if side else -1.0

            def score(t: Terms, j: int = int(j), side: int = side, sign: float = sign) -> float:
                return sign * float(_sides(t, ddq_max)[side][j])

            for k in np.argsort(values)[-starts:]:
                _, _, best = states.climb(score, states.q[k], states.u[k], dq_max, steps)
                if side:
                    high[j] = max(high[j], best)
                else:
                    low[j] = min(low[j], -best)
    return low, high


class HeldRange(NamedTuple):
    """What :func:`held_range` found, ``(n,)`` arrays in the selection's order.

    Attributes:
        q_low, q_high: rad (m for slide joints): the positions where the actuator gives every torque
            in ``[need_low, need_high]`` at every ``|dq| <= dq_max``, within the joint's range
            (``-inf``/``inf`` for a continuous joint).
        narrowed: where that is less than the joint's range (the bounds keep the joint inside it).
        need_low, need_high: N m, the torques the range is sized for: the searched demand
            (:func:`torque_demand`) where the torque limit alone would narrow the range, else
            ``-+`` the torque limit (``-+inf`` where there is none), never beyond the torque limit
            (past it the force clamp binds, whatever the position: the torque checks count that).
    """

    q_low: np.ndarray
    q_high: np.ndarray
    narrowed: np.ndarray
    need_low: np.ndarray
    need_high: np.ndarray


def held_range(model: mujoco.MjModel, sel: JointSelection, dq_max: npt.ArrayLike, ddq_max: npt.ArrayLike, *,
               samples: int = 256, seed: int = 0) -> HeldRange:
    """The position range in which each controlled joint's actuator can give every torque the bounds may
    ask for (:class:`HeldRange`), for the limits ``dq_max`` (rad/s) and ``ddq_max`` (rad/s²).

    First exactly, with the torque limits (:func:`~safe_joints.engine.actuators.torque_limit`) as the
    need: a joint whose actuator reaches its whole torque limit everywhere in its range at every
    ``|dq| <= dq_max`` (a motor; a servo whose ``ctrlrange`` reaches far enough beyond the joint's
    range) keeps its range, and nothing is sampled. For the others the need is the searched
    :func:`torque_demand` (``samples``, ``seed``), cut to the torque limit, and the range is where
    :func:`~safe_joints.engine.actuators.capacity_range` covers it.

    Raises:
        ParameterError: ``dq_max``/``ddq_max`` not finite and positive (scalars or ``(n,)``), ``samples``
            not a positive integer.
        LimitsError: no position of some joint's range will do (its servo's ``ctrlrange`` is too
            narrow for these limits); the message says what to change.
        UnsupportedEnvError: a continuous joint whose actuator's torque depends on the position through
            a limited control range (a servo with a ``ctrlrange`` on a joint without a range).
    """
    am, n = sel.actuators, sel.n
    dq_max = as_positive("dq_max", dq_max, n, "rad/s")
    ddq_max = as_positive("ddq_max", ddq_max, n, "rad/s^2")
    samples = as_count("samples", samples)
    tau = torque_limit(am)
    low, high = capacity_range(am, -tau, tau, dq_max)
    need_low, need_high = -tau, tau.copy()
    whole = np.where(sel.limited, (low <= sel.q_low) & (high >= sel.q_high), (low == -np.inf) & (high == np.inf))
    if not whole.all():
        todo = np.flatnonzero(~whole)
        demand_low, demand_high = torque_demand(model, sel, ddq_max, dq_max, joints=todo, samples=samples, seed=seed)
        need_low[todo] = np.maximum(demand_low[todo], -tau[todo])
        need_high[todo] = np.minimum(demand_high[todo], tau[todo])
        low, high = capacity_range(am, need_low, need_high, dq_max)
    # a velocity servo whose target range falls short has no position that will do (capacity_range's
    # (inf, -inf)): a LimitsError below, on a continuous joint too
    short = (low > high) & (am.bias_q == 0.0)
    for j in np.flatnonzero(~sel.limited & ~short & ((low > -np.inf) | (high < np.inf))):
        a = int(sel.actuator_ids[j])
        raise UnsupportedEnvError(
            f"the actuator of the continuous joint {sel.names[j]!r} must reach its torque at every position (no "
            "position-dependent control range; give the joint a range, or the servo no ctrlrange). Got: ctrlrange "
            f"{model.actuator_ctrlrange[a].tolist()}, which gives the torque the bounds need only in "
            f"[{low[j]:.4g}, {high[j]:.4g}]")
    q_low = np.where(sel.limited | short, np.maximum(low, sel.q_low), -np.inf)
    q_high = np.where(sel.limited | short, np.minimum(high, sel.q_high), np.inf)
    for j in np.flatnonzero((sel.limited | short) & (q_low >= q_high)):
        a = int(sel.actuator_ids[j])
        raise LimitsError(
            f"the position range of joint {sel.names[j]!r} must contain positions where its actuator can give "
            f"the torques the bounds may ask for ({need_low[j]:.4g} to {need_high[j]:.4g} N m at |dq| <= "
            f"{dq_max[j]:.4g} rad/s): pass a smaller ddq_max or dq_max, or widen the servo's ctrlrange. Got: "
            f"ctrlrange {model.actuator_ctrlrange[a].tolist()}, joint range "
            + (f"[{sel.q_low[j]:.4g}, {sel.q_high[j]:.4g}]" if sel.limited[j] else "none (continuous)")
            + (", torque reached at no position (its velocity servo's target range)" if short[j] else
               f", torque reached only in [{low[j]:.4g}, {high[j]:.4g}]"))
    narrowed = sel.limited & ((q_low > sel.q_low) | (q_high < sel.q_high))
    return HeldRange(q_low, q_high, narrowed, need_low, need_high)
