"""Apply a joint-acceleration disturbance to any Gymnasium MuJoCo environment, every substep.

At the start of each physics substep the wrapper samples ``w`` (shape ``(n,)``, rad/s²) from its
:class:`~envs.disturbances.Disturbance` with the env's ``np_random``, and adds to
``data.qfrc_applied`` the generalised force that changes the selected joints' accelerations by
exactly ``w`` and every other dof's by zero:

    ``f = (M(q) + diag(h * damping_implicit)) @ w_full``   (``w_full``: ``w`` on the selected dofs, 0 elsewhere)

(``M`` is the joint-space inertia, the damping term is the one MuJoCo's Euler integrator treats
implicitly, zero under RK4). Under RK4 ``f`` is recomputed at each of the four stage states, so
the disturbance is an acceleration, not a force, throughout the substep. Whatever the env itself
put in ``qfrc_applied`` is kept: the force is added to the value found at the step's start, which
is restored after the step; within the step each hook replaces only its own contribution, so
several disturbance wrappers add up.

Under a constraint (contact, joint limit) the force is no longer an acceleration change of exactly
``w``: MuJoCo's soft constraints respond to it. Their forward dynamics is a proximal map of a convex
cost, nonexpansive in the ``M``-norm, so joint ``j``'s acceleration changes by at most
``sqrt((M^-1)_jj) ||w_full||_M`` (``M`` with the implicit damping), which can exceed ``|w_j|``: a
contact passes part of the other joints' disturbance to joint ``j``. A ``SafeJointsWrapper`` with
``wbar`` equal to this disturbance's bound is then not covered there
(``docs/dev/investigations/pusher_residual.py`` measures it on Pusher-v5).

The wrapper attaches a hook to :class:`safe_joints.engine.substeps.SubstepLoop`, so it composes with
``safe_joints.SafeJointsWrapper`` (which attaches its own hook to the same loop) in either order.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np

from safe_joints import (
    AccelForce,
    CompiledWork,
    HookedWrapper,
    JointIndices,
    StaleHook,
    SubstepHook,
    SubstepLoop,
    declared_joints,
    limits_of_selection,
)

from .disturbances import Disturbance, compiled_draws, draw_step, make_disturbance, sample_substep

__all__ = ["DisturbanceWrapper"]


class _DisturbanceHook(SubstepHook):
    """Samples ``w`` at each substep's start and turns it into ``qfrc_applied`` at each stage."""

    begin_reads_state_only = True  # the samples depend on qpos, qvel and time only

    def __init__(self, owner: DisturbanceWrapper) -> None:
        self.owner = owner
        self.active = False
        self.base: np.ndarray | None = None
        self.w_full = np.zeros(owner.loop.model.nv)
        self.force = np.zeros(owner.loop.model.nv)
        self.added = np.zeros(owner.loop.model.nv)
        self.samples: list[np.ndarray] | np.ndarray = []
        self._work: CompiledWork | None = None
        self._work_key: tuple = ()

    def __reduce__(self) -> tuple:  # copied with its loop: stale, the rebuilt wrapper attaches its own
        return (StaleHook, ())

    def begin_substep(self, model: mujoco.MjModel, data: mujoco.MjData, substep: int) -> None:
        if not self.active:
            return
        owner = self.owner
        if self.base is None:
            self.base = data.qfrc_applied.copy()
        sel = owner.selection
        w = owner.disturbance.sample(
            owner.unwrapped.np_random, data.qpos[sel.qpos_ids], data.qvel[sel.dof_ids], sel.ranges, data.time
        )
        self.w_full[sel.dof_ids] = w
        self.samples.append(w)

    def apply(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        if not self.active or self.base is None:
            return
        self.owner.loop.accel_to_force(self.w_full, out=self.force)
        data.qfrc_applied += self.force - self.added  # replace this hook's previous contribution
        self.added[:] = self.force

    def disturbance_bound(self) -> tuple[np.ndarray, np.ndarray]:
        """``(dof ids (n,), bound (n,) rad/s²)``: the largest ``|w|`` this hook adds on each dof (read by
        ``SafeJointsWrapper`` to warn when it exceeds its ``wbar``)."""
        return self.owner.selection.dof_ids, self.owner.bound

    def compiled_work(self, n_frames: int) -> CompiledWork | None:
        """The force at every stage and, when the disturbance model allows it, the sampling compiled
        from numbers drawn before the step (:func:`~envs.disturbances.draw_step`)."""
        if not self.active:
            return _NOTHING
        owner = self.owner
        key = (owner.disturbance, n_frames)
        if key != self._work_key:
            sel = owner.selection
            draws = compiled_draws(owner.disturbance, sel.qpos_ids, sel.dof_ids, sel.ranges, n_frames)
            force = AccelForce(self.w_full, self.force, self.added)
            self._work_key = key
            self._work = (CompiledWork(force=force) if draws is None  # sampled from Python at each substep
                          else CompiledWork(force=force, sample=sample_substep, draws=draws))
        return self._work

    def begin_compiled(self, model: mujoco.MjModel, data: mujoco.MjData, n_frames: int) -> None:
        self.base = data.qfrc_applied.copy()
        draw_step(self.owner.disturbance, self.owner.loop.env.np_random, self._work.draws)

    def end_compiled(self, model: mujoco.MjModel, data: mujoco.MjData, n_frames: int) -> None:
        self.samples = self._work.draws.samples.copy()

    def start_step(self) -> None:
        self.active, self.base = True, None  # ``added`` is zero here: finish_step zeroes it after every step
        self.samples = []

    def finish_step(self, data: mujoco.MjData) -> None:
        if self.base is not None:
            data.qfrc_applied[:] = self.base
        self.active, self.base = False, None
        self.added.fill(0.0)


_NOTHING = CompiledWork()


class DisturbanceWrapper(HookedWrapper, gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Adds a bounded joint-acceleration disturbance to a MuJoCo env at every physics substep.

    Args:
        env: a Gymnasium ``MujocoEnv`` (any wrappers around it), integrator Euler, implicitfast
            or RK4.
        disturbance: a :class:`~envs.disturbances.Disturbance`, a type name or a spec dict for
            :func:`~envs.make_disturbance` (e.g. ``{"type": "uniform", "wbar_fraction": 0.33}``).
        joints: names of the disturbed hinge/slide joints; default: those the env declares
            (``env.unwrapped.joint_names``, :func:`safe_joints.declared_joints`), else the actuated
            ones, in actuator order. ``wbar_fraction`` specs need ``env.unwrapped.joint_limits`` to cover them.

    ``info`` gains ``"disturbance"``: the ``w`` of each substep of the step, rad/s², shape
    ``(frame_skip, n)``, and ``"disturbance_bound"``: the bound, ``(n,)``. Samples are drawn from
    ``env.unwrapped.np_random``, so ``reset(seed=s)`` reproduces them. A copy (``copy.deepcopy``,
    pickling) is a wrapper built anew with the same arguments around the copied env.

    Raises:
        ParameterError: bad disturbance spec or joint names; ``wbar_fraction`` without known limits.
        UnsupportedEnvError: not a MuJoCo env, or an unsupported integrator.

    Example:
        >>> import gymnasium as gym
        >>> import envs
        >>> spec = {"type": "uniform", "wbar_fraction": 0.3}
        >>> env = envs.DisturbanceWrapper(gym.make("SafeJoints/SingleJoint-v0"), spec)
        >>> env.bound  # 0.3 ddq_max, rad/s²
        array([3.])
        >>> obs, info = env.reset(seed=0)
        >>> info = env.step(env.action_space.sample())[4]
        >>> info["disturbance"].shape  # (frame_skip, n)
        (10, 1)
    """

    def __init__(
        self,
        env: gym.Env,
        disturbance: Disturbance | str | Mapping[str, Any],
        *,
        joints: Sequence[str] | None = None,
    ) -> None:
        gym.utils.RecordConstructorArgs.__init__(self, disturbance=disturbance, joints=joints)
        gym.Wrapper.__init__(self, env)
        self.loop = SubstepLoop.attach(env)
        self.selection = JointIndices.from_model(self.loop.model, declared_joints(env) if joints is None else joints)
        self.disturbance = make_disturbance(disturbance)
        limits = limits_of_selection(env, self.selection)
        self._ddq_max = None if limits is None else np.asarray(limits.ddq_max)
        self.disturbance.configure(self.selection.n, self._ddq_max)
        self._hook = _DisturbanceHook(self)
        self.loop.add(self._hook)

    @property
    def bound(self) -> np.ndarray:
        """Per-joint disturbance bound, rad/s², ``(n,)``."""
        return self.disturbance.bound

    @property
    def joint_names(self) -> tuple[str, ...]:
        return self.selection.names

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict]:
        self._check_open("reset")
        obs, info = self.env.reset(seed=seed, options=options)
        self.disturbance.reset(self.unwrapped.np_random, self.selection.n, self._ddq_max)
        info = dict(info)
        info["disturbance_bound"] = self.bound.copy()
        return obs, info

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict]:
        self._check_open("step")
        hook = self._hook
        hook.start_step()
        try:
            obs, reward, terminated, truncated, info = self.env.step(action)
        finally:
            hook.finish_step(self.loop.data)
        info = dict(info)
        samples = hook.samples  # a fresh (K, n) array after a compiled step, else a list of (n,) samples
        if type(samples) is not np.ndarray:
            samples = np.array(samples, dtype=np.float64).reshape(len(samples), self.selection.n)
        info["disturbance"] = samples
        info["disturbance_bound"] = self.bound.copy()
        return obs, reward, terminated, truncated, info

    def _detach(self) -> None:
        self.loop.remove(self._hook)

    def close(self) -> None:
        self._close_hooks()
        super().close()
