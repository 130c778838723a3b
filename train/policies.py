"""A scripted policy that seeks impacts, and the counters of a contact rollout.

:class:`ImpactSeekingPolicy` (the sweep's ``impact`` policy, ``safe-joints sweep --policies impact``)
slams the arm into whatever it can touch at the highest speeds the safety wrapper's bounds allow, from
direction after direction; :class:`ContactTracker` counts, for any policy, the contact onsets on the
controlled joints and how fast the joints were moving into each. Both read the env's ``MjData`` (its
contacts and joint velocities) and act through the wrapper's acceleration actions: ``[-1, 1]`` per entry,
a fraction of ``ddq_max`` that the wrapper clips into its bounds. :class:`ViolationCauses` sorts the
violating steps of a rollout into those the wrapper's ``info`` accounts for and those it does not.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

import envs
from safe_joints import ParameterError, declared_joints, select_joints

__all__ = ["ContactTracker", "ImpactSeekingPolicy", "ViolationCauses"]

STALLED = 0.1  # a direction has stalled when every joint moves below this fraction of its bound ...
STALL_STEPS = 3  # ... after this many steps along it (the bounds reach full speed from rest within 2 on
# BoxWall-v0, DoubleImpact-v0: ddq_max dt is 0.2-0.25 of the bound; Pusher-v5's slow joints take longer)


class ContactTracker:
    """Contact onsets on the kinematic trees of ``env``'s controlled joints (:func:`envs.arm_contacts`),
    step by step.

    Args:
        env: a wrapped or unwrapped Gymnasium MuJoCo env.
        dq_bound: rad/s, ``(n,)``: the velocity the bounds allow each controlled joint (the wrapper's
            ``bound_limits.dq_max``), the scale of :attr:`speeds`.

    Attributes:
        touching: a controlled link touched something at the end of the last step.
        onsets: steps that began without such a contact and ended with one (impacts).
        speeds: per onset, the largest ``|dq_j| / dq_bound_j`` over the controlled joints at the start
            of the step in which the contact began (how fast the arm went into it; 1: at the bound).
    """

    def __init__(self, env: gym.Env, dq_bound: Any) -> None:
        base = env.unwrapped
        self._env, self._data = env, base.data
        names = declared_joints(env)
        self._dofs = select_joints(base.model, None if names is None else list(names)).dof_adr
        self._bound = np.broadcast_to(np.asarray(dq_bound, dtype=np.float64), self._dofs.shape).copy()
        if not (np.all(np.isfinite(self._bound)) and np.all(self._bound > 0)):
            raise ParameterError(f"dq_bound must be positive and finite, rad/s. Got: {dq_bound!r}")
        self.onsets = 0
        self.speeds: list[float] = []
        self.reset()

    def reset(self) -> None:
        """Call after every ``env.reset``: the episode's start state."""
        self.touching = envs.arm_contacts(self._env) > 0
        self._dq = self._data.qvel[self._dofs]  # (a copy: fancy indexing)

    def update(self) -> bool:
        """Call after every ``env.step``; whether the step began a contact."""
        touching = envs.arm_contacts(self._env) > 0
        onset = touching and not self.touching
        if onset:
            self.onsets += 1
            self.speeds.append(float(np.max(np.abs(self._dq) / self._bound)))
        self.touching = touching
        self._dq = self._data.qvel[self._dofs]
        return onset

    @property
    def speed(self) -> float:
        """The largest ``|dq_j| / dq_bound_j`` over the controlled joints now (at the last step's end)."""
        return float(np.max(np.abs(self._dq) / self._bound))


class ImpactSeekingPolicy:
    """Full-speed slams into contact from direction after direction, deterministic given ``rng``.

    A slam drives every entry of a direction ``d`` (each -1, 0 or +1, not all 0) at full acceleration, so
    the wrapper's bounds hold the joints at the velocity they allow until a controlled link touches
    something; then ``press`` steps more along ``d`` (pushing into the contact, harder than the motors can
    hold), ``back`` steps along ``-d`` (room to gain speed again, and often an impact behind), and ``d``
    again: the next slam at the speed the bounds allow. After ``slams`` contacts along one ``d``, or
    ``search`` steps along it without one, or when the arm has stalled along it (every joint below
    :data:`STALLED` of its bound after ``STALL_STEPS`` steps: ``d`` only presses the joints into their
    limits), a new ``d`` is drawn.

    Args:
        tracker: the :class:`ContactTracker` of the env (updated by the caller after every step).
        size: the action's size (controlled joints, then pass-through actuators, which get ``d`` too).
        rng: the generator of the directions.
        press, back, slams, search: steps (counts) as above.
    """

    def __init__(self, tracker: ContactTracker, size: int, rng: np.random.Generator, *, press: int = 2,
                 back: int = 10, slams: int = 3, search: int = 30) -> None:
        for name, value in (("press", press), ("back", back), ("slams", slams), ("search", search)):
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
                raise ParameterError(f"{name} must be a positive number of steps. Got: {value!r}")
        self._tracker, self._size, self._rng = tracker, int(size), rng
        self._press, self._back, self._slams, self._search = int(press), int(back), int(slams), int(search)
        self._new_direction()

    def _new_direction(self) -> None:
        d = np.zeros(self._size)
        while not d.any():
            d = self._rng.choice([-1.0, 1.0], self._size)
        self.direction, self._hits, self._phase, self._left = d, 0, "approach", self._search

    def __call__(self) -> np.ndarray:
        """The next action, ``(size,)`` float32 in ``[-1, 1]``, after the tracker's last
        :meth:`~ContactTracker.update`."""
        if self._phase == "approach":
            if self._tracker.touching:
                self._hits += 1
                self._phase, self._left = "press", self._press
            else:
                self._left -= 1
                stalled = self._search - self._left > STALL_STEPS and self._tracker.speed < STALLED
                if self._left < 0 or stalled:
                    self._new_direction()
        if self._phase == "press" and self._left == 0:
            self._phase, self._left = "back", self._back
        elif self._phase == "back" and self._left == 0:
            if self._hits >= self._slams:
                self._new_direction()
            else:
                self._phase, self._left = "approach", self._search
        if self._phase != "approach":
            self._left -= 1
        sign = -1.0 if self._phase == "back" else 1.0
        return (sign * self.direction).astype(np.float32)


class ViolationCauses:
    """Which violating steps the wrapper's ``info`` accounts for.

    The guarantee covers a step that starts in the narrowed robust kernel (``info["recovering"]`` False)
    while every substep's acceleration stays within ``wbar`` of the command; it also covers the recovery
    from a start between the nominal and narrowed limits (docs/theory.md, "Recovery"). So a violation has
    a cause only if some substep left ``wbar`` (``info["unrealised_substeps"] > 0``) in its step or since
    the last step that started in the kernel. A violating step without one is **unexplained**: a silent
    failure of the wrapper. (Within a step the order of substeps is not known: an unrealised substep after
    the violating one still counts as its cause.)

    Attributes:
        violating_steps: steps with a violating substep (by the caller's independent count).
        unexplained: those without a cause.
    """

    def __init__(self) -> None:
        self.violating_steps = self.unexplained = 0
        self._cause = False

    def reset(self) -> None:
        """Call after every ``env.reset``."""
        self._cause = False

    def update(self, info: dict, violating_substeps: int) -> bool:
        """After a step: its wrapper ``info`` and the violating substeps an independent monitor counted in it;
        whether the step is an unexplained violation."""
        if not info["recovering"]:
            self._cause = False
        self._cause |= info["unrealised_substeps"] > 0
        unexplained = violating_substeps > 0 and not self._cause
        self.violating_steps += violating_substeps > 0
        self.unexplained += unexplained
        return unexplained
