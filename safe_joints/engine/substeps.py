"""Code that runs at every physics substep of a Gymnasium MuJoCo environment.

A Gymnasium ``MujocoEnv`` holds one control for ``frame_skip`` physics substeps
(``env.unwrapped._step_mujoco_simulation``). :class:`SubstepLoop` replaces that method on the
environment instance with an equivalent loop that calls :class:`SubstepHook` objects inside every
substep, so that controls and applied forces can be computed from the *current* state:

* Euler, implicit and implicitfast: each substep is split as ``mj_step1`` → hooks → ``mj_step2``;
* RK4: the hooks' stage work runs from MuJoCo's control callback, which fires at each of the four
  stages of a step. That callback is one process-wide C pointer: a compiled dispatcher
  (:mod:`safe_joints.engine.dispatch`) is installed there once; it first calls whatever callback the
  user installed with ``mujoco.set_mjcb_control`` (before or after wrapping), then the stage
  work of the env whose ``mjData`` is stepping. Envs in several threads step concurrently.

When every hook describes its work as data (:meth:`SubstepHook.compiled_work`) the whole env step
runs compiled (:func:`safe_joints.engine.stages.run_substeps`); otherwise, under RK4, the stage work
alone may be compiled, else every hook runs from Python (:mod:`safe_joints.engine.python_step`). A user's
``mjcb_control`` runs at every stage before the hooks (``mj_step1`` calls it before the hooks under
Euler/implicitfast). One env must not be stepped from two threads at once: the second raises
:class:`~safe_joints.core.errors.ConcurrentStepError`.

With no hook attached the loop calls ``mj_step`` exactly like the original method.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import mujoco
import numpy as np

from ..core.errors import ConcurrentStepError, UnsupportedEnvError
from . import dispatch as _dispatch
from . import plans as _plans
from .actuators import implicit_diagonal
from .hooks import SubstepHook
from .python_step import PythonStages, bypassed_error, rk4_step, semi_implicit_step

__all__ = ["SubstepLoop"]

_NO_BEFORE_STEP = SubstepHook.before_step  # hooks that keep it are not called at the start of a step
_SUPPORTED = {
    int(mujoco.mjtIntegrator.mjINT_EULER): "Euler",
    int(mujoco.mjtIntegrator.mjINT_RK4): "RK4",
    int(mujoco.mjtIntegrator.mjINT_IMPLICITFAST): "implicitfast",
    int(mujoco.mjtIntegrator.mjINT_IMPLICIT): "implicit",
}


def _integrator(model: mujoco.MjModel) -> str:
    code = int(model.opt.integrator)
    if code not in _SUPPORTED:  # every integrator of MuJoCo 4.2; a later one is refused until it is checked
        raise UnsupportedEnvError(f"integrator must be Euler, implicit, implicitfast or RK4. Got: integrator {code}")
    return _SUPPORTED[code]


def _mujoco_env(env: Any) -> Any:
    unwrapped = getattr(env, "unwrapped", env)
    missing = [a for a in ("model", "data", "frame_skip", "_step_mujoco_simulation") if not hasattr(unwrapped, a)]
    if missing or not isinstance(getattr(unwrapped, "model", None), mujoco.MjModel):
        raise UnsupportedEnvError(
            f"env must be a Gymnasium MuJoCo environment (a MujocoEnv with model, data and frame_skip). "
            f"Got: {type(unwrapped).__name__}"
        )
    return unwrapped


class _FastStep(NamedTuple):
    """A cached compiled step and what must still hold to reuse it (see :meth:`SubstepLoop._reuse`)."""

    hooks: tuple  # the loop's hooks when it was built
    works: tuple  # what their compiled_work returned then
    n_frames: int
    step: _plans.CompiledStep  # (it keeps the arrays its flat argument points at alive)
    ctrl_source: np.ndarray | None  # the plan's step controls, which the compiled step copies into data.ctrl


class SubstepLoop:
    """The substep loop installed on one MuJoCo environment; get it with :meth:`attach`.

    Attributes:
        model, data: the environment's ``MjModel`` / ``MjData``.
        timestep: physics substep ``h``, s.
        frame_skip: substeps per environment step ``K``.
        dt: control period ``K h``, s.
        integrator: ``"Euler"``, ``"implicit"``, ``"implicitfast"`` or ``"RK4"``.
        semi_implicit: True for Euler/implicit/implicitfast (``q' = q + h dq'``), False for RK4 (exact
            for a constant acceleration).
        implicit_diagonal: ``(nv,)`` ``h (damping - d qfrc_actuator / d dq)`` that the integrator
            treats implicitly on the diagonal (zeros under RK4): an acceleration ``a`` is realised by
            the generalised force ``(M + diag(implicit_diagonal)) a`` where that is all of the
            integrator's implicit term (:mod:`safe_joints.engine.implicit` says where it is not).
    """

    def __init__(self, unwrapped: Any) -> None:
        self.env = unwrapped
        self.model: mujoco.MjModel = unwrapped.model
        self.data: mujoco.MjData = unwrapped.data
        self.integrator = _integrator(self.model)
        self.semi_implicit = self.integrator != "RK4"
        self.hooks: list[SubstepHook] = []
        self._original = unwrapped._step_mujoco_simulation
        self._implicit_key: tuple | None = None
        self._implicit = np.zeros(self.model.nv)
        self.compiled = True  # False: every hook runs from Python (the reference the compiled paths are tested against)
        self.compiled_steps = 0  # env steps that ran wholly compiled
        self._data_ctrl = self.data.ctrl  # a view of mjData's (fixed) memory: each access would make a new one
        self._busy = [True]  # the step token (see _simulate)
        self._plan_key: tuple = ()
        self._fast: _FastStep | None = None  # the cached compiled step
        self._registration: _dispatch.Registration | None = None
        self._python_stages = PythonStages(self)  # the RK4 stage callback of hooks run from Python
        unwrapped._step_mujoco_simulation = self._simulate

    _TRANSIENT = ("_busy", "_plan_key", "_plan_works", "_fast", "_registration", "_python_stages", "_data_ctrl")

    def __getstate__(self) -> dict[str, Any]:
        """Copies and pickles leave out the step token, the ctypes callback, the dispatcher slot, the view of
        ``data.ctrl`` and the compiled steps (they hold this loop's struct addresses); :meth:`__setstate__`
        makes new ones."""
        return {k: v for k, v in self.__dict__.items() if k not in self._TRANSIENT}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._data_ctrl = self.data.ctrl
        self._busy = [True]
        self._forget_plan()
        self._registration = None
        self._python_stages = PythonStages(self)

    def refresh(self) -> None:
        """Follow the env after it replaced its ``MjModel``/``MjData`` or changed ``opt.integrator``: the
        hooks get the new objects from the next substep on (they must suit the new model's sizes).

        Raises :class:`~safe_joints.UnsupportedEnvError` for an integrator MuJoCo 4.2 does not have.
        """
        model = self.env.model
        integrator = _integrator(model)
        self.model, self.data = model, self.env.data
        self.integrator = integrator
        self.semi_implicit = self.integrator != "RK4"
        self._implicit_key = None
        self._implicit = np.zeros(model.nv)
        self._data_ctrl = self.data.ctrl
        self._forget_plan()  # compiled steps hold the old structs' addresses and arrays

    @classmethod
    def attach(cls, env: Any) -> SubstepLoop:
        """The loop of ``env`` (any wrapper around a MuJoCo env), installing it on first use."""
        unwrapped = _mujoco_env(env)
        loop = unwrapped.__dict__.get("_safe_joints_substep_loop")
        if loop is None:
            loop = cls(unwrapped)
            unwrapped._safe_joints_substep_loop = loop
        elif loop.model is not unwrapped.model or loop.data is not unwrapped.data:
            loop.refresh()  # the env replaced its model or data: one loop per env, following it
        return loop

    # ------------------------------------------------------------------ properties
    @property
    def timestep(self) -> float:
        """Physics substep ``h``, s."""
        return float(self.model.opt.timestep)

    @property
    def frame_skip(self) -> int:
        """Substeps per environment step ``K``."""
        return int(self.env.frame_skip)

    @property
    def dt(self) -> float:
        """Control period ``K h``, s."""
        return self.timestep * self.frame_skip

    @property
    def implicit_diagonal(self) -> np.ndarray:
        """``(nv,)``: :func:`safe_joints.engine.actuators.implicit_diagonal` of the model (cached)."""
        m = self.model
        key = (int(m.opt.integrator), float(m.opt.timestep), int(m.opt.disableflags), int(m.opt.disableactuator),
               m.dof_damping.tobytes(), m.actuator_biasprm.tobytes(), m.actuator_gear.tobytes(),
               m.actuator_damping.tobytes())
        if self._implicit_key != key:
            self._implicit_key = key
            self._implicit = implicit_diagonal(m)
        return self._implicit

    def accel_to_force(self, accel: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """Generalised force ``(M(q) + diag(implicit_diagonal)) accel`` that realises the
        acceleration ``accel`` (shape ``(nv,)``) in this substep, for the current ``data``."""
        out = np.empty(self.model.nv) if out is None else out
        mujoco.mj_mulM(self.model, self.data, out, accel)
        out += self.implicit_diagonal * accel
        return out

    # ------------------------------------------------------------------ hooks
    def add(self, hook: SubstepHook) -> None:
        """Attach ``hook`` (once); hooks run in the order they were added."""
        if hook not in self.hooks:
            self.hooks.append(hook)

    def remove(self, hook: SubstepHook) -> None:
        """Detach ``hook`` (nothing happens if it is not attached)."""
        if hook in self.hooks:
            self.hooks.remove(hook)

    # ------------------------------------------------------------------ the loop
    def registration(self) -> _dispatch.Registration:
        """This loop's slot in the process-wide control-callback dispatcher (created on first use; RK4
        only): its context is where the stage work of a step is described."""
        if self._registration is None:
            self._registration = _dispatch.Registration(self)
        return self._registration

    def _forget_plan(self) -> None:
        """Drop the cached compiled step (the next step decides again from the hooks' work)."""
        self._plan_key, self._fast = (), None

    def _simulate(self, ctrl: np.ndarray, n_frames: int) -> None:
        hooks = self.hooks
        if not hooks:
            self._original(ctrl, n_frames)
            return
        try:  # take the step token: list.pop is atomic, and a fifth of a Lock's acquire and release
            self._busy.pop()
        except IndexError:
            raise ConcurrentStepError("env must be stepped from one thread at a time. Got: a step of this env while "
                                      "another thread's step of it was running") from None
        try:
            for hook in hooks:
                if type(hook).before_step is not _NO_BEFORE_STEP:
                    hook.before_step(n_frames)
            fast = self._fast
            if fast is not None and n_frames == fast.n_frames and self._reuse(fast, hooks):
                if not self.semi_implicit:
                    _dispatch.install()
                self._run_compiled(fast, ctrl, n_frames)
            else:
                self._step(ctrl, n_frames)
        finally:
            self._busy.append(True)

    def _reuse(self, fast: _FastStep, hooks: list) -> bool:
        """Whether the cached compiled step ``fast`` (built for this step's ``n_frames``) is the one
        :meth:`_step` would pick now: the same hooks (same objects, same order) describing the same work
        objects, no Python control callback (what :meth:`_step` checks through its plan key, with fewer
        steps)."""
        if len(hooks) != len(fast.hooks) or not self.compiled:
            return False
        n_frames = fast.n_frames
        for hook, known, work in zip(hooks, fast.hooks, fast.works):
            if hook is not known or hook.compiled_work(n_frames) is not work:
                return False
        return not _plans.python_callback()

    def _run_compiled(self, fast: _FastStep, ctrl: np.ndarray, n_frames: int) -> None:
        """The wholly compiled step ``fast`` (``mj_rnePostConstraint`` included) with the controls ``ctrl``."""
        source, step = fast.ctrl_source, fast.step
        described = step.described
        if source is None or described:  # hooks' begin_compiled may read data.ctrl: it must hold ctrl already
            self._data_ctrl[:] = ctrl
        if source is not None and ctrl is not source:  # (the wrapper hands the env its own array: no copy)
            source[:] = ctrl  # the compiled step copies it into data.ctrl
        for hook in described:
            hook.begin_compiled(self.model, self.data, n_frames)
        outcome = step(n_frames)
        self.compiled_steps += 1
        step.controller.finish_compiled(outcome.applies, outcome.saturated, outcome.violations)
        for hook in described:
            hook.end_compiled(self.model, self.data, n_frames)
        if outcome.missed:
            self._raise_bypassed(outcome.missed, n_frames)

    def _step(self, ctrl: np.ndarray, n_frames: int) -> None:
        m, d = self.model, self.data
        d.ctrl[:] = ctrl
        hooks = tuple(self.hooks)
        if not self.semi_implicit:
            _dispatch.install()
        works = None
        if self.compiled:
            works = tuple([hook.compiled_work(n_frames) for hook in hooks])
            if not _plans.python_callback():
                # the wholly compiled step, cached while the hooks' work descriptions are the same objects
                key = (hooks, tuple(map(id, works)), n_frames)
                if key != self._plan_key:
                    self._plan_key, self._plan_works = key, works  # the works keep the ids in the key from being reused
                    step = _plans.compiled_step(self, hooks, works, n_frames)
                    self._fast = None if step is None else _FastStep(
                        hooks, works, n_frames, step, step.plan.step_ctrl if step.plan.step_ctrl.shape[0] else None)
                if self._fast is not None:
                    self._run_compiled(self._fast, ctrl, n_frames)
                    return
        if self.semi_implicit:
            semi_implicit_step(m, d, hooks, n_frames)
        else:
            registration = self.registration()
            self._forget_plan()  # rk4_step refills the context: a cached compiled step must fill it again
            plan = None if works is None else _plans.stage_plan(self, hooks, works)
            rk4_step(m, d, registration, self._python_stages, hooks, plan, n_frames)
        mujoco.mj_rnePostConstraint(m, d)

    def _raise_bypassed(self, missed: int, n_frames: int) -> None:
        raise bypassed_error(missed, n_frames)
