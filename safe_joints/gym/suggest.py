"""What limits can my robot hold? :func:`suggest_limits`.

Given the velocity limits a robot should run at (a datasheet's), the largest ones its model's
actuators can hold (:func:`~safe_joints.engine.holding.holdable_dq_max`), the acceleration limits
they then deliver (capped like an env's estimate) and the
largest disturbance bound those limits admit (:func:`~safe_joints.max_wbar`), per joint, with the
reason where a velocity limit had to come down, and the position range in which a servo's clipped
target still gives every torque those limits may ask for (:func:`~safe_joints.engine.capacity.held_range`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import gymnasium as gym
import numpy as np
import numpy.typing as npt

from ..core.checks import as_per_joint
from ..core.errors import LimitsError
from ..core.limits import JointLimits
from ..core.viability import max_wbar
from ..engine.capacity import HeldRange, held_range
from ..engine.holding import holdable_dq_max
from ..engine.selection import select_joints
from .env_limits import declared_joints

__all__ = ["SuggestedLimits", "suggest_limits"]

VELOCITY_CAP = 0.75  # ddq_max <= 0.75 dq_max / dt, so that max_wbar's alpha_3 admits wbar up to ddq_max / 3
# Of the reserve (what the velocity limit leaves to accelerate with), the share of each torque limit the
# ddq_max leaves unused for the states the search misses. 10 %: this search (256 samples, 2 x 40 moves per
# row) is lighter than the envs' torque check (2,000 samples, 8 x 300), which finds states of Menagerie's
# FR3 needing 0.6 % more than a 5 % share would leave, i.e. 100.6 % of a torque limit.
SEARCH_RESERVE = 0.10


@dataclass(frozen=True, eq=False)
class SuggestedLimits:
    """The result of :func:`suggest_limits`; arrays ``(n,)`` in the order of ``names``.

    Attributes:
        names: the joints.
        dq_max: rad/s, the given velocity limits where the actuators hold them, else the largest
            they hold (rounded down to two significant digits).
        ddq_max: rad/s², what the torque limits deliver with ``|dq| <= dq_max``, 10 % of each (or the
            reserve, if smaller) kept free for states the search misses (:data:`SEARCH_RESERVE`; a joint
            whose velocity the reserve binds accelerates with about the rest of its reserve), all joints
            accelerating at once (as in the torque check of ``envs``), at the sampled states and the
            worst ones a local search finds from them, at most ``0.75 dq_max / dt``; 0 where a joint
            cannot hold any velocity.
        q_min, q_max: rad, the positions the bounds keep each joint in: its range, narrowed where its
            servo's target range (``ctrlrange``) cannot give the torques these limits may ask for
            near the end of it (``held.narrowed``); ``-inf``/``inf`` for a continuous joint.
        held: the :class:`~safe_joints.engine.capacity.HeldRange` behind ``q_min``/``q_max`` (None
            where a joint cannot hold any velocity).
        max_wbar: rad/s², the largest disturbance bound these limits admit at the env's ``dt``.
        reason: ``"force limit"`` where the given ``dq_max`` holds (the torque limit then sets
            ``ddq_max``), else what keeps the velocity down: ``"damping"``, ``"gravity"`` or ``"Coriolis"``.
        given: rad/s, the velocity limits asked for.
        damping: N m s/rad, each joint's damping; torque_limit: N m, its actuator's torque limit.
        dt: s, the env's control period; reserve: the share of each torque limit kept free at ``dq_max``.
        rest_load: N m, the largest torque each joint needs at rest (gravity, springs, friction) over the
            samples: a joint whose ``dq_max`` is 0 because it exceeds ``(1 - reserve) torque_limit``
            cannot hold itself at any velocity.
    """

    names: tuple[str, ...]
    dq_max: np.ndarray
    ddq_max: np.ndarray
    max_wbar: np.ndarray
    reason: tuple[str, ...]
    given: np.ndarray
    damping: np.ndarray
    torque_limit: np.ndarray
    dt: float
    reserve: float
    q_min: np.ndarray
    q_max: np.ndarray
    held: HeldRange | None
    rest_load: np.ndarray | None = None

    @property
    def lowered(self) -> np.ndarray:
        """Indices of the joints whose velocity limit had to come down."""
        return np.flatnonzero(self.dq_max < self.given)

    def explain(self, j: int) -> str:
        """Why joint ``j``'s velocity limit is what it is, with the numbers."""
        name, v = self.names[j], self.dq_max[j]
        held = ""
        if self.held is not None and self.held.narrowed[j]:
            held = (f"; its servo's target range keeps it in [{self.q_min[j]:.4g}, {self.q_max[j]:.4g}] rad, where "
                    f"the target can still ask for {self.held.need_low[j]:.4g} to {self.held.need_high[j]:.4g} N·m")
        if v == 0 and self.rest_load is not None and self.rest_load[j] > (1.0 - self.reserve) * self.torque_limit[j]:
            tau = self.torque_limit[j]
            return (f"{name} cannot hold itself even at rest with {self.reserve:.0%} of its torque left to accelerate: "
                    f"gravity and friction need up to {self.rest_load[j]:.4g} of its ±{tau:.4g} N·m; pass "
                    f"reserve < {max(0.0, (tau - self.rest_load[j]) / tau):.3f} (or a larger torque limit)")
        if j not in self.lowered:
            return (f"{name} holds dq_max = {v:.4g} rad/s (ddq_max {self.ddq_max[j]:.4g} rad/s², set by the force "
                    f"limit){held}")
        return (f"with damping {self.damping[j]:.4g} N·m·s/rad and torque limit ±{self.torque_limit[j]:.4g} N·m, "
                f"{name} can hold at most dq_max = {v:.2g} rad/s with {self.reserve:.0%} of its torque left to "
                f"accelerate (bound by {self.reason[j]}); pass dq_max <= {v:.2g}{held}")

    def refusal(self) -> str:
        """The message of a refusal of the given limits: ``"dq_max must be ... Got: ..."``, naming every
        joint whose limit had to come down."""
        parts = "; ".join(self.explain(int(j)) for j in self.lowered)
        got = ", ".join(f"{self.names[int(j)]}: {self.given[int(j)]:.4g}" for j in self.lowered)
        return f"dq_max must be at most what the actuators can hold: {parts}. Got: dq_max {got} rad/s"


def _round_down(x: np.ndarray) -> np.ndarray:
    """``x`` (``>= 0``) rounded down to two significant digits, as the decimals a message prints."""
    out = np.zeros_like(x)
    for j, v in enumerate(x):
        if v > 0:
            digits = 1 - int(np.floor(np.log10(v)))  # decimals that keep two significant digits
            out[j] = round(np.floor(v * 10.0**digits) / 10.0**digits, digits)
    return out


def suggest_limits(env: gym.Env, dq_max: npt.ArrayLike | None = None, *, joints: Sequence[str] | None = None,
                   torque_limits: npt.ArrayLike | None = None, reserve: float = 0.25, samples: int = 256,
                   seed: int = 0) -> SuggestedLimits:
    """The largest limits the actuators of ``env``'s joints can hold, up to the velocity limits ``dq_max``.

    Args:
        env: a Gymnasium MuJoCo env (any wrappers around it).
        dq_max: rad/s, scalar or ``(n,)``: the velocity limits wanted (a datasheet's); default
            ``env.unwrapped.joint_limits.dq_max``.
        joints: the joints (default: those the env declares, else every actuated hinge/slide joint),
            as for :class:`~safe_joints.SafeJointsWrapper`.
        torque_limits: N m, the actuators' torque limits where the model has none (see the wrapper).
        reserve: the fraction of each torque limit left free at the velocity limit: what is left to
            accelerate and brake with (of it, ``min(reserve, 0.1)`` of the torque limit stays unused for
            states the search misses: with the default, a quarter, a joint whose velocity the reserve
            binds accelerates with about 15 % of its torque limit; a velocity limit at which a joint
            keeps nothing would leave it none).
        samples, seed: the sampled states (:func:`~safe_joints.engine.holding.holdable_dq_max`).

    Returns:
        :class:`SuggestedLimits`; ``.refusal()`` says, with the numbers, what to pass.

    Raises:
        UnsupportedEnvError: an actuator without a torque limit (pass ``torque_limits``), or one the
            wrapper cannot control.
        LimitsError: ``dq_max`` missing, not finite or not positive, or a servo whose ``ctrlrange`` leaves
            no position where it gives the torques the limits found may ask for.
    """
    unwrapped = env.unwrapped
    model = unwrapped.model
    sel = select_joints(model, declared_joints(env) if joints is None else joints, torque_limits=torque_limits)
    if dq_max is None:
        provided = getattr(unwrapped, "joint_limits", None)
        if provided is None:
            raise LimitsError("dq_max must be given (rad/s, scalar or per joint) when the env provides no "
                              "joint_limits. Got: None")
        dq_max = JointLimits(-1.0, 1.0, provided.dq_max, 1.0).dq_max  # (validated) the env's own
    given = as_per_joint("dq_max", dq_max, sel.n)
    bad = np.flatnonzero(~(np.isfinite(given) & (given > 0)))
    if bad.size:
        raise LimitsError(f"dq_max must be finite and positive. Got: {given[int(bad[0])]} at joint {int(bad[0])}")
    held = holdable_dq_max(model, sel, given, reserve=reserve, samples=samples, seed=seed)
    dq = np.where(held.held, given, _round_down(held.dq_max))
    dt = float(unwrapped.dt)
    ddq = np.zeros(sel.n)
    wbar = np.zeros(sel.n)
    q_min, q_max = np.where(sel.limited, sel.q_low, -np.inf), np.where(sel.limited, sel.q_high, np.inf)
    positions = None
    if np.all(dq > 0):
        kept = min(float(reserve), SEARCH_RESERVE) * held.torque_limit  # (the rest of the reserve accelerates)
        ddq = np.minimum(held.states.deliverable(dq, kept), VELOCITY_CAP * dq / dt)
    if np.all(ddq > 0):  # (else, zeros where dq is, nothing to hold: the reasons say why)
        positions = held_range(model, sel, dq, ddq, samples=samples, seed=seed)
        q_min, q_max = positions.q_low, positions.q_high
        wbar = max_wbar(JointLimits(q_min, q_max, dq, ddq), dt)
    reason = tuple(r if r else "force limit" for r in held.reason)
    return SuggestedLimits(sel.names, dq, ddq, wbar, reason, given, held.damping, held.torque_limit, dt,
                           float(reserve), q_min, q_max, positions, held.rest_load)
