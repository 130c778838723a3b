"""Code that runs at every physics substep of a Gymnasium MuJoCo environment.

A Gymnasium ``MujocoEnv`` holds one control for ``frame_skip`` physics substeps
(``env.unwrapped._step_mujoco_simulation``). :class:`SubstepLoop` replaces that method on the
environment instance with an equivalent loop that calls :class:`SubstepHook` objects inside every
substep, so that controls and applied forces can be computed from the *current* state:

* Euler and implicitfast: each substep is split as ``mj_step1`` → hooks → ``mj_step2``;
* RK4: the hooks run from MuJoCo's control callback, which fires at each of the four stages of a
  step (the callback is process-global; it is installed only while the loop runs and restored);
  when the hooks allow it (:meth:`SubstepHook.compiled_stage`) that callback is compiled
  (:mod:`safe_joints._rk4`). Because the callback is process-global, RK4 envs with hooks must not
  be stepped from several threads at once (vectorised envs in one process step one after the
  other; ``SubprocVecEnv`` uses processes).

With no hook attached the loop calls ``mj_step`` exactly like the original method.
"""

from __future__ import annotations

from typing import Any

import mujoco
import numpy as np

from . import _rk4
from .actuators import implicit_diagonal
from .errors import UnsupportedEnvError

__all__ = ["SubstepHook", "SubstepLoop"]

_SUPPORTED = {
    int(mujoco.mjtIntegrator.mjINT_EULER): "Euler",
    int(mujoco.mjtIntegrator.mjINT_RK4): "RK4",
    int(mujoco.mjtIntegrator.mjINT_IMPLICITFAST): "implicitfast",
}


class SubstepHook:
    """Base class of substep callbacks; override the methods you need.

    * :meth:`begin_substep` runs once per physics substep, at its start state, with position- and
      velocity-dependent quantities (mass matrix, bias and passive forces) up to date;
    * :meth:`apply` sets ``data.ctrl`` / ``data.qfrc_applied`` from the current state; under RK4
      it runs at every stage (the stage state), after :meth:`begin_substep` on the first one;
    * :meth:`end_substep` runs after the substep's integration (the new state is in ``data``).

    Under RK4 the stages can run compiled (no Python call per stage) when every hook that
    overrides :meth:`apply` describes its work with :meth:`compiled_stage`, and every hook that
    overrides :meth:`begin_substep` sets ``begin_reads_state_only`` (it is then called just before
    the step, with ``qpos``, ``qvel`` and ``time`` of the start state, the rest not yet updated).
    """

    begin_reads_state_only = False

    def compiled_stage(self) -> tuple | None:
        """This env step's :meth:`apply` work as data for the compiled RK4 stages, or None.

        ``("force", accel, force, added)`` (``(nv,)`` float64 arrays): add the generalised force
        that changes the accelerations by ``accel``, replacing the previous stage's contribution
        kept in ``added`` (``force`` is scratch); ``("controls", controller)``: an
        :class:`~safe_joints.controller.AccelerationController`; ``()``: nothing this step;
        None (the default): call :meth:`apply` from Python at every stage.
        """
        return None

    def begin_substep(self, model: mujoco.MjModel, data: mujoco.MjData, substep: int) -> None:
        """Called once at the start of substep ``substep`` (0-based within the env step)."""

    def apply(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        """Called before actuation/acceleration are computed (every RK4 stage)."""

    def end_substep(self, model: mujoco.MjModel, data: mujoco.MjData, substep: int) -> None:
        """Called after substep ``substep`` has been integrated."""

    def run_substeps(self, model: mujoco.MjModel, data: mujoco.MjData, n_frames: int) -> bool:
        """Optionally run all ``n_frames`` Euler/implicitfast substeps itself (when it is the only
        hook), returning True; the default returns False and the loop calls the methods above."""
        return False


def _mujoco_env(env: Any) -> Any:
    unwrapped = getattr(env, "unwrapped", env)
    missing = [a for a in ("model", "data", "frame_skip", "_step_mujoco_simulation") if not hasattr(unwrapped, a)]
    if missing or not isinstance(getattr(unwrapped, "model", None), mujoco.MjModel):
        raise UnsupportedEnvError(
            f"env must be a Gymnasium MuJoCo environment (a MujocoEnv with model, data and frame_skip). "
            f"Got: {type(unwrapped).__name__}"
        )
    return unwrapped


class SubstepLoop:
    """The substep loop installed on one MuJoCo environment; get it with :meth:`attach`.

    Attributes:
        model, data: the environment's ``MjModel`` / ``MjData``.
        timestep: physics substep ``h``, s.
        frame_skip: substeps per environment step ``K``.
        dt: control period ``K h``, s.
        integrator: ``"Euler"``, ``"implicitfast"`` or ``"RK4"``.
        semi_implicit: True for Euler/implicitfast (``q' = q + h dq'``), False for RK4 (exact for
            a constant acceleration).
        implicit_diagonal: ``(nv,)`` ``h (damping - d qfrc_actuator / d dq)`` that the integrator
            treats implicitly (zeros under RK4): an acceleration ``a`` is realised by the
            generalised force ``(M + diag(implicit_diagonal)) a``.
    """

    def __init__(self, unwrapped: Any) -> None:
        self.env = unwrapped
        self.model: mujoco.MjModel = unwrapped.model
        self.data: mujoco.MjData = unwrapped.data
        code = int(self.model.opt.integrator)
        if code not in _SUPPORTED:
            raise UnsupportedEnvError(
                f"integrator must be Euler, implicitfast or RK4. Got: {mujoco.mjtIntegrator(code).name}"
            )
        self.integrator = _SUPPORTED[code]
        self.semi_implicit = self.integrator != "RK4"
        self.hooks: list[SubstepHook] = []
        self._original = unwrapped._step_mujoco_simulation
        self._substep = 0
        self._stage = 0
        self._implicit_key: tuple | None = None
        self._implicit = np.zeros(self.model.nv)
        self.compiled_rk4 = True  # False: RK4 stages always call the hooks from Python
        unwrapped._step_mujoco_simulation = self._simulate

    def refresh(self) -> None:
        """Follow the env after it replaced its ``MjModel``/``MjData`` or changed ``opt.integrator``: the
        hooks get the new objects from the next substep on (they must suit the new model's sizes).

        Raises :class:`~safe_joints.UnsupportedEnvError` for an unsupported integrator.
        """
        model = self.env.model
        code = int(model.opt.integrator)
        if code not in _SUPPORTED:
            raise UnsupportedEnvError(
                f"integrator must be Euler, implicitfast or RK4. Got: {mujoco.mjtIntegrator(code).name}"
            )
        self.model, self.data = model, self.env.data
        self.integrator = _SUPPORTED[code]
        self.semi_implicit = self.integrator != "RK4"
        self._damping_key = None
        self._damping = np.zeros(model.nv)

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
        return float(self.model.opt.timestep)

    @property
    def frame_skip(self) -> int:
        return int(self.env.frame_skip)

    @property
    def dt(self) -> float:
        return self.timestep * self.frame_skip

    @property
    def implicit_diagonal(self) -> np.ndarray:
        """``(nv,)``: :func:`safe_joints.actuators.implicit_diagonal` of the model (cached)."""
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
        if hook in self.hooks:
            self.hooks.remove(hook)

    # ------------------------------------------------------------------ the loop
    def _simulate(self, ctrl: np.ndarray, n_frames: int) -> None:
        if not self.hooks:
            self._original(ctrl, n_frames)
            return
        m, d = self.model, self.data
        d.ctrl[:] = ctrl
        hooks = tuple(self.hooks)
        if len(hooks) == 1 and self.semi_implicit and hooks[0].run_substeps(m, d, n_frames):
            mujoco.mj_rnePostConstraint(m, d)
            return
        if self.semi_implicit:
            for k in range(n_frames):
                mujoco.mj_step1(m, d)
                for hook in hooks:
                    hook.begin_substep(m, d, k)
                for hook in hooks:
                    hook.apply(m, d)
                mujoco.mj_step2(m, d)
                for hook in hooks:
                    hook.end_substep(m, d, k)
        elif (plan := self._compiled_plan(hooks)) is not None:
            _rk4.simulate(m, d, hooks, plan[0], plan[1], n_frames)
        else:
            previous = mujoco.get_mjcb_control()
            mujoco.set_mjcb_control(self._rk4_stage)
            try:
                for k in range(n_frames):
                    self._substep, self._stage = k, 0
                    mujoco.mj_step(m, d)
                    for hook in hooks:
                        hook.end_substep(m, d, k)
            finally:
                mujoco.set_mjcb_control(previous)
        mujoco.mj_rnePostConstraint(m, d)

    def _compiled_plan(self, hooks: tuple) -> tuple | None:
        """``(force, controller)`` for :func:`safe_joints._rk4.simulate`, or None (Python stages)."""
        if not self.compiled_rk4 or not _rk4.available():
            return None
        force, controller = None, None
        for hook in hooks:
            cls = type(hook)
            if cls.begin_substep is not SubstepHook.begin_substep and not hook.begin_reads_state_only:
                return None
            if cls.apply is SubstepHook.apply:
                continue
            work = hook.compiled_stage()
            if work is None:
                return None
            if not work:
                continue
            if work[0] == "force" and force is None and controller is None:  # the Python order: force first
                force = (*work[1:], self.implicit_diagonal)
            elif work[0] == "controls" and controller is None:
                controller = work[1]
            else:
                return None
        return force, controller

    def _rk4_stage(self, m: mujoco.MjModel, d: mujoco.MjData) -> None:
        if d is not self.data:  # another model stepped while the callback was installed
            return
        if self._stage == 0:
            for hook in self.hooks:
                hook.begin_substep(m, d, self._substep)
        self._stage += 1
        for hook in self.hooks:
            hook.apply(m, d)
