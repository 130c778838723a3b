"""The RL algorithms training can use: everything train/ knows about one lives here.

Per algorithm (:data:`ALGOS`): its Stable-Baselines3 class, whether it learns off-policy (a replay
buffer that must be saved beside a checkpoint to resume exactly where it stopped), its default number
of parallel envs, and the settings of its section in the YAML configs (``ppo:``, ``sac:``, ``td3:``).

A section holds keyword arguments of the SB3 class plus two keys of this module:

* ``n_envs``: parallel envs for this algorithm (the top-level ``n_envs`` setting or ``--n-envs``
  overrides it). On-policy PPO collects rollouts from several envs; SB3's off-policy learners do one
  gradient step per ``train_freq`` env steps of *all* envs, so they want one or two.
* ``action_noise`` (``sac``, ``td3``): exploration noise added to the actor's action,
  ``{type: normal | ornstein_uhlenbeck, sigma: <std in the agent's [-1, 1] action units>}``.
"""

from __future__ import annotations

import inspect
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from safe_joints import ParameterError

__all__ = ["ALGOS", "Algo", "check_section", "get_algo", "load_model", "new_model", "section_n_envs"]


class Algo(NamedTuple):
    """One algorithm: ``name`` (CLI value and YAML section), ``class_name`` (in ``stable_baselines3``),
    ``off_policy`` (has a replay buffer), ``n_envs`` (default parallel envs)."""

    name: str
    class_name: str
    off_policy: bool
    n_envs: int

    @property
    def cls(self) -> type:
        import stable_baselines3

        return getattr(stable_baselines3, self.class_name)

    def log_interval(self, n_envs: int) -> int:
        """``learn(log_interval=...)``: PPO counts rollouts (one row each); off-policy SB3 counts episodes
        and dumps once per ``log_interval`` of them, so with ``n_envs`` envs ending together one row per
        ``n_envs`` episodes avoids two rows at the same step count."""
        return n_envs if self.off_policy else 1


ALGOS: dict[str, Algo] = {
    "ppo": Algo("ppo", "PPO", off_policy=False, n_envs=4),
    "sac": Algo("sac", "SAC", off_policy=True, n_envs=1),
    "td3": Algo("td3", "TD3", off_policy=True, n_envs=1),
}
_OWN_KEYS = ("n_envs", "action_noise")  # section keys of this module, not SB3 arguments
_SET_BY_TRAIN = {"self", "policy", "env", "seed", "device", "verbose", "tensorboard_log", "_init_setup_model"}
_NOISES = ("normal", "ornstein_uhlenbeck")
_POSITIVE_INTS = {"ppo": ("n_steps", "batch_size", "n_epochs"),
                  "sac": ("batch_size", "buffer_size", "gradient_steps"),
                  "td3": ("batch_size", "buffer_size", "gradient_steps", "policy_delay")}


def get_algo(name: str) -> Algo:
    if name not in ALGOS:
        raise ParameterError(f"algo must be one of {list(ALGOS)}. Got: {name!r}")
    return ALGOS[name]


def check_section(name: str, section: dict[str, Any]) -> None:
    """Raise :class:`ParameterError` for a key of ``section`` that ``name``'s SB3 class does not take,
    a non-positive count, or a malformed ``action_noise`` / ``n_envs``."""
    algo = get_algo(name)
    accepted = set(inspect.signature(algo.cls.__init__).parameters) - _SET_BY_TRAIN
    own = set(_OWN_KEYS) if algo.off_policy else {"n_envs"}
    unknown = sorted(set(section) - accepted - own)
    if unknown:
        raise ParameterError(f"{name} keys must be keyword arguments of stable_baselines3.{algo.class_name} "
                             f"{sorted(accepted)} or {sorted(own)}. Got: unknown key {unknown[0]!r}")
    for key in _POSITIVE_INTS[name] + ("n_envs",):
        value = section.get(key, 1)
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ParameterError(f"{name}.{key} must be an integer >= 1. Got: {value!r}")
    noise = section.get("action_noise")
    if noise is not None:
        sigma = noise.get("sigma") if isinstance(noise, dict) else None
        if not isinstance(noise, dict) or noise.get("type") not in _NOISES or set(noise) - {"type", "sigma"} or \
                isinstance(sigma, bool) or not isinstance(sigma, (int, float)) or not sigma > 0:
            raise ParameterError(f"{name}.action_noise must be {{type: {' | '.join(_NOISES)}, sigma: <float > 0>}}. "
                                 f"Got: {noise!r}")


def section_n_envs(name: str, section: dict[str, Any]) -> int:
    """Parallel envs of ``name`` when the settings give no top-level ``n_envs``."""
    return int(section.get("n_envs", get_algo(name).n_envs))


def _action_noise(spec: dict[str, Any] | None, action_space) -> Any:
    if spec is None:
        return None
    from stable_baselines3.common.noise import NormalActionNoise, OrnsteinUhlenbeckActionNoise

    mean = np.zeros(action_space.shape, dtype=np.float64)
    sigma = float(spec["sigma"]) * np.ones(action_space.shape, dtype=np.float64)
    return (NormalActionNoise if spec["type"] == "normal" else OrnsteinUhlenbeckActionNoise)(mean, sigma)


def new_model(name: str, section: dict[str, Any], env, *, policy: str, seed: int):
    """A fresh SB3 model of ``name`` on ``env`` (a VecEnv) with ``section``'s keyword arguments."""
    algo = get_algo(name)
    kwargs = {k: v for k, v in section.items() if k not in _OWN_KEYS}
    if algo.off_policy:
        kwargs["action_noise"] = _action_noise(section.get("action_noise"), env.action_space)
    return algo.cls(policy, env, seed=seed, device="cpu", verbose=0, **kwargs)


def load_model(name: str, path: str | Path, env=None, replay_buffer: str | Path | None = None):
    """The model saved at ``path`` (``model.zip`` or a checkpoint); with ``replay_buffer`` (off-policy
    only) its replay buffer is restored too, so a resumed run keeps learning from what it saw."""
    algo = get_algo(name)
    model = algo.cls.load(path, env=env, device="cpu")
    if replay_buffer is not None:
        if not algo.off_policy:
            raise ParameterError(f"replay_buffer must be None for the on-policy {name}. Got: {str(replay_buffer)!r}")
        model.load_replay_buffer(replay_buffer)
    return model
