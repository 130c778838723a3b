"""A measured ``wbar``: run an env through the robust wrapper and record what it does not realise.

:func:`calibrate_wbar` wraps a MuJoCo env (with whatever disturbance, model mismatch, noise or
delay the user's own wrappers and hooks add) in a robust :class:`~safe_joints.SafeJointsWrapper`,
drives it with a probing policy, and measures at every physics substep the disturbance

    w = (dq_after - dq_before) / h - a     (rad/s², per controlled joint)

with ``a`` the acceleration the wrapper commanded (``info["acceleration"]``). The controller holds
``a`` constant over the substep and the supported integrators advance the velocity by ``h`` times
the substep's acceleration (Euler/implicitfast: ``dq' = dq + h qacc``; RK4: ``h`` times the
weighted mean of the four stage accelerations), so ``w`` is the substep's mean unrealised
acceleration exactly. Substeps in which a control saturated (an impact or a demand beyond the
motors, ``info["saturated"]``) are counted apart: no ``wbar`` makes the bounds absorb those.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np
import numpy.typing as npt

from ..core.admissible import limits_admitting
from ..core.checks import as_count
from ..core.errors import DisturbanceTooLargeError, ParameterError
from ..core.viability import max_wbar as _max_wbar
from ..engine.hooks import SubstepHook
from .wrapper import SafeJointsWrapper

__all__ = ["WbarCalibration", "calibrate_wbar"]

QUANTILES = (0.5, 0.99, 0.999)
_ARRAYS = ("max_abs_w", "recommended_wbar", "max_wbar", "excluded_max_abs_w", "probe_wbar",
           "ddq_max_low", "ddq_max_high", "dq_max_needed", "q_range_needed")


@dataclass(frozen=True, eq=False)
class WbarCalibration:
    """What :func:`calibrate_wbar` measured, per controlled joint (arrays of shape ``(n,)``).

    Attributes:
        joints: names of the controlled joints.
        dt, timestep: control period and physics substep, s; integrator: its name.
        steps, substeps: env steps run and substeps measured (``substeps`` excludes ``excluded``).
        margin: ``recommended_wbar = margin * max_abs_w``.
        max_abs_w: largest measured ``|w|``, rad/s².
        quantile_levels, quantiles: levels and ``(len(levels), n)`` quantiles of ``|w|``, rad/s².
        recommended_wbar: ``margin * max_abs_w``, rad/s².
        max_wbar: the cap the wrapper enforces with ``wbar = recommended_wbar``
            (:func:`~safe_joints.max_wbar` of its narrowed limits at that ``wbar``), rad/s².
        admissible: ``recommended_wbar <= max_wbar`` (bool).
        excluded: substeps left out because a control saturated (from the first saturated substep
            of a step to its end); excluded_max_abs_w: their largest ``|w|``, rad/s².
        probe_wbar: the wrapper's ``wbar`` while probing, rad/s².
        ddq_max_low, ddq_max_high: the ``ddq_max`` interval, rad/s², that makes ``max_wbar >=
            recommended_wbar`` with the other limits unchanged (NaN: none does).
        dq_max_needed: the smallest ``dq_max``, rad/s, that does so with ``ddq_max`` and the range
            unchanged; q_range_needed: the smallest position range ``q_max - q_min``, rad (NaN:
            changing it alone does not help, or the joint is unlimited). These hold the measured
            ``|w|`` fixed: a disturbance that grows with the commanded acceleration (a model
            mismatch) changes with ``ddq_max``, so calibrate again after changing it.
    """

    joints: tuple[str, ...]
    dt: float
    timestep: float
    integrator: str
    steps: int
    substeps: int
    margin: float
    max_abs_w: np.ndarray
    quantile_levels: tuple[float, ...]
    quantiles: np.ndarray
    recommended_wbar: np.ndarray
    max_wbar: np.ndarray
    admissible: np.ndarray
    excluded: int
    excluded_max_abs_w: np.ndarray
    probe_wbar: np.ndarray
    ddq_max_low: np.ndarray
    ddq_max_high: np.ndarray
    dq_max_needed: np.ndarray
    q_range_needed: np.ndarray

    def __post_init__(self) -> None:
        for name in (*_ARRAYS, "quantiles", "admissible"):
            getattr(self, name).setflags(write=False)

    def __eq__(self, other: object) -> bool:
        """Field by field, arrays by value (NaN equal to NaN): ``from_json(c.to_json()) == c``."""
        if not isinstance(other, WbarCalibration):
            return NotImplemented
        for f in fields(self):
            a, b = getattr(self, f.name), getattr(other, f.name)
            if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
                if not np.array_equal(np.asarray(a), np.asarray(b), equal_nan=np.asarray(a).dtype.kind == "f"):
                    return False
            elif a != b:
                return False
        return True

    __hash__ = None  # (mutable arrays inside: not hashable)

    @property
    def all_admissible(self) -> bool:
        """Whether every joint's recommended ``wbar`` is admissible (at most its ``max_wbar``)."""
        return bool(np.all(self.admissible))

    def problems(self) -> list[str]:
        """One sentence per inadmissible joint: by how much, and what would make it admissible."""
        out = []
        for j in np.flatnonzero(~self.admissible):
            fixes = []
            if np.isfinite(self.ddq_max_low[j]):
                fixes.append(f"ddq_max in [{self.ddq_max_low[j]:.4g}, {self.ddq_max_high[j]:.4g}] rad/s²")
            if np.isfinite(self.dq_max_needed[j]):
                fixes.append(f"dq_max >= {self.dq_max_needed[j]:.4g} rad/s")
            if np.isfinite(self.q_range_needed[j]):
                fixes.append(f"a position range >= {self.q_range_needed[j]:.4g} rad")
            fix = " or ".join(fixes) if fixes else "no change of one limit alone (reduce the disturbance)"
            out.append(f"joint {self.joints[j]!r}: recommended wbar {self.recommended_wbar[j]:.4g} exceeds max_wbar "
                       f"{self.max_wbar[j]:.4g} rad/s² by {self.recommended_wbar[j] - self.max_wbar[j]:.4g}; "
                       f"admissible with {fix}")
        return out

    def check(self) -> None:
        """Raise :class:`~safe_joints.DisturbanceTooLargeError` unless every joint is admissible."""
        problems = self.problems()
        if problems:
            raise DisturbanceTooLargeError("the measured wbar must be at most max_wbar on every joint. Got: "
                                           + "; ".join(problems))

    def table(self) -> str:
        """A plain-text table, one row per joint."""
        head = ["joint", "max |w|", *(f"q{100 * level:g}" for level in self.quantile_levels), "recommended",
                "max_wbar", "admissible", "excl. max |w|"]
        rows = [[name, f"{self.max_abs_w[j]:.4g}", *(f"{q:.4g}" for q in self.quantiles[:, j]),
                 f"{self.recommended_wbar[j]:.4g}", f"{self.max_wbar[j]:.4g}", "yes" if self.admissible[j] else "NO",
                 f"{self.excluded_max_abs_w[j]:.4g}"] for j, name in enumerate(self.joints)]
        widths = [max(len(r[c]) for r in [head, *rows]) for c in range(len(head))]
        lines = ["  ".join(cell.rjust(w) for cell, w in zip(r, widths, strict=True)) for r in [head, *rows]]
        lines.append(f"{self.steps} steps, {self.substeps} substeps measured, {self.excluded} excluded (saturated); "
                     f"rad/s², margin {self.margin:g}, {self.integrator}, dt = {self.dt:g} s")
        return "\n".join(lines)

    def to_dict(self) -> dict[str, Any]:
        """The calibration as JSON-ready data (NaN written as null); :meth:`from_dict` reads it back."""
        data: dict[str, Any] = {"joints": list(self.joints), "dt": self.dt, "timestep": self.timestep,
                                "integrator": self.integrator, "steps": self.steps, "substeps": self.substeps,
                                "margin": self.margin, "excluded": self.excluded,
                                "quantile_levels": list(self.quantile_levels),
                                "quantiles": self.quantiles.tolist(), "admissible": self.admissible.tolist()}
        for name in _ARRAYS:  # NaN (no suggestion) is written as null
            data[name] = [None if not np.isfinite(x) else float(x) for x in getattr(self, name)]
        return data

    def to_json(self) -> str:
        """:meth:`to_dict` as indented JSON text."""
        return json.dumps(self.to_dict(), indent=2)

    def save(self, path: str | Path) -> Path:
        """Write :meth:`to_json` to ``path``; returns the path."""
        path = Path(path)
        path.write_text(self.to_json() + "\n")
        return path

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> WbarCalibration:
        """The calibration :meth:`to_dict` wrote; :class:`~safe_joints.ParameterError` for other data."""
        try:
            arrays = {name: np.array([np.nan if x is None else x for x in data[name]], dtype=np.float64)
                      for name in _ARRAYS}
            levels = tuple(float(x) for x in data["quantile_levels"])
            return cls(joints=tuple(data["joints"]), dt=float(data["dt"]), timestep=float(data["timestep"]),
                       integrator=str(data["integrator"]), steps=int(data["steps"]), substeps=int(data["substeps"]),
                       margin=float(data["margin"]), quantile_levels=levels,
                       quantiles=np.array(data["quantiles"], dtype=np.float64).reshape(len(levels), -1),
                       admissible=np.array(data["admissible"], dtype=bool), excluded=int(data["excluded"]), **arrays)
        except (KeyError, TypeError, ValueError) as exc:
            raise ParameterError(f"calibration data must be a dict written by WbarCalibration.to_dict. Got: "
                                 f"{type(exc).__name__}: {exc}") from exc

    @classmethod
    def from_json(cls, text_or_path: str | Path) -> WbarCalibration:
        """From a JSON string or the path of a file written by :meth:`save`."""
        text = str(text_or_path)
        if not text.lstrip().startswith("{"):
            try:
                text = Path(text).read_text()
            except OSError as exc:
                raise ParameterError(f"calibration file must be readable. Got: {text_or_path!s} ({exc})") from exc
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise ParameterError(f"calibration data must be JSON. Got: {exc}") from exc
        if not isinstance(data, dict):
            raise ParameterError(f"calibration data must be a JSON object. Got: {type(data).__name__}")
        return cls.from_dict(data)


class _Recorder(SubstepHook):
    """Velocities of the controlled joints before and after every substep (its own record)."""

    begin_reads_state_only = True  # reads qvel only, so compiled RK4 stages stay possible

    def __init__(self, dofs: np.ndarray, controller: Any, frame_skip: int) -> None:
        self.dofs, self.controller = dofs, controller
        self.before = np.zeros((frame_skip, dofs.size))
        self.after = np.zeros((frame_skip, dofs.size))
        self.saturated = np.zeros(frame_skip, dtype=bool)
        self.done = 0

    def begin_substep(self, model: mujoco.MjModel, data: mujoco.MjData, substep: int) -> None:
        """Record the joints' velocities before the substep."""
        self.before[substep] = data.qvel[self.dofs]

    def end_substep(self, model: mujoco.MjModel, data: mujoco.MjData, substep: int) -> None:
        """Record the joints' velocities after the substep and whether a control saturated."""
        self.after[substep] = data.qvel[self.dofs]
        self.saturated[substep] = self.controller.saturated  # sticky within a step
        self.done = substep + 1


def _check_args(steps: Any, margin: Any, seed: Any, policy: Any, wrapper_kwargs: dict[str, Any]) -> None:
    as_count("steps", steps)
    if isinstance(margin, bool) or not isinstance(margin, (int, float)) or not (np.isfinite(margin) and margin >= 1):
        raise ParameterError(f"margin must be a finite number >= 1. Got: {margin!r}")
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, (int, np.integer))):
        raise ParameterError(f"seed must be an integer or None. Got: {seed!r}")
    if seed is not None and seed < 0:  # numpy's generators take no negative seed
        raise ParameterError(f"seed must be a non-negative integer or None. Got: {seed!r}")
    if policy is not None and not callable(policy):
        raise ParameterError(f"policy must be a callable obs -> action or None. Got: {policy!r}")
    if wrapper_kwargs.get("method", "robust") != "robust":
        raise ParameterError(f"method must be 'robust' (the calibration probes the robust wrapper). "
                             f"Got: {wrapper_kwargs['method']!r}")


def calibrate_wbar(env: gym.Env, *, steps: int = 10_000, policy: Callable[[Any], npt.ArrayLike] | None = None,
                   seed: int | None = 0, margin: float = 1.25, quantiles: tuple[float, ...] = QUANTILES,
                   strict: bool = False, **wrapper_kwargs: Any) -> WbarCalibration:
    """Measure the disturbance the robust wrapper meets on ``env`` and recommend a ``wbar``.

    Args:
        env: a Gymnasium MuJoCo env (any wrappers and substep hooks of the user's around it) not yet
            wrapped by a :class:`~safe_joints.SafeJointsWrapper`.
        steps: env steps to run (episodes are reset when they end).
        policy: callable ``obs -> action`` in the wrapper's action space; default uniform random
            actions from ``seed``.
        seed: seeds the first reset and the default policy.
        margin: ``recommended_wbar = margin * max_abs_w``, ``>= 1``.
        quantiles: levels in ``(0, 1)`` of the reported ``|w|`` quantiles.
        strict: raise :class:`~safe_joints.DisturbanceTooLargeError` when the recommendation is not
            admissible (the message names each joint, the excess and the fixes).
        **wrapper_kwargs: :class:`~safe_joints.SafeJointsWrapper` arguments (``wbar`` while
            probing, default 0; ``dq_max``, ``ddq_max``, ``joints``, margins, ``action``, ...).

    The wrapper is detached from ``env`` afterwards (``env`` itself is not closed).
    """
    _check_args(steps, margin, seed, policy, wrapper_kwargs)
    levels = tuple(float(x) for x in np.atleast_1d(np.asarray(quantiles, dtype=np.float64)))
    if not levels or not all(0.0 < x < 1.0 for x in levels):
        raise ParameterError(f"quantiles must be levels in (0, 1). Got: {quantiles!r}")
    wrapper_kwargs = {k: v for k, v in wrapper_kwargs.items() if k != "method"}
    wrapper = SafeJointsWrapper(env, method="robust", **wrapper_kwargs)
    loop, ctl, sel = wrapper.loop, wrapper.controller, wrapper.selection
    recorder = _Recorder(np.asarray(sel.dof_adr, dtype=np.intp), ctl, loop.frame_skip)
    loop.add(recorder)
    rng = np.random.default_rng(seed)
    space = wrapper.action_space
    measured, excluded = [], []
    h = loop.timestep
    try:
        obs, _ = wrapper.reset(seed=seed)
        for _ in range(int(steps)):
            if policy is None:
                action = rng.uniform(space.low, space.high).astype(space.dtype)
            else:
                action = policy(obs)
            recorder.done = 0
            obs, _, terminated, truncated, info = wrapper.step(action)
            k = recorder.done
            w = (recorder.after[:k] - recorder.before[:k]) / h - info["acceleration"]
            sat = recorder.saturated[:k]
            measured.append(np.abs(w[~sat]))
            excluded.append(np.abs(w[sat]))
            if terminated or truncated:
                obs, _ = wrapper.reset()
    finally:
        loop.remove(recorder)
        loop.remove(ctl)
    n = sel.n
    good = np.concatenate(measured) if measured else np.zeros((0, n))
    bad = np.concatenate(excluded) if excluded else np.zeros((0, n))
    max_abs_w = good.max(axis=0) if len(good) else np.zeros(n)
    quant = np.quantile(good, levels, axis=0) if len(good) else np.zeros((len(levels), n))
    recommended = float(margin) * max_abs_w
    # The cap the robust wrapper enforces at wbar = recommended: its limits depend on wbar (an
    # estimated ddq_max is capped by it). A non-robust wrapper computes those limits without
    # checking the cap; it is detached at once.
    check = SafeJointsWrapper(env, method="viability", **{**wrapper_kwargs, "wbar": recommended})
    check.loop.remove(check.controller)
    cap = _max_wbar(check.bound_limits, check.dt)
    admissible = recommended <= cap * (1 + 1e-12)
    half_h = 0.5 * h if loop.semi_implicit else 0.0
    fixes = limits_admitting(check.bound_limits, check.joint_limits, np.asarray(sel.limited, dtype=bool), check.dt,
                             half_h, check.velocity_margin, recommended)
    result = WbarCalibration(
        joints=tuple(sel.names), dt=float(loop.dt), timestep=float(h), integrator=loop.integrator, steps=int(steps),
        substeps=int(len(good)), margin=float(margin), max_abs_w=max_abs_w, quantile_levels=levels, quantiles=quant,
        recommended_wbar=recommended, max_wbar=cap, admissible=admissible, excluded=int(len(bad)),
        excluded_max_abs_w=bad.max(axis=0) if len(bad) else np.zeros(n), probe_wbar=wrapper.wbar.copy(),
        ddq_max_low=fixes.ddq_max_low, ddq_max_high=fixes.ddq_max_high, dq_max_needed=fixes.dq_max_needed,
        q_range_needed=fixes.q_range_needed)
    if strict:
        result.check()
    return result
