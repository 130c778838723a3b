"""Bounded disturbance models in joint-acceleration units (rad/s², m/s² for slide joints).

Each model is a :class:`~envs.disturbance_base.Disturbance`: sampled once per physics substep,
held constant within it, ``|w| <= bound`` element-wise. Give its size as ``wbar`` (absolute,
rad/s², scalar or per joint) or ``wbar_fraction`` (``wbar = wbar_fraction * ddq_max``, needs the joint
limits; the paper uses 0.33, its alpha).

Build one by name: ``make_disturbance("uniform", wbar_fraction=0.33)`` or
``make_disturbance({"type": "uniform", "wbar": 3.3})``. Unbounded "what if the model is wrong"
stress tests are environment modifications instead: see :mod:`envs.stress_wrappers`.
"""

from __future__ import annotations

import inspect
from collections.abc import Mapping
from typing import Any, NamedTuple

import numpy as np
from numba import njit

from safe_joints import ParameterError

from .disturbance_base import Disturbance, per_joint, position_ranges, refuse_renamed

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
    "SubstepDraws",
    "compiled_draws",
    "draw_step",
    "sample_substep",
]


class _Drawn(Disturbance):
    """A model whose samples do not depend on the state, so a whole env step's samples can be drawn
    at once (:meth:`_block`); one substep's sample is a block of one row (the same random stream)."""

    def _block(self, rng: np.random.Generator, k: int) -> np.ndarray:
        """``(k, n)`` samples for ``k`` consecutive substeps, rad/s² (before clipping to the bound)."""
        raise NotImplementedError

    def _sample(self, rng, q, dq, limits, t):
        return self._block(rng, 1)[0]


@njit(cache=True)
def _toward_limits(q, dq, lo, hi, bound, out):
    """``out = bound * direction``: the sign of ``dq``, or at rest the side of the nearer position limit
    (+1 on a tie and for unlimited joints); all ``(n,)``."""
    for j in range(q.shape[0]):
        if dq[j] > 0:
            out[j] = bound[j]
        elif dq[j] < 0:
            out[j] = -bound[j]
        else:
            out[j] = -bound[j] if q[j] - lo[j] < hi[j] - q[j] else bound[j]


class ZeroDisturbance(_Drawn):
    """No disturbance: ``w = 0`` (a baseline with the same wrapper stack)."""

    name = "none"
    needs_bound = False

    def __init__(self) -> None:
        super().__init__()

    def _block(self, rng, k):
        return np.zeros((k, self.n))


class UniformDisturbance(_Drawn):
    """Independent ``w_j ~ U[-wbar_j, wbar_j]`` at every substep (the paper's experiment (a))."""

    name = "uniform"

    def _block(self, rng, k):
        return rng.uniform(-1.0, 1.0, size=(k, self.n)) * self.bound


class ConstantDisturbance(_Drawn):
    """A fixed vector ``w = value`` (rad/s²). The bound is ``wbar``/``wbar_fraction`` if given, else ``|value|``.

    Raises :class:`ParameterError` at configuration when ``|value|`` exceeds the bound.
    """

    name = "constant"
    needs_bound = False

    def __init__(self, value: Any, wbar: Any = None, wbar_fraction: Any = None) -> None:
        if wbar is not None and wbar_fraction is not None:
            raise ParameterError(f"constant disturbance must have at most one of wbar, wbar_fraction. Got: {wbar}, "
                                 f"{wbar_fraction}")
        super().__init__(wbar=wbar, wbar_fraction=wbar_fraction)
        self.value = value

    def configure(self, n_joints: int, ddq_max: Any = None) -> None:
        n = int(n_joints)
        value = per_joint("value", self.value, n, low=-np.inf)
        if self.wbar is None and self.wbar_fraction is None:
            self._bound = np.abs(value)
        else:
            super().configure(n, ddq_max)
            if np.any(np.abs(value) > self._bound):
                raise ParameterError(f"value must satisfy |value| <= wbar. Got: value={value}, wbar={self._bound}")
        self._value = value

    def _block(self, rng, k):
        return np.tile(self._value, (k, 1))


class WorstCaseDisturbance(_Drawn):
    """``w = sign * wbar`` on every joint (the paper's worst case, experiment (b), ``sign = +1``)."""

    name = "worst_case"

    def __init__(self, wbar: Any = None, wbar_fraction: Any = None, sign: int = 1) -> None:
        super().__init__(wbar=wbar, wbar_fraction=wbar_fraction)
        if sign not in (1, -1):
            raise ParameterError(f"sign must be +1 or -1. Got: {sign!r}")
        self.sign = sign

    def _block(self, rng, k):
        return np.tile(self.sign * self.bound, (k, 1))


class AdversarialDisturbance(Disturbance):
    """``w = wbar * sign(dq)``: pushes each joint toward the limit it is moving to.

    A joint at rest (``dq == 0``) is pushed toward its nearer position limit (``+wbar`` on a tie
    and for unlimited joints).
    """

    name = "adversarial"

    def _sample(self, rng, q, dq, limits, t):
        lo, hi = position_ranges(limits, self.n)
        out = np.empty(self.n)
        _toward_limits(q, dq, lo, hi, self.bound, out)
        return out


class ImpulseDisturbance(_Drawn):
    """Occasional kicks: each joint, each substep, ``±wbar`` (fair sign) with ``probability``, else 0."""

    name = "impulse"

    def __init__(self, wbar: Any = None, wbar_fraction: Any = None, probability: float = 0.05) -> None:
        super().__init__(wbar=wbar, wbar_fraction=wbar_fraction)
        if not (isinstance(probability, (int, float)) and 0.0 <= probability <= 1.0):
            raise ParameterError(f"probability must be a number in [0, 1]. Got: {probability!r}")
        self.probability = probability

    def _block(self, rng, k):
        u = rng.random((k, 2, self.n))  # per substep: n kick draws, then n sign draws
        kick = u[:, 0] < self.probability
        sign = np.where(u[:, 1] < 0.5, -1.0, 1.0)
        return np.where(kick, sign * self.bound, 0.0)


class PeriodicDisturbance(Disturbance):
    """``w = wbar * sin(2π frequency t + phase)``, evaluated at each substep's start time.

    Args:
        frequency: Hz, ``> 0``.
        phase: rad, scalar or ``(n,)``; None draws one uniform phase in ``[0, 2π)`` per joint at
            every reset.
    """

    name = "periodic"

    def __init__(self, wbar: Any = None, wbar_fraction: Any = None, frequency: float = 1.0, phase: Any = None) -> None:
        super().__init__(wbar=wbar, wbar_fraction=wbar_fraction)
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


class GaussianDisturbance(_Drawn):
    """``w ~ N(0, sigma²)`` per joint and substep, clipped to ``±wbar``.

    Args:
        sigma: standard deviation, rad/s², scalar or ``(n,)``; None means ``wbar / 2``.
    """

    name = "gaussian"

    def __init__(self, wbar: Any = None, wbar_fraction: Any = None, sigma: Any = None) -> None:
        super().__init__(wbar=wbar, wbar_fraction=wbar_fraction)
        self.sigma = sigma

    def _check(self, n):
        self._sigma = 0.5 * self.bound if self.sigma is None else per_joint("sigma", self.sigma, n)

    def _block(self, rng, k):
        return rng.normal(0.0, 1.0, size=(k, self.n)) * self._sigma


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
    refuse_renamed(params)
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


class SubstepDraws(NamedTuple):
    """A disturbance's samples for one env step of ``K`` substeps, for the compiled substep loop
    (:class:`safe_joints.engine.substeps.CompiledWork`): drawn in Python before the step from the env's
    ``np_random`` (:func:`draw_step`), consumed by :func:`sample_substep` at each substep's start."""

    block: np.ndarray  # (K, n) samples of a state-independent model, rad/s² (unused when toward_limits)
    toward_limits: bool  # True: w = bound * direction to the limit the joint moves to (adversarial)
    bound: np.ndarray  # (n,) |w| <= bound, rad/s²
    lo: np.ndarray  # (n,) position range of the joints (±inf when unlimited)
    hi: np.ndarray  # (n,)
    qadr: np.ndarray  # (n,) intp, qpos addresses
    dofs: np.ndarray  # (n,) intp, dof addresses
    q: np.ndarray  # (n,) scratch: the joints' state at the substep's start
    dq: np.ndarray  # (n,) scratch
    w: np.ndarray  # (n,) scratch
    samples: np.ndarray  # (K, n) the samples used, rad/s²


def compiled_draws(disturbance: Disturbance, qpos_ids: np.ndarray, dof_ids: np.ndarray, ranges: np.ndarray,
                   n_substeps: int) -> SubstepDraws | None:
    """Buffers to run ``disturbance`` compiled for steps of ``n_substeps`` substeps, or None when it
    cannot be (its samples depend on time, or a subclass overrides the sampling)."""
    cls = type(disturbance)
    if cls.sample is not Disturbance.sample:
        return None
    toward = cls._sample is AdversarialDisturbance._sample
    if not toward and not (isinstance(disturbance, _Drawn) and cls._sample is _Drawn._sample):
        return None
    n = len(dof_ids)
    lo, hi = position_ranges(ranges, n)
    return SubstepDraws(np.zeros((n_substeps, n)), toward, disturbance.bound.copy(), lo.copy(), hi.copy(),
                        np.asarray(qpos_ids, np.intp), np.asarray(dof_ids, np.intp), np.zeros(n), np.zeros(n),
                        np.zeros(n), np.zeros((n_substeps, n)))


def draw_step(disturbance: Disturbance, rng: np.random.Generator, draws: SubstepDraws) -> None:
    """Draw the coming step's samples into ``draws`` (the same numbers, in the same order, as one
    :meth:`~Disturbance.sample` call per substep would draw)."""
    draws.bound[:] = disturbance.bound
    if not draws.toward_limits:
        draws.block[:] = disturbance._block(rng, draws.block.shape[0])


@njit(cache=True)
def sample_substep(draws, k, qpos, qvel, time, accel):
    """The sample of substep ``k``: into ``draws.samples[k]`` and ``accel[dofs]`` (``(nv,)``), clipped to the bound."""
    n = draws.dofs.shape[0]
    w = draws.w
    if draws.toward_limits:
        for j in range(n):
            draws.q[j] = qpos[draws.qadr[j]]
            draws.dq[j] = qvel[draws.dofs[j]]
        _toward_limits(draws.q, draws.dq, draws.lo, draws.hi, draws.bound, w)
    else:
        for j in range(n):
            w[j] = draws.block[k, j]
    for j in range(n):
        x = min(max(w[j], -draws.bound[j]), draws.bound[j])
        draws.samples[k, j] = x
        accel[draws.dofs[j]] = x
