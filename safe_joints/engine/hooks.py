"""The substep hook protocol: :class:`SubstepHook` and the data form of its work, :class:`CompiledWork`.

See :mod:`safe_joints.engine.substeps` for the loop that calls them.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import mujoco

from .arrays import AccelForce, StateLog

__all__ = ["CompiledWork", "SubstepHook", "is_empty"]


class CompiledWork(NamedTuple):
    """One hook's work in the coming env step as data for the compiled loop; a field left None is
    work the hook does not do. An empty ``CompiledWork()`` means: none of the hook's methods needs
    to run this step.

    * ``force``: stage work replacing :meth:`SubstepHook.apply`: the acceleration change
      ``force.accel`` realised as a force at every stage (:class:`~safe_joints.engine.arrays.AccelForce`);
    * ``controller``: an :class:`~safe_joints.engine.controller.AccelerationController` (its stage controls
      and substep logging);
    * ``sample`` and ``draws``: substep work replacing :meth:`SubstepHook.begin_substep`: the
      numba kernel ``sample(draws, k, qpos, qvel, time, accel)`` runs at the start of substep
      ``k`` and writes the substep's acceleration change into ``accel`` (``force.accel``);
      ``draws`` is its argument (a NamedTuple of arrays, filled by :meth:`SubstepHook.begin_compiled`,
      e.g. random numbers drawn for the whole step);
    * ``log``: substep work replacing :meth:`SubstepHook.end_substep`: the joint states after
      every substep (:class:`~safe_joints.engine.arrays.StateLog`).
    """

    force: AccelForce | None = None
    controller: Any = None
    sample: Any = None
    draws: Any = None
    log: StateLog | None = None


class SubstepHook:
    """Base class of substep callbacks; override the methods you need.

    * :meth:`begin_substep` runs once per physics substep, at its start state, with position- and
      velocity-dependent quantities (mass matrix, bias and passive forces) up to date;
    * :meth:`apply` sets ``data.ctrl`` / ``data.qfrc_applied`` from the current state; under RK4
      it runs at every stage (the stage state), after :meth:`begin_substep` on the first one;
    * :meth:`end_substep` runs after the substep's integration (the new state is in ``data``).

    A hook may instead describe this step's work as data with :meth:`compiled_work`. When every
    hook does, the whole step runs compiled (:meth:`begin_compiled` and :meth:`end_compiled` are
    then called before and after it, the other methods not at all). Under RK4 the stages alone
    run compiled when every hook that overrides :meth:`apply` describes it, and every hook that
    overrides :meth:`begin_substep` sets ``begin_reads_state_only`` (it is then called just before
    the step, with ``qpos``, ``qvel`` and ``time`` of the start state, the rest not yet updated).
    """

    begin_reads_state_only = False

    def before_step(self, n_frames: int) -> None:
        """Called at the start of every env step of ``n_frames`` substeps, before anything runs; raising
        here refuses the step (the wrapper's controller refuses steps it did not command). Hooks that do
        not override it cost nothing."""

    def compiled_work(self, n_frames: int) -> CompiledWork | None:
        """This env step's work (``n_frames`` substeps) as :class:`CompiledWork`, or None (the default:
        call the methods). Called at the start of every step, possibly more than once (it must not
        count calls); returning the same objects while nothing changes lets the loop reuse its
        compiled step."""
        return None

    def begin_compiled(self, model: mujoco.MjModel, data: mujoco.MjData, n_frames: int) -> None:
        """Called before a compiled step of ``n_frames`` substeps (e.g. to fill ``draws``)."""

    def end_compiled(self, model: mujoco.MjModel, data: mujoco.MjData, n_frames: int) -> None:
        """Called after a compiled step of ``n_frames`` substeps."""

    def begin_substep(self, model: mujoco.MjModel, data: mujoco.MjData, substep: int) -> None:
        """Called once at the start of substep ``substep`` (0-based within the env step)."""

    def apply(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        """Called before actuation/acceleration are computed (every RK4 stage)."""

    def end_substep(self, model: mujoco.MjModel, data: mujoco.MjData, substep: int) -> None:
        """Called after substep ``substep`` has been integrated."""


def is_empty(work: CompiledWork) -> bool:
    """Whether ``work`` describes nothing (the hook has nothing to do this step)."""
    return all(field is None for field in work)
