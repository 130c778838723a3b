"""Training settings: one dataclass, per-env YAML defaults, command-line overrides, validation.

Precedence (later wins): :class:`TrainConfig` defaults < ``train/configs/default.yaml`` <
``train/configs/<env name>.yaml`` (the env id without its namespace, e.g. ``ArmReach-v0.yaml``
for ``SafeJoints/ArmReach-v0``) < an optional ``--config`` file < command-line flags. Dict
settings (the algorithm sections ``ppo``/``sac``/``td3``, ``wrapper``, ``env_kwargs``) are merged key by key.

``wbar_fraction`` is the disturbance bound as a *fraction* of each joint's acceleration limit (the
paper's ``alpha``): the disturbance applied to the simulation and the bound the robust wrapper
is designed for are both ``wbar = wbar_fraction * ddq_max`` (rad/s², per joint; ``wbar`` is always
absolute, as in ``safe_joints``).
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from envs.disturbance_base import refuse_renamed
from safe_joints import ParameterError

from .algos import ALGOS, check_section, get_algo, section_n_envs

__all__ = [
    "ACTIONS",
    "CONFIG_DIR",
    "METHODS",
    "VEC_KINDS",
    "TrainConfig",
    "check_wbar_fraction",
    "load_config",
    "parse_assignments",
    "run_name",
]

METHODS = ("none", "naive", "viability", "robust")
VEC_KINDS = ("dummy", "subproc")
ACTIONS = ("acceleration", "native")
PROJECTIONS = ("clip", "scale")
WRAPPER_KEYS = ("dq_max", "ddq_max", "joints", "unviable_reset", "position_margin", "velocity_margin")
CONFIG_DIR = Path(__file__).resolve().parent / "configs"
RESIDUAL_KEYS = ("kp", "kd", "scale")
_DICT_FIELDS = ("disturbance_kwargs", "env_kwargs", "wrapper", "residual", *ALGOS)


@dataclass
class TrainConfig:
    """Everything needed to (re)build a training run; saved as ``config.json`` in the run dir.

    Attributes:
        env_id: Gymnasium id (``SafeJoints/...`` or any MuJoCo id such as ``Pusher-v5``).
        algo: ``ppo``, ``sac`` or ``td3`` (:data:`train.algos.ALGOS`).
        method: ``none`` (the env as is, native actions), ``naive``, ``viability`` or ``robust``
            (``safe_joints.SafeJointsWrapper`` with that method).
        wbar_fraction: disturbance bound as a fraction of ``ddq_max`` (``alpha``, in ``[0, 1)``).
        disturbance: ``envs`` disturbance type (``uniform``, ``worst_case``, ...) or ``none``.
        disturbance_kwargs: extra parameters of the disturbance model (e.g. ``probability``).
        action: wrapper action mode, ``acceleration`` or ``native`` (ignored for ``none``).
        projection: wrapper projection, ``clip`` or ``scale``.
        timesteps: total env steps of the run (kept across ``--resume``).
        n_envs: parallel environments (None: the algorithm section's ``n_envs``, else its default);
            vec: ``dummy`` or ``subproc``.
        seed: seed of the policy and the environments (env ``i`` gets ``seed + i``).
        out: folder holding run folders; run_name: folder name (default from :func:`run_name`).
        env_kwargs: keyword arguments of ``gymnasium.make``.
        wrapper: extra ``SafeJointsWrapper`` keyword arguments (``dq_max``, ``ddq_max``, ``joints``,
            ``unviable_reset``, ``position_margin``, ``velocity_margin``); ``dq_max``/``ddq_max``/``joints``
            also define the monitored limits.
        ppo, sac, td3: keyword arguments of ``stable_baselines3.PPO`` / ``SAC`` / ``TD3`` (plus
            ``n_envs`` and, off-policy, ``action_noise``: :mod:`train.algos`); only ``algo``'s is used.
        policy: SB3 policy name.
        checkpoint_every: env steps between checkpoints.
        rescale_action: present a native ``Box`` action space as ``[-1, 1]`` to the agent.
        stress: specs of ``envs.make_stress_wrapper`` applied on top of the safety wrapper.
        torch_threads: ``torch.set_num_threads`` of the training process.
        limits: resolved nominal limits and disturbance bounds (filled in by ``train.make``).
        residual: the gains ``{kp: 1/s², kd: 1/s}`` (``kd`` default ``2 sqrt(kp)``) of the PD law on the
            clipped target (``envs.ReachPD``) that the policy's action, times ``scale`` (default 1), is added
            to (``envs.ResidualAction``, just outside the safety wrapper, acceleration actions); empty: the
            policy's action as it is.
        wbar: absolute per-joint bound of the robust wrapper, rad/s², ``{joint name: value}``
            (``--wbar-from runs/calibrate``); replaces ``wbar_fraction * ddq_max`` for the wrapper only
            (the applied disturbance keeps ``wbar_fraction``). Formerly ``wrapper_wbar``.
    """

    env_id: str = "SafeJoints/ArmReach-v0"
    algo: str = "ppo"
    method: str = "robust"
    wbar_fraction: float = 0.33
    disturbance: str = "uniform"
    disturbance_kwargs: dict[str, Any] = field(default_factory=dict)
    action: str = "acceleration"
    projection: str = "clip"
    timesteps: int = 300_000
    n_envs: int | None = None
    seed: int = 0
    vec: str = "dummy"
    out: str = "runs"
    run_name: str | None = None
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    wrapper: dict[str, Any] = field(default_factory=dict)
    ppo: dict[str, Any] = field(default_factory=dict)
    sac: dict[str, Any] = field(default_factory=dict)
    td3: dict[str, Any] = field(default_factory=dict)
    policy: str = "MlpPolicy"
    checkpoint_every: int = 50_000
    rescale_action: bool = True
    stress: list[Any] = field(default_factory=list)
    torch_threads: int = 1
    limits: dict[str, Any] | None = None
    wbar: dict[str, float] | None = None
    residual: dict[str, Any] = field(default_factory=dict)

    # ------------------------------------------------------------------ derived
    @property
    def name(self) -> str:
        return self.run_name or run_name(self)

    @property
    def algo_kwargs(self) -> dict[str, Any]:
        """The section of ``algo`` (``ppo``, ``sac`` or ``td3``)."""
        return getattr(self, self.algo)

    @property
    def run_dir(self) -> Path:
        return Path(self.out) / self.name

    # ------------------------------------------------------------------ (de)serialisation
    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any], source: str = "config") -> TrainConfig:
        _check_keys(data, source)
        return cls(**data).validated()

    @classmethod
    def from_run(cls, run_dir: str | Path) -> TrainConfig:
        path = Path(run_dir) / "config.json"
        if not path.is_file():
            raise ParameterError(f"run directory must contain config.json. Got: {str(run_dir)!r}")
        return cls.from_dict(_upgrade_run_config(json.loads(path.read_text())), source=str(path))

    def save(self, run_dir: str | Path | None = None) -> Path:
        path = Path(run_dir or self.run_dir) / "config.json"
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(self.to_dict(), indent=2, sort_keys=True) + "\n")
        return path

    def replace(self, **changes: Any) -> TrainConfig:
        return dataclasses.replace(self, **changes).validated()

    # ------------------------------------------------------------------ validation
    def validated(self) -> TrainConfig:
        """Check every option; raise :class:`ParameterError` ``"X must ... Got: ..."``. Returns self."""
        get_algo(self.algo)
        _choice("method", self.method, METHODS)
        _choice("vec", self.vec, VEC_KINDS)
        _choice("action", self.action, ACTIONS)
        _choice("projection", self.projection, PROJECTIONS)
        if not isinstance(self.env_id, str) or not self.env_id:
            raise ParameterError(f"env_id must be a Gymnasium environment id. Got: {self.env_id!r}")
        if not isinstance(self.disturbance, str) or not self.disturbance:
            raise ParameterError(f"disturbance must be a disturbance type name. Got: {self.disturbance!r}")
        check_wbar_fraction(self.wbar_fraction)
        self.wbar_fraction = float(self.wbar_fraction)
        for name in _DICT_FIELDS:
            if not isinstance(getattr(self, name), dict):
                raise ParameterError(f"{name} must be a mapping of keyword arguments. Got: {getattr(self, name)!r}")
        for name in ALGOS:
            check_section(name, getattr(self, name))
        if self.n_envs is None:
            self.n_envs = section_n_envs(self.algo, self.algo_kwargs)
        for name, low in (("timesteps", 1), ("n_envs", 1), ("checkpoint_every", 1), ("torch_threads", 1),
                          ("seed", 0)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < low:
                raise ParameterError(f"{name} must be an integer >= {low}. Got: {value!r}")
        unknown = sorted(set(self.wrapper) - set(WRAPPER_KEYS))
        if unknown:
            raise ParameterError(f"wrapper keys must be among {list(WRAPPER_KEYS)} (method, wbar_fraction, action and "
                                 f"projection are settings of their own). Got: unknown key {unknown[0]!r}")
        clash = sorted({"wbar", "wbar_fraction", "alpha"} & set(self.disturbance_kwargs))
        if clash:
            raise ParameterError(f"disturbance_kwargs must not set the bound (wbar_fraction is a setting of its own, "
                                 f"a fraction of ddq_max). Got: {clash[0]!r}")
        if not isinstance(self.stress, list):
            raise ParameterError(f"stress must be a list of stress-wrapper specs. Got: {self.stress!r}")
        if self.run_name is not None and (not isinstance(self.run_name, str) or "/" in self.run_name
                                          or self.run_name in ("", ".", "..")):
            raise ParameterError(f"run_name must be a plain folder name. Got: {self.run_name!r}")
        if self.wbar is not None:
            self.wbar = _check_wbar(self.wbar)
        if self.residual:
            _check_residual(self)
        return self


def _check_residual(cfg: TrainConfig) -> None:
    from envs.residual import ReachPD, check_scale  # (envs imports gymnasium: only when a residual is set)

    unknown = sorted(set(cfg.residual) - set(RESIDUAL_KEYS))
    if unknown:
        raise ParameterError(f"residual keys must be among {list(RESIDUAL_KEYS)} (the PD law's gains, the "
                             f"residual's scale). Got: unknown key {unknown[0]!r}")
    if "kp" not in cfg.residual:
        raise ParameterError(f"residual must give kp (the PD law's gain, 1/s²). Got: keys {sorted(cfg.residual)}")
    ReachPD(kp=cfg.residual["kp"], kd=cfg.residual.get("kd")).checked()
    check_scale(cfg.residual.get("scale", 1.0))
    if cfg.method == "none" or cfg.action != "acceleration":
        raise ParameterError(f"residual needs a safety method with acceleration actions (the PD law is an "
                             f"acceleration; train.compare: --methods robust). Got: method {cfg.method!r}, "
                             f"action {cfg.action!r}")
    if cfg.wrapper.get("joints") is not None:
        raise ParameterError(f"residual needs the wrapper to guard the env's own joints (the PD law acts on the "
                             f"joints of its joint_limits). Got: wrapper.joints {cfg.wrapper['joints']!r}")


def _check_wbar(value: Any) -> dict[str, float]:
    bad = not isinstance(value, dict) or not all(
        isinstance(k, str) and isinstance(v, (int, float)) and not isinstance(v, bool) and 0.0 <= v < float("inf")
        for k, v in value.items())
    if bad or not value:
        raise ParameterError(f"wbar must map joint names to finite wbar >= 0 (rad/s², absolute; a bound as a fraction "
                             f"of ddq_max is wbar_fraction). Got: {value!r}")
    return {k: float(v) for k, v in value.items()}


#: old setting -> (new setting, what it is): refused with a message naming the new one
RENAMED_SETTINGS = {
    "alpha": ("wbar_fraction", "the disturbance bound as a fraction of ddq_max"),
    "wrapper_wbar": ("wbar", "the robust wrapper's absolute per-joint bound, {joint: rad/s^2}"),
}


# every algorithm of train/algos.py has its settings section here (one field per algorithm, same name)
assert set(ALGOS) <= {f.name for f in dataclasses.fields(TrainConfig)}, "TrainConfig lacks an algorithm section"


def _choice(name: str, value: Any, allowed: tuple[str, ...]) -> None:
    if value not in allowed:
        raise ParameterError(f"{name} must be one of {list(allowed)}. Got: {value!r}")


def check_wbar_fraction(value: Any, name: str = "wbar_fraction") -> None:
    """Raise :class:`ParameterError` unless ``value`` is a fraction of ``ddq_max`` in ``[0, 1)``."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0.0 <= value < 1.0:
        raise ParameterError(f"{name} must be a fraction of ddq_max in [0, 1) (the paper's alpha, e.g. 0.33; the "
                             f"disturbance bound is wbar = {name} * ddq_max rad/s^2). Got: {value!r}")


def _upgrade_run_config(data: Any) -> Any:
    """A ``config.json`` written before ``algo`` existed (PPO, and its ``wbar`` was the fraction), or
    before ``wrapper_wbar`` became ``wbar``."""
    if isinstance(data, dict) and "algo" not in data and "wbar" in data and "wbar_fraction" not in data:
        data = {**data, "algo": "ppo", "wbar_fraction": data["wbar"]}
        del data["wbar"]
        if isinstance(data.get("limits"), dict) and "alpha" in data["limits"]:
            data["limits"] = {**data["limits"], "wbar_fraction": data["limits"]["alpha"]}
            del data["limits"]["alpha"]
    if isinstance(data, dict) and "wrapper_wbar" in data and "wbar" not in data:
        data = {**data, "wbar": data["wrapper_wbar"]}
        del data["wrapper_wbar"]
    return data


def _check_keys(data: Any, source: str) -> None:
    if not isinstance(data, dict):
        raise ParameterError(f"{source} must hold a mapping of settings. Got: {type(data).__name__}")
    refuse_renamed(data, RENAMED_SETTINGS)
    known = [f.name for f in dataclasses.fields(TrainConfig)]
    unknown = sorted(set(data) - set(known))
    if unknown:
        raise ParameterError(f"{source} keys must be among {known}. Got: unknown key {unknown[0]!r}")


def run_name(cfg: TrainConfig) -> str:
    """``<env>_<algo>_<method>_wbarfrac<wbar_fraction>_<disturbance>_s<seed>``, e.g.
    ``ArmReach-v0_sac_robust_wbarfrac0.33_uniform_s0``; after the method ``_native`` for native actions and
    ``_residual-kp16-scale0.25`` for a residual policy (its settings)."""
    env = cfg.env_id.split("/")[-1]
    action = "_native" if cfg.method != "none" and cfg.action == "native" else ""
    if cfg.residual:  # its settings in the name: runs with other gains or scales get other folders
        action += "_residual" + "".join(f"-{k}{cfg.residual[k]:g}" for k in RESIDUAL_KEYS if k in cfg.residual)
    return f"{env}_{cfg.algo}_{cfg.method}{action}_wbarfrac{cfg.wbar_fraction:g}_{cfg.disturbance}_s{cfg.seed}"


def _read_yaml(path: Path) -> dict[str, Any]:
    try:
        data = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as exc:
        raise ParameterError(f"config file must be valid YAML. Got: {path}: {exc}") from exc
    _check_keys(data, str(path))
    return data


def _merge(base: dict[str, Any], extra: dict[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for key, value in extra.items():
        if key in _DICT_FIELDS and isinstance(out.get(key), dict) and isinstance(value, dict):
            out[key] = {**out[key], **value}
        else:
            out[key] = value
    return out


def env_config_file(env_id: str, config_dir: Path = CONFIG_DIR) -> Path | None:
    """``configs/<env name>.yaml`` for ``env_id`` when it exists."""
    path = config_dir / f"{env_id.split('/')[-1]}.yaml"
    return path if path.is_file() else None


def load_config(env_id: str, overrides: dict[str, Any] | None = None, *, config_file: str | Path | None = None,
                config_dir: Path = CONFIG_DIR) -> TrainConfig:
    """Resolve the settings of a run: defaults, YAML files, then ``overrides`` (CLI flags, not None)."""
    merged: dict[str, Any] = {}
    files = [config_dir / "default.yaml", env_config_file(env_id, config_dir)]
    if config_file is not None:
        if not Path(config_file).is_file():
            raise ParameterError(f"config file must exist. Got: {str(config_file)!r}")
        files.append(Path(config_file))
    for path in files:
        if path is not None and path.is_file():
            merged = _merge(merged, _read_yaml(path))
    merged = _merge(merged, {k: v for k, v in (overrides or {}).items() if v is not None})
    merged["env_id"] = env_id
    return TrainConfig.from_dict(merged, source="settings")


def parse_assignments(items: list[str] | None, option: str) -> dict[str, Any]:
    """``["n_steps=64", "policy_kwargs={net_arch: [32]}"]`` -> a dict, values parsed as YAML."""
    out: dict[str, Any] = {}
    for item in items or []:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise ParameterError(f"{option} must be given as KEY=VALUE. Got: {item!r}")
        try:
            out[key.strip()] = yaml.safe_load(value)
        except yaml.YAMLError as exc:
            raise ParameterError(f"{option} value must be valid YAML. Got: {item!r}") from exc
    return out
