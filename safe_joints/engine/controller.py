"""``AccelerationController``: the substep hook that makes joints accelerate as commanded."""

from __future__ import annotations

from typing import TYPE_CHECKING

import mujoco
import numpy as np

from ..core.errors import LifecycleError, UnsupportedEnvError
from ..core.status import NOT_COUNTED
from . import inverse_dynamics as _mjc
from .arrays import ControlArrays, CountLimits, ForwardSnapshot
from .hooks import CompiledWork, SubstepHook
from .implicit import velocity_terms
from .selection import JointSelection

if TYPE_CHECKING:
    from .substeps import SubstepLoop

__all__ = ["AccelerationController"]

_NO_CTRL = np.zeros(0)
_NOTHING = CompiledWork()


class AccelerationController(SubstepHook):
    """Sets the controlled actuators' controls so the joints accelerate by the commanded ``a``.

    At every substep (every RK4 stage): the joint torque ``tau = (M(q) + diag(implicit)) a + bias -
    passive`` on the controlled dofs (plus the state-dependent rest of the integrator's implicit term
    where the model has one, :mod:`safe_joints.engine.implicit`), with the uncontrolled dofs of their
    trees moving by their own forces, minus, when a constraint island holds them (contact, joint limit, dof friction,
    equality), the constraint force that acceleration meets (``mj_invConstraint``); each control is
    the one whose actuator gives ``tau`` at the current state (a servo's target), clipped to what
    it can reach (see :func:`safe_joints.engine.inverse_dynamics.substep_controls`). Pass-through actuators keep the
    controls the env step was given.

    Before each env step the command is written into :attr:`arrays` (``accel``, ``bounds``: by
    :func:`~safe_joints.core.step_kernels.project_action`) and :meth:`arm` is called. During the step it
    records, per substep, the joint positions and velocities after integration (``q_log``,
    ``dq_log``: ``(frame_skip, n)``) and whether a control hit its range (``saturated``), and it
    writes the mean control applied over the step into the array given to :meth:`arm` (so the
    env's control cost sees it).
    Its work is described as data (:meth:`compiled_work`), so the whole step runs compiled
    whenever the other hooks' work is described too (:mod:`safe_joints.engine.stages`).
    """

    def __init__(self, loop: SubstepLoop, selection: JointSelection) -> None:
        self.loop = loop
        self.sel = sel = selection
        model, data = loop.model, loop.data
        n = sel.n
        bounds = np.empty((2, n))
        bounds[0], bounds[1] = -np.inf, np.inf
        tree = sel.tree_dofs
        block_dofs = np.concatenate([sel.dof_adr, tree]).astype(np.intp)  # G then C
        self.arrays = ControlArrays(
            accel=np.zeros(model.nv), implicit=loop.implicit_diagonal.copy(), dofs=sel.dof_adr, tree=tree,
            others=np.setdiff1d(np.arange(model.nv), block_dofs).astype(np.intp),
            qadr=sel.qpos_adr, acts=sel.actuator_ids, actuators=sel.actuators, bounds=bounds,
            force=np.zeros(model.nv), work=np.zeros((4, model.nv)), mass=np.zeros((model.nv, model.nv)),
            block_dofs=block_dofs, block=np.zeros((block_dofs.size, block_dofs.size)),
            block_rhs=np.zeros(block_dofs.size),
            ctrl_sum=np.zeros(n), qpos=data.qpos, qvel=data.qvel, qacc=data.qacc, bias=data.qfrc_bias,
            passive=data.qfrc_passive, qfrc_actuator=data.qfrc_actuator, qfrc_gravcomp=data.qfrc_gravcomp,
            qfrc_constraint=data.qfrc_constraint, qfrc_applied=data.qfrc_applied, ctrl=data.ctrl,
            velocity=velocity_terms(model, data, sel.joint_ids, sel.velocity_coupled))
        self._applies = 0
        self._step_ctrl: np.ndarray | None = None
        self.q_log = np.zeros((loop.frame_skip, n))
        self.dq_log = np.zeros((loop.frame_skip, n))
        self.saturated = False  # a control saturated in this step (so far)
        self.saturated_substeps = 0  # substeps of this step in which a control saturated
        self._substep_saturated = False  # (Python path: in the current substep)
        self.active = False
        self._armed = False  # a command armed for the next env step (consumed by before_step)
        self.unarmed_ok = False  # True while the wrapper resets the env (an inner reset may simulate)
        self.count_limits: CountLimits | None = None  # set by the wrapper: the compiled step counts violations
        self.violations = NOT_COUNTED  # (substep, joint) violations of count_limits in the last compiled step
        self._islands_off = bool(model.opt.disableflags & int(mujoco.mjtDisableBit.mjDSBL_ISLAND))
        self.no_island = np.full(model.nv, -1, np.int32)  # read-only inputs of substep_controls
        self._one_island = np.zeros(model.nv, np.int32)
        self.offsets = None if _mjc.OFFSETS is None else np.array(_mjc.OFFSETS, dtype=np.intp)
        self._work: CompiledWork | None = None
        energy = model.opt.enableflags & int(mujoco.mjtEnableBit.mjENBL_ENERGY) or np.isin(
            model.sensor_type, [int(mujoco.mjtSensor.mjSENS_E_POTENTIAL), int(mujoco.mjtSensor.mjSENS_E_KINETIC)]).any()
        self.snapshot = ForwardSnapshot(
            fresh=np.zeros(1, np.int64), qpos=np.zeros(model.nq), qvel=np.zeros(model.nv),
            mocap_pos=np.zeros((model.nmocap, 3)), mocap_quat=np.zeros((model.nmocap, 4)),
            data_mocap_pos=data.mocap_pos, data_mocap_quat=data.mocap_quat, usable=not energy)

    def arm(self, step_ctrl: np.ndarray | None) -> None:
        """Hold the command in :attr:`arrays` (what the wrapper's compiled
        :func:`~safe_joints.gym.begin_step.begin_step` wrote) over the coming env step, writing the step's mean
        control into ``step_ctrl`` (``(nu,)``, or None): the step's logs and counters start anew."""
        if step_ctrl is not self._step_ctrl:
            self._step_ctrl, self._work = step_ctrl, None
        self._applies = 0
        self.saturated = False
        self.saturated_substeps = 0
        self._substep_saturated = False
        self.violations = NOT_COUNTED
        self.active = True
        self._armed = True
        frame_skip = self.loop.env.frame_skip  # (SubstepLoop.frame_skip, without the property's call)
        if self.q_log.shape[0] != frame_skip:
            self.q_log = np.zeros((int(frame_skip), self.sel.n))
            self.dq_log = np.zeros((int(frame_skip), self.sel.n))
            self._work = None

    def disarm(self) -> None:
        """End the wrapper step: the command no longer holds, and an armed one not consumed (an inner
        wrapper raised before simulating) is dropped, so no later physics step can run on it."""
        self.active = False
        self._armed = False

    def before_step(self, n_frames: int) -> None:
        """Refuse a physics step the wrapper did not command: a second one inside one wrapper step (an
        action-repeat wrapper between the env and the SafeJointsWrapper would apply one step's bounds k
        times) or one with no wrapper step at all (``env.unwrapped.step`` after wrapping)."""
        if self._armed:
            self._armed = False
            return
        if self.unarmed_ok:
            return
        if self.active:
            raise UnsupportedEnvError(
                "the env must simulate once per SafeJointsWrapper.step (the bounds hold for one control period; "
                "put action-repeat or frame-skip wrappers outside the SafeJointsWrapper). Got: a second env step "
                "inside one wrapper step")
        raise LifecycleError(
            "the env must be stepped through its SafeJointsWrapper while wrapped (a step that bypasses it runs "
            "without bounds). Got: a physics step with no command from the wrapper (env.unwrapped.step, or an "
            "outer wrapper stepping the inner env)")

    def _island(self, data: mujoco.MjData) -> np.ndarray:
        """Constraint island of every dof (all 0 = "constrained" when islands are disabled)."""
        if self._islands_off:
            return self._one_island if data.nefc else self.no_island
        return data.dof_island if data.nisland else self.no_island

    def apply(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        """Write the controls that realise the armed acceleration at this stage (Python path)."""
        if self.active:
            if _mjc.substep_controls(model._address, data._address, self.arrays, self._island(data)):
                self.saturated = self._substep_saturated = True
            self._applies += 1

    def compiled_work(self, n_frames: int) -> CompiledWork | None:
        """The controls at every stage and the state log, for the compiled loop (islands must be enabled)."""
        if not self.active:
            return _NOTHING
        if self._islands_off or self.offsets is None or n_frames != self.q_log.shape[0]:
            return None
        if self._work is None:
            self._work = CompiledWork(controller=self)
        return self._work

    def step_ctrl_array(self) -> np.ndarray:
        """The array :meth:`arm` was given for the step's mean control (``(0,)`` if none)."""
        return _NO_CTRL if self._step_ctrl is None else self._step_ctrl

    def finish_compiled(self, applies: int, saturated: int | bool, violations: int = NOT_COUNTED) -> None:
        """After a compiled step (or RK4 substep): ``applies`` stage controls were applied (the mean control
        is written), a control saturated in ``saturated`` substeps, ``violations`` of :attr:`count_limits`
        were logged (-1: not counted)."""
        self._applies = applies
        self.saturated |= saturated > 0
        self.saturated_substeps += int(saturated)
        self.violations = violations

    def end_substep(self, model: mujoco.MjModel, data: mujoco.MjData, substep: int) -> None:
        """Log the controlled joints' state after the substep (Python path)."""
        if not self.active:
            return
        self.q_log[substep] = data.qpos[self.sel.qpos_adr]
        self.dq_log[substep] = data.qvel[self.sel.dof_adr]
        if self._substep_saturated:  # (Python path: apply ran at this substep's stages)
            self.saturated_substeps += 1
            self._substep_saturated = False
        if substep == self.loop.frame_skip - 1:
            self._finish_step()

    def _finish_step(self) -> None:
        if self._step_ctrl is not None:
            self._step_ctrl[self.sel.actuator_ids] = self.arrays.ctrl_sum / max(self._applies, 1)
