"""Unbounded stress tests: environment modifications that break the robust bounds' assumptions.

Unlike :mod:`envs.disturbances` (accelerations with ``|w| <= wbar``, which the robust bounds
account for), these model errors that no ``wbar`` covers, for honest "what if the model is wrong"
numbers:

* :class:`ModelMismatchWrapper` scales body masses and inertias, or motor gears, of the robot;
* :class:`ObservationNoiseWrapper` adds Gaussian noise to observations;
* :class:`ActionDelayWrapper` delays actions by ``k`` steps.

:func:`make_stress_wrapper` builds one from a spec dict, with the same errors as
:func:`envs.make_disturbance`.
"""

from __future__ import annotations

import inspect
from collections import deque
from collections.abc import Mapping, Sequence
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np

from safe_joints.errors import ParameterError, UnsupportedEnvError

__all__ = [
    "STRESS_WRAPPERS",
    "ActionDelayWrapper",
    "ModelMismatchWrapper",
    "ObservationNoiseWrapper",
    "make_stress_wrapper",
]


class ModelMismatchWrapper(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Scales body masses and inertias, and motor gears, of the simulated robot (restored on close).

    The change is made in the live ``MjModel``; derived constants are recomputed with
    ``mj_setConst``. What it stresses is anything fixed from the nominal model beforehand:

    * ``mass_scale``: a controller that computes inverse dynamics from the live model (``data.M``,
      ``qfrc_bias``) sees the true masses, so for it the mismatch shows only through torque
      saturation; torque limits sized for nominal masses, or a policy tuned on them, are
      stressed. Gravity compensation (``gravcomp``) scales with the masses, so it stays exact.
    * ``gear_scale``: motors stronger (> 1) or weaker (< 1) than believed. A controller that reads
      the gears when it is built (``safe_joints.SafeJointsWrapper`` does) must be built *before*
      this wrapper, i.e. wrapped by it, to be fooled: its torques are then off by the factor.

    Args:
        env: a Gymnasium MuJoCo env.
        mass_scale: factor ``> 0`` for ``body_mass`` and ``body_inertia``.
        bodies: names of the scaled bodies; default every body but the world.
        gear_scale: factor ``> 0`` for every actuator's ``gear``.
    """

    def __init__(
        self,
        env: gym.Env,
        mass_scale: float = 1.0,
        *,
        bodies: Sequence[str] | None = None,
        gear_scale: float = 1.0,
    ) -> None:
        gym.utils.RecordConstructorArgs.__init__(self, mass_scale=mass_scale, bodies=bodies, gear_scale=gear_scale)
        gym.Wrapper.__init__(self, env)
        for name, value in (("mass_scale", mass_scale), ("gear_scale", gear_scale)):
            if not (isinstance(value, (int, float)) and np.isfinite(value) and value > 0):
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
        self._model = model
        self._ids = ids
        self._mass = model.body_mass[ids].copy()
        self._inertia = model.body_inertia[ids].copy()
        self._gear = model.actuator_gear.copy()
        model.body_mass[ids] = self._mass * self.mass_scale
        model.body_inertia[ids] = self._inertia * self.mass_scale
        model.actuator_gear[:] = self._gear * self.gear_scale
        self._set_const()
        self._restored = False

    def _set_const(self) -> None:
        mujoco.mj_setConst(self._model, mujoco.MjData(self._model))

    def close(self) -> None:
        if not self._restored:
            self._model.body_mass[self._ids] = self._mass
            self._model.body_inertia[self._ids] = self._inertia
            self._model.actuator_gear[:] = self._gear
            self._set_const()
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

    Names: ``"model_mismatch"`` (``mass_scale``, ``bodies``, ``gear_scale``), ``"sensor_noise"`` (``sigma``),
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
