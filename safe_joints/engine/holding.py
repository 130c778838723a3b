"""Which velocity limits the controlled joints' actuators can hold: :func:`holdable_dq_max`.

A joint moving at its velocity limit needs torque just to keep its velocity: against its damping
(``dof_damping dq``; a servo's ``kv dq`` its target makes up for, inside
:func:`~safe_joints.engine.capacity.held_range`), gravity and
the Coriolis and centrifugal forces, plus its ``frictionloss``. Where that alone reaches the
torque limit, no acceleration is left to brake with, and no ``ddq_max`` can be delivered: the
velocity limit itself must come down. :func:`holdable_dq_max` finds, per joint, the largest
fraction of the given ``dq_max`` at which it keeps a reserve at every sampled state and at the worst
states a local search finds near them.
"""

from __future__ import annotations

from typing import NamedTuple

import mujoco
import numpy as np
import numpy.typing as npt

from ..core.errors import UnsupportedEnvError
from .actuators import torque_limit
from .capacity import SampledStates, Terms
from .dynamics import common_scale
from .selection import JointSelection

__all__ = ["Holding", "holdable_dq_max"]

_SHRINK = 0.9  # ratio of the tested velocity scales: 1, 0.9, 0.81, ...
_SCALES = 60  # down to 0.9^59 = 0.2 % of the given dq_max
_ROUNDS = 3  # searches for failing states near the worst samples, each followed by the scales again


def _require_torque_limits(sel: JointSelection, purpose: str) -> np.ndarray:
    """The controlled joints' :func:`~safe_joints.engine.actuators.torque_limit` (N m, ``(n,)``);
    :class:`~safe_joints.UnsupportedEnvError` naming ``torque_limits=`` where one has none."""
    limits = torque_limit(sel.actuators)
    unlimited = np.flatnonzero(~np.isfinite(limits))
    if unlimited.size:
        raise UnsupportedEnvError(
            f"the actuator of joint {sel.names[int(unlimited[0])]!r} must have a torque limit to {purpose}: "
            "it has none in the model (actuator forcerange or joint actuatorfrcrange); pass torque_limits=[...] "
            "(N m per joint, e.g. the datasheet's). Got: torque limit inf")
    return limits


class Holding(NamedTuple):
    """What :func:`holdable_dq_max` found, arrays ``(n,)`` in the selection's order.

    Attributes:
        dq_max: rad/s: the given ``dq_max`` where the actuators hold it, else the largest velocity
            limit they hold (all joints at their returned limits together).
        held: whether the given ``dq_max`` holds.
        reason: per joint ``""`` where it holds, else what takes most of the torque at the worst
            state just above the returned limit: ``"damping"``, ``"gravity"`` or ``"Coriolis"``.
        damping: N m s/rad, the joint's damping (``dof_damping`` plus the actuator's ``damping gear²``).
        torque_limit: N m, the actuator's torque limit
            (:func:`~safe_joints.engine.actuators.torque_limit`).
        states: the sampled states (``states.deliverable(dq_max, floor)``: the accelerations the
            torque limits deliver there).
        rest_load: N m, the largest ``|load| + frictionloss`` at rest over the samples (gravity, springs):
            above ``(1 - reserve) torque_limit`` the joint cannot hold itself at any velocity.
    """

    dq_max: np.ndarray
    held: np.ndarray
    reason: tuple[str, ...]
    damping: np.ndarray
    torque_limit: np.ndarray
    states: _States
    rest_load: np.ndarray


class _States(SampledStates):
    """The sampled states (:class:`~safe_joints.engine.capacity.SampledStates`) and what the torque
    limits leave at them."""

    def __init__(self, model: mujoco.MjModel, sel: JointSelection, samples: int, seed: int) -> None:
        super().__init__(model, sel, samples, seed)
        self.tau = torque_limit(sel.actuators)

    def spare(self, dq: np.ndarray, k: int) -> np.ndarray:
        """``(n,)`` N m: the torque left of each torque limit at sample ``k`` with velocities ``dq``
        (rad/s, ``(n,)``) once the load and ``frictionloss`` are paid: ``tau - |load| - frictionloss``, the
        friction of the uncontrolled tree dofs included as the estimate of ddq_max counts it
        (:mod:`safe_joints.engine.dynamics`: ``|K| frictionloss_tree``)."""
        t = self.terms(self.q[k], dq)
        self.inertia = t.inertia
        return self._spare(t)

    def _spare(self, t: Terms) -> np.ndarray:
        return self.tau - np.abs(t.load) - t.friction

    def deliverable(self, dq_max: np.ndarray, floor: np.ndarray, *, starts: int = 2, steps: int = 40) -> np.ndarray:
        """rad/s², ``(n,)``: ``t tau / S_jj`` (``S`` the inertia the joints feel at the first sample)
        with the largest ``t`` for which ``|S| (t tau / S_jj)`` fits in every row's spare at every
        sample with ``dq = u dq_max``: all joints accelerating at once, as in the torque check. Random
        samples alone miss a 7-DoF arm's worst states by several percent of the torque limit, so each
        row's ``starts`` worst samples (at the acceleration found) are climbed further
        (:meth:`~safe_joints.engine.capacity.SampledStates.climb`, ``steps`` moves) and the states
        found join the samples before ``t`` is taken again."""
        spares, mats = [], []
        for k in range(self.q.shape[0]):
            spares.append(self.spare(self.u[k] * dq_max, k) - floor)
            mats.append(np.abs(self.inertia))
        scale, shape = common_scale(np.array(mats), np.array(spares), self.tau)
        accel = max(0.0, scale) * shape
        excess = np.array(mats) @ accel - np.array(spares)
        for i in range(self.sel.n):
            def score(t: Terms, i: int = i) -> float:
                return float(np.abs(t.inertia[i]) @ accel - (self._spare(t)[i] - floor[i]))

            for k in np.argsort(excess[:, i])[-starts:]:
                q, u, _ = self.climb(score, self.q[k], self.u[k], dq_max, steps)
                t = self.terms(q, u * dq_max)
                spares.append(self._spare(t) - floor)
                mats.append(np.abs(t.inertia))
        scale, shape = common_scale(np.array(mats), np.array(spares), self.tau)
        return max(0.0, scale) * shape

    def add_failing(self, dq_max: np.ndarray, floor: np.ndarray, joints: np.ndarray, *, starts: int = 2,
                    steps: int = 40) -> bool:
        """Climb the drift (``|load| + frictionloss - (tau - floor)``) of each joint of ``joints`` (a mask)
        from its ``starts`` worst samples at ``dq = u dq_max`` (:meth:`climb`, ``steps`` moves); the states
        found where the joint does not hold join the samples. Whether any did."""
        values = np.array([self.spare(self.u[k] * dq_max, k) - floor for k in range(self.q.shape[0])])
        found = []
        for j in np.flatnonzero(joints):
            def score(t: Terms, j: int = int(j)) -> float:
                return float(floor[j] - self._spare(t)[j])

            for k in np.argsort(values[:, j])[:starts]:
                q, u, best = self.climb(score, self.q[k], self.u[k], dq_max, steps)
                if best > 0.0:
                    found.append((q, u))
        if found:
            self.q = np.vstack([self.q, [f[0] for f in found]])
            self.u = np.vstack([self.u, [f[1] for f in found]])
        return bool(found)

    def worst(self, dq_max: np.ndarray, floor: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per joint the smallest ``spare - floor`` over the samples at ``dq = u dq_max``, and its sample."""
        values = np.array([self.spare(self.u[k] * dq_max, k) - floor for k in range(self.q.shape[0])])
        return values.min(axis=0), values.argmin(axis=0)

    def reason(self, j: int, k: int, dq_max: np.ndarray, damping: np.ndarray) -> str:
        """What loads joint ``j`` most at sample ``k`` with ``dq = u dq_max``."""
        m, d, sel = self.model, self.data, self.sel
        dq = self.u[k] * dq_max
        d.qpos[:], d.qvel[:] = m.qpos0, 0.0
        d.qpos[sel.qpos_adr] = self.q[k]
        mujoco.mj_forward(m, d)
        gravity = d.qfrc_bias[sel.dof_adr[j]]
        d.qvel[sel.dof_adr] = dq
        mujoco.mj_forward(m, d)
        coriolis = d.qfrc_bias[sel.dof_adr[j]] - gravity
        parts = {"damping": abs(damping[j] * dq[j]), "gravity": abs(gravity), "Coriolis": abs(coriolis)}
        return max(parts, key=parts.get)


def _scales(states: _States, dq_max: np.ndarray, floor: np.ndarray) -> tuple[np.ndarray, ...]:
    """``(scale, worst_at, fail_scale, alone)`` of :func:`holdable_dq_max` on the states as they are."""
    n = dq_max.shape[0]
    scale = np.full(n, np.nan)
    previous = None  # the worst spare at the previous (larger) scale
    worst_at = np.zeros(n, dtype=np.intp)
    fail_scale = np.ones(n)
    for i in range(_SCALES):
        s = _SHRINK ** i
        worst, where = states.worst(s * dq_max, floor)
        newly = np.isnan(scale) & (worst >= 0.0)
        for j in np.flatnonzero(newly):
            if i == 0:
                scale[j] = 1.0
            else:  # interpolate between the failing s / _SHRINK and this holding s
                t = worst[j] / (worst[j] - previous[j])
                scale[j] = s + t * (s / _SHRINK - s)
        failing = np.isnan(scale)
        worst_at[failing], fail_scale[failing] = where[failing], s
        previous = worst
        if not failing.any():
            break
    scale = np.where(np.isnan(scale), 0.0, scale)
    alone = scale >= 1.0
    # a joint that cannot hold itself at rest (gravity alone beyond its limit less the reserve) gets 0
    # whatever the others do: slowing them cannot help it, so it does not hold them down
    rest, _ = states.worst(np.zeros_like(dq_max), floor)
    judged = ~((scale == 0.0) & (rest < 0.0))
    for attempt in range(_SCALES):  # together: every row at every sample
        worst, _ = states.worst(scale * dq_max, floor)
        if np.all(worst[judged] >= 0.0):
            break
        # first the lowered joints alone; then all (a fast joint's Coriolis forces load the others)
        scale = np.where(alone & (attempt < 10), scale, _SHRINK * scale)
    return scale, worst_at, fail_scale, alone


def holdable_dq_max(model: mujoco.MjModel, sel: JointSelection, dq_max: npt.ArrayLike, *, reserve: float = 0.05,
                    samples: int = 256, seed: int = 0) -> Holding:
    """The largest velocity limits, up to ``dq_max`` (rad/s, scalar or ``(n,)``), that the actuators of
    ``sel``'s joints can hold with ``reserve`` (a fraction of each torque limit) to spare.

    At ``samples`` states (:class:`_States`) with velocities ``dq = u s dq_max`` the actuator's torque
    limit (:func:`~safe_joints.engine.actuators.torque_limit`) must hold the load (bias, passive and
    tree forces: the torque of zero acceleration) and the joint's ``frictionloss`` with ``reserve``
    times the limit to spare: ``|load| + frictionloss <= (1 - reserve) tau``, the drift criterion of
    the torque check of ``envs``. A servo's target range is not counted here: the bounds keep a servo
    joint where its target range gives the torque (:func:`~safe_joints.engine.capacity.held_range`). For each
    joint the largest ``s`` of the scales ``1, 0.9, 0.81, ...`` at which its row holds, refined by
    linear interpolation of the worst spare to the next failing scale; the joints' limits are then
    checked together, and lowered together by 10 % steps until they hold (a joint's row depends on
    the others' velocities through the Coriolis forces). Random samples miss the worst states, so each
    joint's worst samples at the limits found are then climbed (:meth:`_States.add_failing`); where
    that finds a state at which a joint does not hold, it joins the samples and the limits are found
    again (at most three times). A joint that cannot hold itself even at rest gets 0 and is left out of
    the joints' check together (slowing the others cannot help it). Raises
    :class:`~safe_joints.UnsupportedEnvError` for an actuator without a torque limit.
    """
    tau = _require_torque_limits(sel, "find the velocities it can hold")
    n = sel.n
    dq_max = np.broadcast_to(np.asarray(dq_max, dtype=np.float64), (n,)).copy()
    states = _States(model, sel, samples, seed)
    floor = reserve * tau
    gear = sel.actuators.gear
    damping = model.dof_damping[sel.dof_adr] + model.actuator_damping[sel.actuator_ids] * gear * gear
    scale, worst_at, fail_scale, alone = _scales(states, dq_max, floor)
    for _ in range(_ROUNDS):  # until a search near the worst samples finds no state that fails
        if not states.add_failing(scale * dq_max, floor, scale > 0):
            break
        scale, worst_at, fail_scale, alone = _scales(states, dq_max, floor)
    held = scale >= 1.0
    reasons = tuple("" if held[j] else "Coriolis" if alone[j] else
                    states.reason(j, int(worst_at[j]), fail_scale[j] * dq_max, damping) for j in range(n))
    rest, _ = states.worst(np.zeros(n), np.zeros(n))  # the smallest spare at rest
    return Holding(scale * dq_max, held, reasons, damping, tau, states, tau - rest)
