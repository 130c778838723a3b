"""``SafeJointsWrapper``: robust joint limits for any joint-space Gymnasium MuJoCo environment."""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
import numpy.typing as npt

from ..core import joint_kernel as _bounds_kernel
from ..core.bounds import _METHOD_CODES, METHODS, _packed_limits, acc_bounds
from ..core.checks import as_nonnegative, as_wbar
from ..core.errors import (
    ConcurrentStepError,
    DisturbanceBoundWarning,
    LimitsError,
    ModelChangedError,
    ParameterError,
)
from ..core.status import NOT_COUNTED, StepStatus, decode_status
from ..core.step_kernels import count_unrealised
from ..core.viability import check_wbar, is_viable
from ..engine import plans as _plans
from ..engine.arrays import CountLimits, ProjectionSetup
from ..engine.bad_state import MAX_VALUE, BadStateCounter
from ..engine.capacity import held_range
from ..engine.controller import AccelerationController
from ..engine.model_watch import ModelWatch
from ..engine.selection import select_joints
from ..engine.substeps import SubstepLoop
from . import begin_step as _begin_step
from .actions import entry_for, status_error
from .env_limits import declared_joints, estimates_ddq_max, resolve_joint_limits
from .hooked import HookedWrapper
from .setup import check_actuation_enabled, check_frame_skip, deliverable_ddq_max, disturbance_excess, limits_for_bounds

__all__ = ["SafeJointsWrapper"]

_ACTIONS = ("acceleration", "native")
_PROJECTIONS = ("clip", "scale")
_RESETS = ("recover", "raise")
_TOL = 1e-9  # slack when counting violations (rad, rad/s)
# rad/s²: slack of the realised acceleration beyond wbar before a substep counts as unrealised; rounding
# of (dq' - dq) / h is ~1e-12 at h = 2 ms, the inverse dynamics realise commands to ~1e-13
_REALISED_TOL = 1e-6


class SafeJointsWrapper(HookedWrapper, gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Projects joint accelerations into robustly viable bounds so joints stay inside their limits.

    At every env step the wrapper reads the state ``(q, dq)`` of the actuated hinge/slide joints,
    computes acceleration bounds with :func:`~safe_joints.acc_bounds` for the control period
    ``dt = frame_skip * timestep``, projects the action into them, and realises the projected
    acceleration by inverse dynamics at every physics substep. Under Euler/implicitfast (position
    update ``q' = q + h dq'``) the bounds are computed for ``p = q - h dq / 2``, which that
    integrator moves exactly like the paper's continuous-time model, with the position limits
    narrowed by ``h dq_max / 2``; hence ``q`` stays within the nominal limits at every substep.

    ============================  ===============================================================
    Action space                  ``action="acceleration"``: ``Box(-1, 1, (n + p,), float32)``:
                                  the ``n`` controlled joints' accelerations as fractions of
                                  ``ddq_max``, then one entry per pass-through actuator
                                  (``selection.pass_through``, actuator order), mapped
                                  affinely from [-1, 1] onto its ``ctrlrange`` (passed as is
                                  if unlimited).
                                  ``action="native"``: the env's own action space (controls);
                                  the controlled joints' controls (motor torques, servo
                                  targets) are turned into the accelerations they would
                                  produce, projected, and turned back into controls; the
                                  pass-through controls are applied unchanged.
    Observation space             unchanged.
    ``info`` added by ``step``    ``cost`` (1.0 if any joint left its nominal position or velocity
                                  limits at any substep, else 0.0), ``violations`` (joint ×
                                  substep count), ``intervention`` (``‖a - a_cmd‖₂ / ‖ddq_max‖₂``),
                                  ``acc_bounds`` (``(2, n)``: rows lower, upper, rad/s²), ``acceleration``
                                  (the projected command, rad/s²), ``saturated`` (an actuator
                                  could not produce the torque the command needs: control
                                  or force range), ``saturated_substeps`` (in how many of the
                                  step's physics substeps: what the actuators could not
                                  cancel, counted), ``unrealised_substeps`` (in how many some
                                  controlled joint's acceleration, ``(dq' - dq) / h`` from the
                                  state log, left ``[a - wbar, a + wbar]``: the premise of the
                                  guarantee failed there, whatever the cause: an impact, a force
                                  the inverse dynamics missed, a larger disturbance or a model
                                  error; ``wbar`` 0 for the non-robust methods),
                                  ``recovering`` (some joint was outside the kernel).
    ``info`` added by ``reset``   ``reset_viable`` (the initial state is in the robust kernel).
    ============================  ===============================================================

    Args:
        env: a Gymnasium MuJoCo environment (possibly wrapped).
        wbar: bound on the unknown joint-acceleration disturbance, rad/s², scalar or ``(n,)``;
            at most :func:`~safe_joints.max_wbar` of the (narrowed) limits.
        method: ``"robust"``, ``"viability"`` or ``"naive"`` (see :func:`~safe_joints.acc_bounds`).
        dq_max: velocity limits, rad/s, scalar or ``(n,)``; default ``env.unwrapped.joint_limits``.
        ddq_max: acceleration limits, rad/s²; default ``env.unwrapped.joint_limits``, else
            :func:`~safe_joints.estimate_ddq_max`, capped so that ``dq_max - velocity_margin >= dt (ddq_max + wbar)``.
        joints: names of the joints to control (default: the joints the env declares it guards,
            ``env.unwrapped.joint_names`` (:func:`~safe_joints.declared_joints`), else every hinge/slide
            joint driven by a joint-transmission actuator). Their actuators must be affine in the control (motors,
            position/velocity servos, affine ``<general>``; see :mod:`safe_joints.engine.actuators`).
            The other actuators pass through (see the action space), and the other joints of the
            controlled joints' trees move by their own forces.
        action: ``"acceleration"`` or ``"native"``.
        projection: ``"clip"`` (clip into ``[lower, upper]``) or ``"scale"`` (map ``[-1, 1]``
            affinely onto ``[lower, upper]``).
        unviable_reset: what ``reset`` does when the initial state is outside the robust kernel:
            ``"recover"`` (brake at full acceleration, Algorithm 4, until inside; an env that starts
            at rest on a limit, like Pusher-v5, never violates) or ``"raise"`` (a ``LimitsError``).
        position_margin: rad (m for slide joints), scalar or ``(n,)``: the bounds keep positions
            this far inside the model's range (soft limits inside the nominal ones). Default 0.
        velocity_margin: rad/s, scalar or ``(n,)``: the bounds keep ``|dq| <= dq_max -
            velocity_margin``. Default 0. ``info`` still counts violations of the nominal limits.
        torque_limits: N m, scalar or ``(n,)`` (controlled joints, actuator order): the actuators'
            torque limits where the model has none (a servo without ``forcerange`` or joint
            ``actuatorfrcrange``; e.g. the datasheet's). With a limit in the model the tighter binds.
            The wrapper never asks for more torque (the estimate of ``ddq_max`` and ``info["saturated"]``
            count it); MuJoCo does not enforce it. Without any limit ``ddq_max`` must be given.

    Unlimited joints are bounded in velocity and acceleration only. A position servo's target is clipped
    to its ``ctrlrange``, so near the end of that range it cannot push further: the bounds keep such a
    joint inside ``held_range`` (a :class:`~safe_joints.engine.capacity.HeldRange`: where its actuator
    can give every torque the bounds may ask for at every ``|dq| <= dq_max``), which ``bound_limits``
    includes; ``info`` still counts violations of the nominal limits.

    The promise assumes the commanded acceleration is realised up to ``|w| <= wbar``. Contact and
    joint-limit forces on the controlled joints are compensated by the inverse dynamics, but an
    impact whose compensation needs more torque than the actuators have (``info["saturated"]``)
    is not: then the wrapper picks the controls whose accelerations leave the bounds least, and a
    violation can follow (Pusher-v5's fingers hitting the table, for example). The margins give
    such impacts room: the guarantee holds for the narrowed limits, so an impact must push a joint
    farther than the margin to reach a nominal limit; how much room a model needs is measured, not
    proven.

    Domain randomisation (change the model before or inside ``reset``): ``reset`` re-reads the model
    when what the bounds and the controller are built from changed (timestep, ``frame_skip``,
    integrator, flags, actuators, joint ranges, damping, ``joint_limits``, a replaced
    ``model``/``data``, and the dynamics ``ddq_max`` was estimated from or, when given, is checked
    against: masses, armature, stiffness, springs, frictionloss, gravity). During an episode ``step`` raises
    :class:`~safe_joints.ModelChangedError`
    naming what changed; after ``close()`` ``step`` and ``reset`` raise
    :class:`~safe_joints.LifecycleError`. ``copy.deepcopy`` and pickling give a protected copy (a
    wrapper built anew around the copied inner env, which Gymnasium rebuilds: reset it). Details:
    ``docs/api.md``.

    Example:
        >>> import gymnasium as gym
        >>> from safe_joints import SafeJointsWrapper
        >>> env = SafeJointsWrapper(gym.make("Reacher-v5"), dq_max=5.0, wbar=1.0)
        >>> env.action_space  # accelerations as fractions of ddq_max
        Box(-1.0, 1.0, (2,), float32)
        >>> obs, info = env.reset(seed=0)
        >>> obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        >>> info["violations"], info["acc_bounds"].shape
        (0, (2, 2))
    """

    _stale_hook_types = (AccelerationController,)  # one per loop: a copied one is stale

    def __init__(self, env: gym.Env, *, wbar: npt.ArrayLike = 0.0, method: str = "robust",
                 dq_max: npt.ArrayLike | None = None, ddq_max: npt.ArrayLike | None = None,
                 joints: Sequence[str] | None = None, action: str = "acceleration", projection: str = "clip",
                 unviable_reset: str = "recover", position_margin: npt.ArrayLike = 0.0,
                 velocity_margin: npt.ArrayLike = 0.0, torque_limits: npt.ArrayLike | None = None) -> None:
        gym.utils.RecordConstructorArgs.__init__(
            self, wbar=wbar, method=method, dq_max=dq_max, ddq_max=ddq_max, joints=joints, action=action,
            projection=projection, unviable_reset=unviable_reset, position_margin=position_margin,
            velocity_margin=velocity_margin, torque_limits=torque_limits)
        gym.Wrapper.__init__(self, env)
        for name, value, allowed in (("method", method, METHODS), ("action", action, _ACTIONS),
                                     ("projection", projection, _PROJECTIONS),
                                     ("unviable_reset", unviable_reset, _RESETS)):
            if value not in allowed:
                raise ParameterError(f"{name} must be one of {allowed}. Got: {value!r}")
        self.method, self.action_mode, self.projection, self.unviable_reset = method, action, projection, unviable_reset
        self._options = dict(wbar=wbar, dq_max=dq_max, ddq_max=ddq_max, joints=joints,
                             position_margin=position_margin, velocity_margin=velocity_margin,
                             torque_limits=torque_limits)
        self.loop = SubstepLoop.attach(env)
        _plans.warn_if_slow(stacklevel=2)  # (pointing at the caller's construction of the wrapper)
        if any(isinstance(hook, AccelerationController) for hook in self.loop.hooks):
            raise ParameterError("env must not already be wrapped by a SafeJointsWrapper (two would fight over the "
                                 "controls). Got: a second SafeJointsWrapper on the same env")
        self.controller: AccelerationController | None = None
        self._watch = ModelWatch(self.loop.env)
        self._delivered: float | None = None  # of a given ddq_max, when first built (see setup.deliverable_ddq_max)
        self._stepping = [True]  # the step token: one step at a time, a second thread's step raises (see step)
        self._build()
        self._warned: set[tuple] = set()
        self._check_disturbances()

    # ------------------------------------------------------------------ setup
    def _build(self) -> None:
        """Read from the env's model everything the bounds and the controller depend on (at construction,
        and at ``reset`` when :class:`~safe_joints.engine.model_watch.ModelWatch` saw it change)."""
        o, loop, env = self._options, self.loop, self.env
        model = loop.model
        joints = declared_joints(env) if o["joints"] is None else o["joints"]
        self.selection = sel = select_joints(model, joints, torque_limits=o["torque_limits"])
        check_actuation_enabled(model, sel)
        n = sel.n
        self.wbar = as_wbar(o["wbar"], n).copy()
        self.position_margin = as_nonnegative("position_margin", o["position_margin"], n).copy()
        self.velocity_margin = as_nonnegative("velocity_margin", o["velocity_margin"], n).copy()
        check_frame_skip(loop.env.frame_skip)
        self.dt = loop.dt
        self.joint_limits = resolve_joint_limits(env, sel, dq_max=o["dq_max"], ddq_max=o["ddq_max"], dt=self.dt,
                                                 velocity_margin=self.velocity_margin, wbar=self.wbar)
        if not estimates_ddq_max(env, o["ddq_max"]):  # a given ddq_max: checked against the model at a rebuild
            delivered = deliverable_ddq_max(model, sel, self.joint_limits, self._delivered)
            self._delivered = delivered if self._delivered is None else self._delivered
        self._half_h = 0.5 * loop.timestep if loop.semi_implicit else 0.0
        # where a servo's clipped target can still give every torque the bounds may ask for
        self.held_range = held_range(model, sel, self.joint_limits.dq_max, self.joint_limits.ddq_max)
        self.bound_limits = limits_for_bounds(self.joint_limits, sel.names, sel.limited, self.dt, self._half_h,
                                              self.position_margin, self.velocity_margin, self.held_range)
        if self.method == "robust":
            check_wbar(self.bound_limits, self.dt, self.wbar, sel.names)
        self._packed = _packed_limits(self.bound_limits, self.dt, self.method)
        # the disturbance the bounds allow for (the non-robust methods: none), for info["unrealised_substeps"]
        self._premise_wbar = self.wbar if self.method == "robust" else np.zeros(n)
        self._projection = ProjectionSetup(packed=self._packed, wbar=self.wbar, limited=sel.limited, dt=self.dt,
                                           half_h=self._half_h, method=_METHOD_CODES[self.method],
                                           scale=self.projection == "scale")
        controller = AccelerationController(loop, sel)
        lim = self.joint_limits  # the compiled step counts the nominal limits' violations
        controller.count_limits = CountLimits(np.array(lim.q_min), np.array(lim.q_max), np.array(lim.dq_max),
                                              np.array(sel.limited, bool), _TOL)
        if self.controller in loop.hooks:  # a rebuild: the new controller takes the old one's place
            loop.hooks[loop.hooks.index(self.controller)] = controller
        else:
            loop.add(controller)
        self.controller = controller
        if self.action_mode == "acceleration":
            self.action_space = gym.spaces.Box(-1.0, 1.0, (n + sel.pass_through.shape[0],), np.float32)
        elif self.action_space.shape != (model.nu,):  # native actions are the model's controls, one per actuator
            raise ParameterError(f"action='native' needs the env's action space to hold the model's controls, shape "
                                 f"({model.nu},). Got: shape {self.action_space.shape}")
        self._action_shape = self.action_space.shape
        self._n = n
        self._ctrl = np.zeros(model.nu)
        self._bad_state = BadStateCounter(loop.data)  # MuJoCo's silent reset of a bad state (engine.bad_state)
        # compiled entry points bound to the arrays built here: resolved again at the next step
        self._kernels: _begin_step.StepKernels | None = None
        self._watch.snapshot()

    def _follow_model(self) -> None:
        """Rebuild when the model changed since the last build (domain randomisation between episodes)."""
        if self._watch.change() is not None:
            self.loop.refresh()
            self._build()

    def _check_disturbances(self) -> None:
        """Warn (:class:`DisturbanceBoundWarning`, once per set of values) when the disturbance hooks on
        the same loop (hooks with a ``disturbance_bound()`` method returning ``(dof ids, bound rad/s²)``)
        add up to more than ``wbar`` on a controlled joint."""
        excess = disturbance_excess(self.loop.hooks, self.loop.model.nv, self.selection.dof_adr, self.wbar)
        key = tuple((j, bound, float(self.wbar[j])) for j, bound in excess)
        if key and key not in self._warned:
            self._warned.add(key)
            got = ", ".join(f"joint {self.selection.names[j]!r}: {bound:.6g} > {wbar:.6g} rad/s²"
                            for j, bound, wbar in key)
            warnings.warn(DisturbanceBoundWarning(
                "the disturbance attached to the same env must be at most wbar for the guarantee to hold. Got: "
                f"{got}"), stacklevel=3)

    # ------------------------------------------------------------------ state and bounds
    def joint_state(self) -> tuple[np.ndarray, np.ndarray]:
        """Positions and velocities of the controlled joints, ``(n,)`` each."""
        d = self.loop.data
        return d.qpos[self.selection.qpos_adr].copy(), d.qvel[self.selection.dof_adr].copy()

    def _bounds_state(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        p = q - self._half_h * dq
        return np.where(self.selection.limited, p, 0.0)

    def current_bounds(self) -> np.ndarray:
        """The acceleration bounds for the current state, rad/s²: a ``(2, n)`` array, rows lower and upper
        (``lower, upper = wrapper.current_bounds()``), the shape of ``info["acc_bounds"]``."""
        q, dq = self.joint_state()
        out = np.empty((2, 1, self.selection.n))
        status = _bounds_kernel.bounds_batch(self._bounds_state(q, dq)[None], dq[None], self._packed, self.wbar,
                                             self.dt, _METHOD_CODES[self.method], out, _bounds_kernel.NO_CODES)
        if status:  # non-finite simulator state: let the public function raise its typed error
            acc_bounds(self._bounds_state(q, dq), dq, self.bound_limits, self.dt, self.wbar, self.method)
        return out[:, 0]

    # ------------------------------------------------------------------ gym API
    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[Any, dict[str, Any]]:
        """Reset the env and check that its initial state is robustly viable.

        Follows model changes made before or during the inner reset (rebuilding what the build read),
        re-checks the attached disturbances against ``wbar``, and adds ``info["reset_viable"]``. With
        ``unviable_reset="raise"`` an initial state outside the robust viability kernel raises
        :class:`~safe_joints.LimitsError`; otherwise the bounds recover from it (Algorithm 4).

        Returns:
            ``(observation, info)`` of the inner env.
        """
        self._check_open("reset")
        self.controller.disarm()
        self._follow_model()  # changed before this reset (the inner reset may simulate)
        ctl = self.controller
        ctl.unarmed_ok = True  # an inner reset may simulate (no-op resets): those steps are the env's own
        try:
            obs, info = self.env.reset(seed=seed, options=options)
        finally:
            ctl.unarmed_ok = False
        self._follow_model()  # changed by an inner wrapper's reset
        self._check_disturbances()
        q, dq = self.joint_state()
        viable = bool(is_viable(self._bounds_state(q, dq), dq, self.bound_limits,
                                self.wbar if self.method == "robust" else 0.0, tol=_TOL))
        if not viable and self.unviable_reset == "raise":
            raise LimitsError(f"the initial state must be robustly viable. Got: q = {q}, dq = {dq}")
        info["reset_viable"] = viable
        return obs, info

    def _compiled(self) -> _begin_step.StepKernels:
        """The step's compiled calls (:class:`~safe_joints.gym.begin_step.StepKernels`), bound to the
        arrays of the last :meth:`_build` (which clears them)."""
        if self._kernels is None:
            m, d, ctl = self.loop.model, self.loop.data, self.controller
            self._setup = setup = _begin_step.step_setup(  # referenced: the flat argument points into it
                self._watch.table, self._projection, ctl.arrays, self._ctrl, self.selection, self.joint_limits.ddq_max,
                ctl.snapshot, self.action_mode == "native", m._address, d._address)
            self._kernels = _begin_step.step_kernels(setup, self._action_shape, ctl)
        return self._kernels

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        """Project ``action`` into the step's acceleration bounds and step the env with the controls that
        realise it at every physics substep.

        Args:
            action: the policy's action, shape of :attr:`action_space` (acceleration mode: fractions of
                ``ddq_max`` for the controlled joints, then pass-through controls in [-1, 1]; native mode:
                the env's own controls).

        Returns:
            ``(observation, reward, terminated, truncated, info)`` of the inner env; ``info`` adds
            ``cost``, ``violations``, ``intervention``, ``acc_bounds`` (``(2, n)`` rad/s²),
            ``acceleration`` (``(n,)`` rad/s²), ``saturated``, ``saturated_substeps``,
            ``unrealised_substeps`` and ``recovering``.

        Raises:
            ActionError: a non-finite action or one of another shape.
            LimitsError: a simulator state that is not finite (or beyond 1e10) at the step's start, or went so
                during it (MuJoCo then resets ``mjData`` to ``qpos0``), both modes; a singular joint-space
                inertia (native mode).
            ModelChangedError: a watched model field changed during the episode.
            ConcurrentStepError: a step of the same env from another thread.
            LifecycleError: the wrapper was closed.
        """
        # Runs at every env step: checks, one compiled call, the env's step (see benchmarks/speed/bench_wrapper.py).
        if self._closed:
            self._check_open("step")
        if not self._watch.same_objects():
            self._raise_changed()
        try:  # take the token: list.pop is atomic, and a fifth of a Lock's acquire and release
            self._stepping.pop()
        except IndexError:
            raise ConcurrentStepError("env must be stepped from one thread at a time. Got: SafeJointsWrapper.step "
                                      "while another thread's step of the same env was running") from None
        try:
            kernels = self._kernels or self._compiled()
            ctl, ctrl = self.controller, self._ctrl
            usable = type(action) is np.ndarray and action.shape == self._action_shape and action.flags.c_contiguous
            begin = kernels.begin.get(action.dtype) if usable else None
            if begin is None:  # first use of this dtype, or another type, dtype or memory layout
                action, begin = entry_for(action, kernels.begin, usable, self._action_shape)
            out = np.empty((3, self._n))
            intervention, recovering, status = begin(action, kernels.argument, out)
            if status:
                self._raise_for(status, action)
            ctl.arm(ctrl)
            dq0 = self.loop.data.qvel.take(self.selection.dof_adr)  # the start of info["unrealised_substeps"]
            try:
                obs, reward, terminated, truncated, info = self.env.step(ctrl)
            finally:
                ctl.disarm()
                if self.action_mode == "native":
                    ctl.snapshot.fresh[0] = 0  # the position/velocity stages of this step's start are not reused later
            if self._bad_state():  # MuJoCo reset mjData to qpos0 during the step: the limits did not hold
                self._raise_bad_state()
            violations = ctl.violations  # counted by the compiled step, else here (against the same limits)
            if violations == NOT_COUNTED:
                violations = kernels.count(ctl.q_log, ctl.dq_log, *ctl.count_limits)
            info["cost"] = 1.0 if violations else 0.0
            info["violations"] = violations
            info["intervention"] = intervention
            info["acc_bounds"] = out[:2]  # one view: rows lower, upper (unpacks like a tuple)
            info["acceleration"] = out[2]
            info["saturated"] = ctl.saturated
            info["saturated_substeps"] = ctl.saturated_substeps
            info["unrealised_substeps"] = count_unrealised(dq0, ctl.dq_log, out[2], self._premise_wbar,
                                                           self.loop.timestep, _REALISED_TOL)
            info["recovering"] = recovering
            return obs, reward, terminated, truncated, info
        finally:
            self._stepping.append(True)

    def _raise_changed(self) -> None:
        change = self._watch.change() or "a watched model field changed while it was being checked"
        raise ModelChangedError(f"the env's model must not change during an episode (call reset() to re-read "
                                f"it). Got: {change}")

    def _raise_bad_state(self) -> None:
        raise LimitsError(f"the simulator state must stay finite and within |x| <= {MAX_VALUE:g} (MuJoCo then resets "
                          f"mjData to qpos0, which the bounds do not cover: call reset()). Got: "
                          f"{self._bad_state.describe()} during this step")

    def _raise_for(self, status: int, act: np.ndarray) -> None:
        """Raise the typed error for a non-zero :mod:`~safe_joints.core.status` code of ``begin_step``."""
        kind = decode_status(status).kind
        if kind == StepStatus.MODEL_CHANGED:
            self._raise_changed()
        raise status_error(kind, act, *self.joint_state())

    def _detach(self) -> None:
        self.loop.remove(self.controller)

    def close(self) -> None:
        """Detach the controller from the env's substep loop and close the inner env; later
        ``step``/``reset`` calls raise :class:`~safe_joints.LifecycleError`."""
        self._close_hooks()
        return super().close()
