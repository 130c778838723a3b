"""Environment construction for training and evaluation.

Per worker, from the inside out::

    gymnasium.make(env_id, **env_kwargs)
      -> envs.DisturbanceWrapper        (unless disturbance == "none"; every physics substep)
      -> safe_joints.SafeJointsWrapper  (unless method == "none")
      -> envs stress wrappers           (cfg.stress, optional)
      -> envs.SubstepViolationMonitor   (nominal limits, every physics substep -> info["monitor"])
      -> envs.ResidualAction            (cfg.residual: the policy's action added to a PD law's)
      -> gymnasium RescaleAction        (a native Box presented as [-1, 1]; cfg.rescale_action)
      -> stable_baselines3 Monitor      (episode returns and lengths)

The nominal limits are resolved once (:func:`resolve_limits`) and stored in ``cfg.limits``, so every
worker, the evaluation and a resumed run use the same numbers, also for envs without
``joint_limits`` of their own (``Pusher-v5``: ``dq_max`` from the YAML config, ``ddq_max``
estimated from the motors).
"""

from __future__ import annotations

import functools
import multiprocessing
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np

import envs
from safe_joints import (
    ParameterError,
    SafeJointsError,
    SafeJointsWrapper,
    UnsupportedEnvError,
    resolve_joint_limits,
    select_joints,
)

from .config import TrainConfig, check_wbar_fraction

__all__ = ["disturbance_spec", "make_env", "make_vec", "prepare", "resolve_limits", "worker_start_method"]

if not hasattr(envs, "DisturbanceWrapper"):  # a namespace package: envs/__init__.py was not run
    raise ImportError("envs must be importable as a package (run from the repository root, or reinstall with "
                      f"`pip install -e .`). Got: a namespace package at {list(envs.__path__)}")

EnvWrapper = Callable[[gym.Env], gym.Env]
_LIMIT_KEYS = ("dq_max", "ddq_max")


def _check_disturbance(name: str) -> None:
    known = sorted(envs.DISTURBANCES)
    if name not in known:
        raise ParameterError(f"disturbance must be one of {known}. Got: {name!r}")


def resolve_limits(cfg: TrainConfig) -> dict[str, Any]:
    """The nominal limits and absolute disturbance bound of ``cfg``'s env, as JSON-ready lists.

    :func:`safe_joints.resolve_joint_limits` decides them, as the wrapper does: ``dq_max`` /
    ``ddq_max`` from ``cfg.wrapper`` when given, else ``env.unwrapped.joint_limits``; an env without
    limits needs ``wrapper.dq_max`` and gets ``ddq_max`` from :func:`safe_joints.estimate_ddq_max`,
    capped so that ``dq_max - velocity_margin >= dt (1 + wbar_fraction) ddq_max``. ``wbar`` (rad/s²) is
    ``cfg.wbar_fraction * ddq_max``, or
    ``cfg.wbar`` (``--wbar-from``) when given.
    """
    env = gym.make(cfg.env_id, **cfg.env_kwargs)
    try:
        unwrapped = env.unwrapped
        model = getattr(unwrapped, "model", None)
        if model is None or not hasattr(unwrapped, "frame_skip"):
            raise UnsupportedEnvError(f"env_id must name a Gymnasium MuJoCo env. Got: {cfg.env_id!r}")
        sel = select_joints(model, cfg.wrapper.get("joints"))
        dt = float(unwrapped.dt)
        try:
            absolute = _absolute_wbar(cfg, sel.names)
            limits = resolve_joint_limits(env, sel, dq_max=cfg.wrapper.get("dq_max"),
                                          ddq_max=cfg.wrapper.get("ddq_max"), dt=dt,
                                          velocity_margin=cfg.wrapper.get("velocity_margin", 0.0),
                                          wbar_fraction=cfg.wbar_fraction, wbar=0.0 if absolute is None else absolute)
        except SafeJointsError as exc:  # name the setting to change
            where = f"train/configs/{cfg.env_id.split('/')[-1]}.yaml or --wrapper KEY=VALUE"
            raise ParameterError(f"wrapper.{exc} (settings: {where}, env {cfg.env_id!r})") from exc
        dq_max, ddq_max = limits.dq_max, limits.ddq_max
    finally:
        env.close()
    ranges = [[float(lo), float(hi)] if lim else None for lo, hi, lim in zip(sel.q_low, sel.q_high, sel.limited)]
    return {
        "joints": list(sel.names),
        "dt": dt,
        "q_range": ranges,
        "dq_max": dq_max.tolist(),
        "ddq_max": ddq_max.tolist(),
        "wbar_fraction": cfg.wbar_fraction,
        "wbar": (cfg.wbar_fraction * ddq_max if absolute is None else absolute).tolist(),
    }


def _absolute_wbar(cfg: TrainConfig, joints: tuple[str, ...]) -> np.ndarray | None:
    """``cfg.wbar`` (``--wbar-from``) as an ``(n,)`` array in ``joints`` order, or None."""
    if cfg.wbar is None:
        return None
    missing = [j for j in joints if j not in cfg.wbar]
    if missing:
        raise ParameterError(f"wbar must give every controlled joint {list(joints)}. Got: no value for "
                             f"{missing} (joints {sorted(cfg.wbar)})")
    return np.array([cfg.wbar[j] for j in joints])


def prepare(cfg: TrainConfig) -> TrainConfig:
    """``cfg`` with ``limits`` resolved, after building its env stack once to surface any error early."""
    _check_disturbance(cfg.disturbance)
    if cfg.limits is None:
        cfg = cfg.replace(limits=resolve_limits(cfg))
    make_env(cfg, sb3_monitor=False).close()
    return cfg


def disturbance_spec(cfg: TrainConfig, kind: str | None = None, wbar_fraction: float | None = None,
                     kwargs: dict[str, Any] | None = None) -> dict[str, Any] | None:
    """The ``envs.make_disturbance`` spec of ``cfg`` (or of ``kind`` / ``wbar_fraction``), None for ``none``.

    The bound is ``wbar = wbar_fraction * ddq_max`` (rad/s²); a ``constant`` disturbance without ``value``
    pushes every joint by ``+bound``.
    """
    kind = cfg.disturbance if kind is None else kind
    _check_disturbance(kind)
    if kind == "none":
        return None
    if wbar_fraction is None:
        wbar_fraction = cfg.wbar_fraction
    check_wbar_fraction(wbar_fraction)
    extra = dict(cfg.disturbance_kwargs) if kind == cfg.disturbance else {}
    extra.update(kwargs or {})
    bound = (float(wbar_fraction) * np.asarray(_limits(cfg)["ddq_max"])).tolist()
    if kind == "constant":
        extra.setdefault("value", bound)
    return {"type": kind, "wbar": bound, **extra}


def _limits(cfg: TrainConfig) -> dict[str, Any]:
    if cfg.limits is None:
        raise ParameterError("cfg.limits must be resolved first (train.make.prepare(cfg)). Got: None")
    return cfg.limits


def make_env(cfg: TrainConfig, *, disturbance: str | None = None, wbar_fraction: float | None = None,
             disturbance_kwargs: dict[str, Any] | None = None, stress: list[Any] | None = None,
             extra_wrapper: EnvWrapper | None = None, sb3_monitor: bool = True) -> gym.Env:
    """One env of ``cfg``'s stack (module docstring); ``disturbance``/``wbar_fraction`` replace the applied
    disturbance only (the safety wrapper keeps the ``wbar`` it was trained with)."""
    lim = _limits(cfg)
    joints = cfg.wrapper.get("joints")
    env = gym.make(cfg.env_id, **cfg.env_kwargs)
    spec = disturbance_spec(cfg, disturbance, wbar_fraction, disturbance_kwargs)
    if spec is not None:
        env = envs.DisturbanceWrapper(env, spec, joints=joints)
    if cfg.method != "none":
        extra = {k: v for k, v in cfg.wrapper.items() if k not in _LIMIT_KEYS + ("joints",)}
        env = SafeJointsWrapper(env, wbar=np.asarray(lim["wbar"]), method=cfg.method,
                                dq_max=np.asarray(lim["dq_max"]), ddq_max=np.asarray(lim["ddq_max"]),
                                joints=joints, action=cfg.action, projection=cfg.projection, **extra)
    for item in cfg.stress if stress is None else stress:
        env = envs.make_stress_wrapper(env, item)
    env = envs.SubstepViolationMonitor(env, joints=joints, dq_max=np.asarray(lim["dq_max"]))
    if cfg.residual:
        gains = {k: v for k, v in cfg.residual.items() if k != "scale"}
        env = envs.ResidualAction(env, envs.ReachPD(ddq_max=np.asarray(lim["ddq_max"]), **gains),
                                  scale=cfg.residual.get("scale", 1.0))
    space = env.action_space
    if cfg.rescale_action and isinstance(space, gym.spaces.Box) and not (
            np.all(space.low == -1.0) and np.all(space.high == 1.0)):
        unit = np.ones(space.shape, dtype=space.dtype)
        env = gym.wrappers.RescaleAction(env, -unit, unit)
    if extra_wrapper is not None:
        env = extra_wrapper(env)
    if sb3_monitor:
        from stable_baselines3.common.monitor import Monitor

        env = Monitor(env)
    return env


# Imported once by the forkserver, before it forks each worker: a worker then starts with them imported
# (torch alone is ~2.5 s of CPU per process) and loads the wrapper's kernels from the on-disk cache.
WORKER_PRELOAD = ("stable_baselines3.common.vec_env.subproc_vec_env", "gymnasium.vector.async_vector_env",
                  "envs", "safe_joints.gym.wrapper")


def worker_start_method() -> str | None:
    """``"forkserver"`` with :data:`WORKER_PRELOAD` preloaded (where the platform has it; else None, the
    default): fresh worker processes that start in a fraction of a second. Pass it as SB3's
    ``SubprocVecEnv(..., start_method=...)`` or Gymnasium's ``AsyncVectorEnv(..., context=...)``.
    (``fork`` copies the parent, threads and MuJoCo state included; ``spawn`` imports everything anew.)"""
    if "forkserver" not in multiprocessing.get_all_start_methods():
        return None
    multiprocessing.set_forkserver_preload(list(WORKER_PRELOAD))  # (read when the forkserver starts)
    return "forkserver"


def make_vec(cfg: TrainConfig, *, extra_wrapper: EnvWrapper | None = None):
    """``cfg.n_envs`` envs in a ``DummyVecEnv`` (default) or ``SubprocVecEnv`` (``vec: subproc``; workers
    started by :func:`worker_start_method`)."""
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    factories = [functools.partial(make_env, cfg, extra_wrapper=extra_wrapper) for _ in range(cfg.n_envs)]
    if cfg.vec == "dummy":
        return DummyVecEnv(factories)
    return SubprocVecEnv(factories, start_method=worker_start_method())
