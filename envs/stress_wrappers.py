"""Unbounded stress tests: environment modifications that break the robust bounds' assumptions.

Unlike :mod:`envs.disturbances` (accelerations with ``|w| <= wbar``, which the robust bounds
account for), these model errors that no ``wbar`` covers, for honest "what if the model is wrong"
numbers:

* :class:`ModelMismatchWrapper` simulates link masses, damping or armature the model does not know,
  or motor gears off by a factor;
* :class:`ObservationNoiseWrapper` adds Gaussian noise to observations;
* :class:`ActionDelayWrapper` delays actions by ``k`` steps.

:func:`make_stress_wrapper` builds one from a spec dict, with the same errors as
:func:`envs.make_disturbance`.
"""

from __future__ import annotations

import copy
import inspect
from collections import deque
from collections.abc import Mapping, Sequence
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np

from safe_joints import ParameterError, SubstepHook, SubstepLoop, UnsupportedEnvError, implicit_diagonal

__all__ = [
    "STRESS_WRAPPERS",
    "ActionDelayWrapper",
    "ModelMismatchWrapper",
    "ObservationNoiseWrapper",
    "make_stress_wrapper",
]


class _TrueDynamicsForce(SubstepHook):
    """Adds to ``qfrc_applied`` the force that makes the nominal simulation move like the true model.

    At every substep (every RK4 stage), after the other hooks have set the controls and their
    applied forces, the true model's copy is brought to the same state, controls and applied
    forces; its smooth force ``F_t = actuator + applied + passive_t - bias_t`` gives the true
    acceleration ``a_t = (M_t + diag(h d_t))⁻¹ F_t`` (``h d``: the damping the integrator treats
    implicitly, zero under RK4). The nominal simulation would integrate ``(M_n + diag(h d_n))⁻¹
    F_n``; adding ``f = (M_n + diag(h d_n)) a_t - F_n`` makes it integrate ``a_t`` instead. Exact
    without constraints; with an active contact or joint limit the constraint solver still sees
    the nominal inertia (an approximation).
    """

    def __init__(self, loop: SubstepLoop, true_model: mujoco.MjModel, true_implicit_damping: np.ndarray) -> None:
        self.loop = loop
        self.true_model = true_model
        self.true_data = mujoco.MjData(true_model)
        nv = true_model.nv
        self._true_damping = true_implicit_damping
        self._added = np.zeros(nv)
        self._force = np.zeros(nv)
        self._mass = np.zeros((nv, nv))
        self.active = True

    def reset(self) -> None:
        self._added[:] = 0.0

    def apply(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        data.qfrc_applied -= self._added  # the previous stage's contribution
        self._added[:] = 0.0
        if not self.active:
            return
        mt, dt_ = self.true_model, self.true_data
        dt_.time = data.time
        dt_.qpos[:], dt_.qvel[:], dt_.act[:], dt_.ctrl[:] = data.qpos, data.qvel, data.act, data.ctrl
        dt_.qfrc_applied[:], dt_.xfrc_applied[:] = data.qfrc_applied, data.xfrc_applied
        mujoco.mj_fwdPosition(mt, dt_)
        mujoco.mj_fwdVelocity(mt, dt_)
        mujoco.mj_fwdActuation(mt, dt_)
        mujoco.mj_fwdAcceleration(mt, dt_)  # qfrc_smooth = actuator + applied + passive - bias (true model)
        true_force = dt_.qfrc_smooth
        mujoco.mj_fullM(mt, dt_, self._mass)
        self._mass[np.diag_indices_from(self._mass)] += self._true_damping
        true_accel = np.linalg.solve(self._mass, true_force)
        # The same force in the nominal model: actuator, applied and xfrc terms are shared (same
        # kinematics and gears), only passive and bias forces differ. The nominal ones are current
        # (computed by mj_step1 / the RK4 stage before the hooks run).
        nominal_force = true_force - dt_.qfrc_passive + dt_.qfrc_bias + data.qfrc_passive - data.qfrc_bias
        self.loop.accel_to_force(true_accel, self._force)  # (M_n + diag(h d_n)) a_t
        self._added[:] = self._force - nominal_force
        data.qfrc_applied += self._added


class ModelMismatchWrapper(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Simulates a robot whose link masses, damping or armature differ from the model everyone reads.

    The live ``MjModel`` (what a safety layer, a controller or a policy reads: ``data.qM``,
    ``qfrc_bias``, ``dof_damping``) stays *nominal*. The truth lives in a copy,
    :attr:`true_model`, with ``body_mass`` and ``body_inertia`` scaled by ``mass_scale`` (of
    ``bodies``), ``dof_damping`` by ``damping_scale`` and ``dof_armature`` by ``armature_scale``.
    At every physics substep (every RK4 stage) a substep hook adds to ``qfrc_applied`` the force
    that makes the simulation integrate the true model's acceleration for the controls and forces
    of that substep (:class:`_TrueDynamicsForce`: exact in free motion; the constraint solver of an
    active contact or joint limit still sees the nominal inertia). So the mismatch is an error
    nobody reading the model knows about, whichever wrapper order is used; the hook moves itself
    behind every other hook at each step so it sees their controls and forces.

    ``gear_scale`` scales every actuator's ``gear`` in the *live* model instead (motors stronger
    (> 1) or weaker (< 1) than believed). A controller that reads the gears when it is built
    (``safe_joints.SafeJointsWrapper`` does) must be built *before* this wrapper, i.e. wrapped by
    it, to be fooled: its torques are then off by the factor.

    Args:
        env: a Gymnasium MuJoCo env.
        mass_scale: factor ``> 0`` for ``body_mass`` and ``body_inertia`` of the true model.
        bodies: names of the scaled bodies; default every body but the world.
        gear_scale: factor ``> 0`` for every actuator's ``gear`` (live model).
        damping_scale: factor ``> 0`` for every dof's ``damping`` in the true model.
        armature_scale: factor ``> 0`` for every dof's ``armature`` in the true model.

    Restored on :meth:`close` (the gears; the hook is removed).

    Example:
        >>> import gymnasium as gym
        >>> from envs import ModelMismatchWrapper
        >>> env = ModelMismatchWrapper(gym.make("Reacher-v5"), mass_scale=1.2)
        >>> round(float(env.true_model.body_mass[1] / env.unwrapped.model.body_mass[1]), 9)
        1.2
    """

    def __init__(
        self,
        env: gym.Env,
        mass_scale: float = 1.0,
        *,
        bodies: Sequence[str] | None = None,
        gear_scale: float = 1.0,
        damping_scale: float = 1.0,
        armature_scale: float = 1.0,
    ) -> None:
        gym.utils.RecordConstructorArgs.__init__(self, mass_scale=mass_scale, bodies=bodies, gear_scale=gear_scale,
                                                 damping_scale=damping_scale, armature_scale=armature_scale)
        gym.Wrapper.__init__(self, env)
        scales = (("mass_scale", mass_scale), ("gear_scale", gear_scale), ("damping_scale", damping_scale),
                  ("armature_scale", armature_scale))
        for name, value in scales:
            if isinstance(value, bool) or not (isinstance(value, (int, float)) and np.isfinite(value) and value > 0):
                raise ParameterError(f"{name} must be a positive number. Got: {value!r}")
        model = getattr(self.unwrapped, "model", None)
        if not isinstance(model, mujoco.MjModel):
            raise UnsupportedEnvError(f"env must be a MuJoCo env. Got: {type(self.unwrapped).__name__}")
        if bodies is None:
            ids = np.arange(1, model.nbody)
        else:
            ids = np.array([mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, str(b)) for b in bodies], dtype=int)
            if np.any(ids < 0):
                missing = [b for b, i in zip(bodies, ids, strict=True) if i < 0]
                raise ParameterError(f"bodies must name bodies of the model. Got: unknown {missing}")
        self.mass_scale, self.gear_scale = float(mass_scale), float(gear_scale)
        self.damping_scale, self.armature_scale = float(damping_scale), float(armature_scale)
        self._model = model
        self._gear = model.actuator_gear.copy()
        model.actuator_gear[:] = self._gear * self.gear_scale
        mujoco.mj_setConst(model, mujoco.MjData(model))
        self.true_model = true = copy.deepcopy(model)  # after the gears: both models share them
        true.body_mass[ids] *= self.mass_scale
        true.body_inertia[ids] *= self.mass_scale
        true.dof_damping[:] *= self.damping_scale
        true.dof_armature[:] *= self.armature_scale
        mujoco.mj_setConst(true, mujoco.MjData(true))
        self.loop = SubstepLoop.attach(env)
        # What the integrator treats implicitly in the true model (its damping, servo kv; zero under
        # RK4 or when disabled): the library's rule applied to the true model.
        true_implicit = implicit_diagonal(true)
        self._hook = _TrueDynamicsForce(self.loop, true, true_implicit)
        self._hook.active = (self.mass_scale, self.damping_scale, self.armature_scale) != (1.0, 1.0, 1.0)
        if self._hook.active:
            self.loop.add(self._hook)
        self._restored = False

    def _hook_last(self) -> None:
        hooks = self.loop.hooks
        if self._hook.active and hooks and hooks[-1] is not self._hook:
            self.loop.remove(self._hook)
            self.loop.add(self._hook)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict]:
        self._hook_last()
        self._hook.reset()
        return self.env.reset(seed=seed, options=options)

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict]:
        self._hook_last()
        return self.env.step(action)

    def close(self) -> None:
        if not self._restored:
            self.loop.remove(self._hook)
            self._model.actuator_gear[:] = self._gear
            mujoco.mj_setConst(self._model, mujoco.MjData(self._model))
            self._restored = True
        super().close()


class ObservationNoiseWrapper(gym.ObservationWrapper, gym.utils.RecordConstructorArgs):
    """Adds ``N(0, sigma²)`` noise to the observation (drawn from ``env.unwrapped.np_random``).

    Only what the policy sees is noisy: a safety layer that reads the simulator state is
    unaffected, one that reads observations is stressed.

    Args:
        env: any env with a ``Box`` observation space.
        sigma: standard deviation, scalar or one value per observation entry (``>= 0``), in the
            units of the observation.

    Example:
        >>> import gymnasium as gym
        >>> from envs import ObservationNoiseWrapper
        >>> env = ObservationNoiseWrapper(gym.make("Reacher-v5"), sigma=0.01)
        >>> obs, info = env.reset(seed=0)
        >>> obs.shape
        (10,)
    """

    def __init__(self, env: gym.Env, sigma: Any) -> None:
        gym.utils.RecordConstructorArgs.__init__(self, sigma=sigma)
        gym.ObservationWrapper.__init__(self, env)
        if not isinstance(env.observation_space, gym.spaces.Box):
            raise UnsupportedEnvError(f"observation_space must be a Box. Got: {env.observation_space}")
        shape = env.observation_space.shape
        arr = np.asarray(sigma, dtype=np.float64)
        try:
            arr = np.broadcast_to(arr, shape).copy()
        except ValueError as exc:
            raise ParameterError(f"sigma must be a scalar or broadcast to shape {shape}. Got: {sigma!r}") from exc
        if not np.all(np.isfinite(arr)) or np.any(arr < 0):
            raise ParameterError(f"sigma must be finite and >= 0. Got: {sigma!r}")
        self.sigma = arr

    def observation(self, observation: np.ndarray) -> np.ndarray:
        noise = self.unwrapped.np_random.normal(0.0, 1.0, size=self.sigma.shape) * self.sigma
        return (np.asarray(observation) + noise).astype(self.observation_space.dtype, copy=False)


class ActionDelayWrapper(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Executes, at every step, the action given ``delay`` steps earlier.

    The first ``delay`` steps of an episode execute ``initial_action`` (default: zero clipped into
    the action space).

    Args:
        env: any env with a ``Box`` action space.
        delay: number of steps ``k >= 0``.
        initial_action: action executed before the first delayed one arrives.

    Example:
        >>> import gymnasium as gym
        >>> import numpy as np
        >>> from envs import ActionDelayWrapper
        >>> env = ActionDelayWrapper(gym.make("Reacher-v5"), delay=1)
        >>> obs, info = env.reset(seed=0)
        >>> _ = env.step(np.ones(2, np.float32))  # executes the initial (zero) action
        >>> env.unwrapped.data.ctrl.tolist()
        [0.0, 0.0]
        >>> _ = env.step(np.zeros(2, np.float32))  # executes the previous step's action
        >>> env.unwrapped.data.ctrl.tolist()
        [1.0, 1.0]
    """

    def __init__(self, env: gym.Env, delay: int, initial_action: Any = None) -> None:
        gym.utils.RecordConstructorArgs.__init__(self, delay=delay, initial_action=initial_action)
        gym.Wrapper.__init__(self, env)
        if not isinstance(delay, (int, np.integer)) or isinstance(delay, bool) or delay < 0:
            raise ParameterError(f"delay must be an integer >= 0. Got: {delay!r}")
        space = env.action_space
        if not isinstance(space, gym.spaces.Box):
            raise UnsupportedEnvError(f"action_space must be a Box. Got: {space}")
        if initial_action is None:
            initial = np.clip(np.zeros(space.shape), space.low, space.high)
        else:
            initial = np.asarray(initial_action, dtype=np.float64)
            if initial.shape != space.shape or not space.contains(initial.astype(space.dtype)):
                raise ParameterError(f"initial_action must be an action of {space}. Got: {initial_action!r}")
        self.delay = int(delay)
        self._initial = initial.astype(space.dtype)
        self._queue: deque[np.ndarray] = deque()

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict]:
        self._queue = deque(self._initial.copy() for _ in range(self.delay))
        return self.env.reset(seed=seed, options=options)

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict]:
        self._queue.append(np.array(action, dtype=self._initial.dtype))
        return self.env.step(self._queue.popleft())


STRESS_WRAPPERS: dict[str, type[gym.Wrapper]] = {
    "model_mismatch": ModelMismatchWrapper,
    "sensor_noise": ObservationNoiseWrapper,
    "action_delay": ActionDelayWrapper,
}


def make_stress_wrapper(env: gym.Env, spec: str | Mapping[str, Any], /, **params: Any) -> gym.Wrapper:
    """Wrap ``env`` in the stress wrapper named by ``spec`` (a name or ``{"type": name, **params}``).

    Names: ``"model_mismatch"`` (``mass_scale``, ``bodies``, ``gear_scale``, ``damping_scale``,
    ``armature_scale``), ``"sensor_noise"`` (``sigma``),
    ``"action_delay"`` (``delay``, ``initial_action``).

    Raises:
        ParameterError: unknown type or keys (the message names the accepted keys), bad values.
    """
    if isinstance(spec, Mapping):
        if "type" not in spec:
            raise ParameterError(f"stress spec must have a 'type' key. Got: keys {sorted(spec)}")
        params = {**{k: v for k, v in spec.items() if k != "type"}, **params}
        spec = spec["type"]
    if not isinstance(spec, str) or spec not in STRESS_WRAPPERS:
        raise ParameterError(f"stress type must be one of {sorted(STRESS_WRAPPERS)}. Got: {spec!r}")
    cls = STRESS_WRAPPERS[spec]
    accepted = [k for k in inspect.signature(cls.__init__).parameters if k not in ("self", "env")]
    unknown = sorted(set(params) - set(accepted))
    if unknown:
        raise ParameterError(f"{spec} stress keys must be among {accepted}. Got: unknown key {unknown[0]!r}")
    try:
        return cls(env, **params)
    except TypeError as exc:
        raise ParameterError(f"{spec} stress keys must include the required of {accepted}. Got: {exc}") from exc
