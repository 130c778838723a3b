"""Bounded disturbance models in joint-acceleration units (rad/s², m/s² for slide joints).

Each model is a :class:`~envs.disturbance_base.Disturbance`: sampled once per physics substep,
held constant within it, ``|w| <= bound`` element-wise. Give its size as ``wbar`` (absolute,
rad/s², scalar or per joint) or ``alpha`` (``wbar = alpha * ddq_max``, needs the joint limits;
the paper uses ``alpha = 0.33``).

Build one by name: ``make_disturbance("uniform", alpha=0.33)`` or
``make_disturbance({"type": "uniform", "wbar": 3.3})``. Unbounded "what if the model is wrong"
stress tests are environment modifications instead: see :mod:`envs.stress_wrappers`.
"""

from __future__ import annotations

import inspect
from collections.abc import Mapping
from typing import Any

import numpy as np

from safe_joints.errors import ParameterError

from .disturbance_base import Disturbance, per_joint, position_ranges

__all__ = [
    "DISTURBANCES",
    "AdversarialDisturbance",
    "ConstantDisturbance",
    "Disturbance",
    "GaussianDisturbance",
    "ImpulseDisturbance",
    "PeriodicDisturbance",
    "UniformDisturbance",
    "WorstCaseDisturbance",
    "ZeroDisturbance",
    "make_disturbance",
    "position_ranges",
]


class ZeroDisturbance(Disturbance):
    """No disturbance: ``w = 0`` (a baseline with the same wrapper stack)."""

    name = "none"
    needs_bound = False

    def __init__(self) -> None:
        super().__init__()

    def _sample(self, rng, q, dq, limits, t):
        return np.zeros_like(q)


class UniformDisturbance(Disturbance):
    """Independent ``w_j ~ U[-wbar_j, wbar_j]`` at every substep (the paper's experiment (a))."""

    name = "uniform"

    def _sample(self, rng, q, dq, limits, t):
        return rng.uniform(-1.0, 1.0, size=self.n) * self.bound


class ConstantDisturbance(Disturbance):
    """A fixed vector ``w = value`` (rad/s²). The bound is ``wbar``/``alpha`` if given, else ``|value|``.

    Raises :class:`ParameterError` at configuration when ``|value|`` exceeds the bound.
    """

    name = "constant"
    needs_bound = False

    def __init__(self, value: Any, wbar: Any = None, alpha: Any = None) -> None:
        if wbar is not None and alpha is not None:
            raise ParameterError(f"constant disturbance must have at most one of wbar, alpha. Got: {wbar}, {alpha}")
        super().__init__(wbar=wbar, alpha=alpha)
        self.value = value

    def configure(self, n_joints: int, ddq_max: Any = None) -> None:
        n = int(n_joints)
        value = per_joint("value", self.value, n, low=-np.inf)
        if self.wbar is None and self.alpha is None:
            self._bound = np.abs(value)
        else:
            super().configure(n, ddq_max)
            if np.any(np.abs(value) > self._bound):
                raise ParameterError(f"value must satisfy |value| <= wbar. Got: value={value}, wbar={self._bound}")
        self._value = value

    def _sample(self, rng, q, dq, limits, t):
        return self._value.copy()


class WorstCaseDisturbance(Disturbance):
    """``w = sign * wbar`` on every joint (the paper's worst case, experiment (b), ``sign = +1``)."""

    name = "worst_case"

    def __init__(self, wbar: Any = None, alpha: Any = None, sign: int = 1) -> None:
        super().__init__(wbar=wbar, alpha=alpha)
        if sign not in (1, -1):
            raise ParameterError(f"sign must be +1 or -1. Got: {sign!r}")
        self.sign = sign

    def _sample(self, rng, q, dq, limits, t):
        return self.sign * self.bound


class AdversarialDisturbance(Disturbance):
    """``w = wbar * sign(dq)``: pushes each joint toward the limit it is moving to.

    A joint at rest (``dq == 0``) is pushed toward its nearer position limit (``+wbar`` on a tie
    and for unlimited joints).
    """

    name = "adversarial"

    def _sample(self, rng, q, dq, limits, t):
        lo, hi = position_ranges(limits, self.n)
        at_rest = np.where(q - lo < hi - q, -1.0, 1.0)
        direction = np.where(dq > 0, 1.0, np.where(dq < 0, -1.0, at_rest))
        return direction * self.bound


class ImpulseDisturbance(Disturbance):
    """Occasional kicks: each joint, each substep, ``±wbar`` (fair sign) with ``probability``, else 0."""

    name = "impulse"

    def __init__(self, wbar: Any = None, alpha: Any = None, probability: float = 0.05) -> None:
        super().__init__(wbar=wbar, alpha=alpha)
        if not (isinstance(probability, (int, float)) and 0.0 <= probability <= 1.0):
            raise ParameterError(f"probability must be a number in [0, 1]. Got: {probability!r}")
        self.probability = probability

    def _sample(self, rng, q, dq, limits, t):
        kick = rng.random(self.n) < self.probability
        sign = np.where(rng.random(self.n) < 0.5, -1.0, 1.0)
        return np.where(kick, sign * self.bound, 0.0)


class PeriodicDisturbance(Disturbance):
    """``w = wbar * sin(2π frequency t + phase)``, evaluated at each substep's start time.

    Args:
        frequency: Hz, ``> 0``.
        phase: rad, scalar or ``(n,)``; None draws one uniform phase in ``[0, 2π)`` per joint at
            every reset.
    """

    name = "periodic"

    def __init__(self, wbar: Any = None, alpha: Any = None, frequency: float = 1.0, phase: Any = None) -> None:
        super().__init__(wbar=wbar, alpha=alpha)
        if not (isinstance(frequency, (int, float)) and np.isfinite(frequency) and frequency > 0):
            raise ParameterError(f"frequency must be a positive number of Hz. Got: {frequency!r}")
        self.frequency = frequency
        self.phase = phase

    def _check(self, n):
        self._phase = np.zeros(n) if self.phase is None else per_joint("phase", self.phase, n, low=-np.inf)

    def _reset_episode(self, rng):
        if self.phase is None:
            self._phase = rng.uniform(0.0, 2.0 * np.pi, size=self.n)

    def _sample(self, rng, q, dq, limits, t):
        return self.bound * np.sin(2.0 * np.pi * self.frequency * t + self._phase)


class GaussianDisturbance(Disturbance):
    """``w ~ N(0, sigma²)`` per joint and substep, clipped to ``±wbar``.

    Args:
        sigma: standard deviation, rad/s², scalar or ``(n,)``; None means ``wbar / 2``.
    """

    name = "gaussian"

    def __init__(self, wbar: Any = None, alpha: Any = None, sigma: Any = None) -> None:
        super().__init__(wbar=wbar, alpha=alpha)
        self.sigma = sigma

    def _check(self, n):
        self._sigma = 0.5 * self.bound if self.sigma is None else per_joint("sigma", self.sigma, n)

    def _sample(self, rng, q, dq, limits, t):
        return rng.normal(0.0, 1.0, size=self.n) * self._sigma


DISTURBANCES: dict[str, type[Disturbance]] = {
    cls.name: cls
    for cls in (
        ZeroDisturbance,
        UniformDisturbance,
        ConstantDisturbance,
        WorstCaseDisturbance,
        AdversarialDisturbance,
        ImpulseDisturbance,
        PeriodicDisturbance,
        GaussianDisturbance,
    )
}


def make_disturbance(spec: str | Mapping[str, Any] | Disturbance = "none", /, **params: Any) -> Disturbance:
    """Build a disturbance from a type name and keyword parameters, or from a spec dict.

    ``spec`` is a name from :data:`DISTURBANCES`, a mapping ``{"type": name, **params}``, or a
    :class:`Disturbance` (returned as is). Keyword ``params`` override the mapping's entries.

    Raises:
        ParameterError: unknown type, unknown or missing parameters (the message names the
            accepted keys), or invalid values.
    """
    if isinstance(spec, Disturbance):
        if params:
            raise ParameterError(f"params must be empty when spec is a Disturbance. Got: {sorted(params)}")
        return spec
    if isinstance(spec, Mapping):
        if "type" not in spec:
            raise ParameterError(f"disturbance spec must have a 'type' key. Got: keys {sorted(spec)}")
        params = {**{k: v for k, v in spec.items() if k != "type"}, **params}
        spec = spec["type"]
    if not isinstance(spec, str) or spec not in DISTURBANCES:
        raise ParameterError(f"disturbance type must be one of {sorted(DISTURBANCES)}. Got: {spec!r}")
    cls = DISTURBANCES[spec]
    accepted = [k for k in inspect.signature(cls.__init__).parameters if k != "self"]
    unknown = sorted(set(params) - set(accepted))
    if unknown:
        raise ParameterError(f"{spec} disturbance keys must be among {accepted}. Got: unknown key {unknown[0]!r}")
    try:
        return cls(**params)
    except TypeError as exc:
        raise ParameterError(f"{spec} disturbance keys must include the required of {accepted}. Got: {exc}") from exc
