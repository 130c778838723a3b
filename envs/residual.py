"""Residual actions: a policy that learns a correction to a known controller instead of the whole action.

A reaching task has a controller that respects the limits from the first step (the PD law on the
target clipped into the joint range, the reference of ``benchmarks.safety.reach_reference``). A
*residual* policy outputs ``a`` and the env receives ``clip(base(env) + scale a, low, high)``: at ``a = 0``
the agent is that controller, and training only has to find what improves on it (Silver et al. 2018,
"Residual Policy Learning"; Johannink et al. 2019, "Residual Reinforcement Learning for Robot Control").
The safety wrapper stays inside: whatever the sum, ``SafeJointsWrapper`` projects it into its bounds.

    >>> import gymnasium as gym, numpy as np, envs
    >>> from safe_joints import SafeJointsWrapper
    >>> env = ResidualAction(SafeJointsWrapper(gym.make("SafeJoints/ArmReach-v0")), ReachPD(kp=16.0))
    >>> _ = env.reset(seed=0)
    >>> _ = env.step(np.zeros(7, np.float32))    # the PD law's own action
    >>> env.close()
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, NamedTuple

import gymnasium as gym
import numpy as np

from safe_joints import ParameterError, UnsupportedEnvError

__all__ = ["ReachPD", "ResidualAction", "check_scale"]


def _finite_positive(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
        raise ParameterError(f"{name} must be a finite number > 0. Got: {value!r}")
    return float(value)


def check_scale(scale: Any) -> float:
    """``scale`` of :class:`ResidualAction` as a float; ``ParameterError`` unless finite and > 0."""
    return _finite_positive("scale", scale)


class ReachPD(NamedTuple):
    """The PD law on a reaching env's target clipped into the joint range, as the safety wrapper's
    acceleration action: ``clip((kp (clip(q*, q_min, q_max) - q) - kd dq) / ddq_max, -1, 1)``.

    ``kp`` (1/s²) and ``kd`` (1/s; None: ``2 sqrt(kp)``, critically damped). The env (any wrapper of it)
    must expose ``target``, ``joint_positions``, ``joint_velocities`` (``(n,)``, rad, rad/s) and
    ``joint_limits`` on its unwrapped env, as ``envs``' reaching envs do; ``ddq_max`` (rad/s², ``(n,)``)
    defaults to ``joint_limits.ddq_max`` (pass the wrapper's own when it was given another). The call
    does not validate the gains (it runs at every step): :meth:`checked` does, and
    :class:`ResidualAction` calls it.
    """

    kp: float
    kd: float | None = None
    ddq_max: np.ndarray | None = None

    def checked(self) -> ReachPD:
        """This law with its gains validated (``ParameterError`` naming the gain)."""
        kp = _finite_positive("kp", self.kp)
        kd = 2.0 * math.sqrt(kp) if self.kd is None else _finite_positive("kd", self.kd)
        return self._replace(kp=kp, kd=kd)

    def __call__(self, env: gym.Env) -> np.ndarray:
        """The law's action at ``env``'s current state, ``(n,)`` in ``[-1, 1]``."""
        base = env.unwrapped
        missing = [a for a in ("target", "joint_positions", "joint_velocities", "joint_limits")
                   if getattr(base, a, None) is None]
        if missing:
            raise UnsupportedEnvError(f"env must be a reaching env with target, joint_positions, joint_velocities "
                                      f"and joint_limits (envs.JointReachEnv). Got: {type(base).__name__} "
                                      f"without {missing}")
        limits = base.joint_limits
        kd = 2.0 * math.sqrt(self.kp) if self.kd is None else self.kd
        ddq_max = limits.ddq_max if self.ddq_max is None else np.asarray(self.ddq_max, dtype=float)
        if ddq_max.shape != limits.ddq_max.shape:
            raise ParameterError(f"ddq_max must have one entry per joint of the env's joint_limits "
                                 f"{limits.ddq_max.shape}. Got: shape {ddq_max.shape}")
        goal = np.clip(base.target, limits.q_min, limits.q_max)
        accel = self.kp * (goal - base.joint_positions) - kd * base.joint_velocities
        return np.clip(accel / ddq_max, -1.0, 1.0)


class ResidualAction(gym.ActionWrapper, gym.utils.RecordConstructorArgs):
    """The policy's action, times ``scale``, added to ``base(env)`` and clipped to the env's action space.

    Args:
        env: an env with a ``Box`` action space (the safety wrapper in acceleration mode: ``[-1, 1]``).
        base: ``base(env) -> (n,)`` action of the known controller at the current state (e.g.
            :class:`ReachPD`), called before every step.
        scale: how far the policy may move the action from ``base``'s (in the action's units per unit of
            the policy's action; 1: anywhere in the action space, a smaller one keeps the learned action
            near the controller's, and the exploration noise with it).

    The action space is the env's.
    """

    def __init__(self, env: gym.Env, base: Callable[[gym.Env], np.ndarray], scale: float = 1.0) -> None:
        gym.utils.RecordConstructorArgs.__init__(self, base=base, scale=scale)
        gym.ActionWrapper.__init__(self, env)
        self.scale = check_scale(scale)
        if not isinstance(env.action_space, gym.spaces.Box):
            raise UnsupportedEnvError(f"env's action space must be a Box. Got: {env.action_space}")
        if not callable(base):
            raise ParameterError(f"base must be a callable base(env) -> action. Got: {base!r}")
        self.base = base.checked() if isinstance(base, ReachPD) else base
        self._low = env.action_space.low.astype(np.float64)
        self._high = env.action_space.high.astype(np.float64)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Reset the env, then check ``base`` once at the new state (its shape, finiteness), so a base that
        does not fit the env fails here rather than at the first step."""
        observation, info = self.env.reset(seed=seed, options=options)
        self._base_action()
        return observation, info

    def _base_action(self) -> np.ndarray:
        base = np.asarray(self.base(self.env), dtype=np.float64)
        if base.shape != self.action_space.shape or not np.all(np.isfinite(base)):
            raise ParameterError(f"base must return a finite action of shape {self.action_space.shape}. Got: "
                                 f"{base!r}")
        return base

    def action(self, action: Any) -> np.ndarray:
        """``clip(base(env) + scale action, low, high)`` in the env's action dtype."""
        residual = np.asarray(action)
        if residual.shape != self.action_space.shape or residual.dtype.kind not in "fiu":
            raise ParameterError(f"action must be a finite real array of shape {self.action_space.shape}. Got: "
                                 f"{residual.dtype} array of shape {residual.shape}")
        if not np.all(np.isfinite(residual)):
            raise ParameterError(f"action must be a finite real array of shape {self.action_space.shape}. Got: "
                                 f"{residual!r}")
        base = self._base_action()
        total = np.clip(base + self.scale * residual, self._low, self._high)
        return total.astype(self.action_space.dtype)
