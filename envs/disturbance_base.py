"""The base class of joint-acceleration disturbances, and its size convention.

A disturbance adds ``w`` to the joint accelerations: ``ddq = a + w`` (rad/s², m/s² for slide
joints), sampled once per physics substep and held constant within it. Every model satisfies
``|w| <= bound`` element-wise, the assumption of the robust bounds.

Size convention: give either ``wbar`` (absolute, rad/s², scalar or one value per joint) or
``wbar_fraction`` (a fraction of the joints' acceleration limits: ``wbar = wbar_fraction * ddq_max``,
element-wise, which needs the limits; :class:`~envs.DisturbanceWrapper` takes them from
``env.unwrapped.joint_limits``). The paper's experiments use ``wbar_fraction = 0.33`` (its alpha).
The old keyword ``alpha`` is refused with a :class:`ParameterError` naming ``wbar_fraction``.
"""

from __future__ import annotations

import inspect
from typing import Any, ClassVar

import numpy as np

from safe_joints import ParameterError, as_per_joint

__all__ = ["Disturbance", "per_joint", "position_ranges", "refuse_renamed"]

#: old keyword -> (new keyword, what the new one is); see :func:`refuse_renamed`
RENAMED = {"alpha": ("wbar_fraction", "the disturbance bound as a fraction of ddq_max")}


def refuse_renamed(params: Any, renamed: dict[str, tuple[str, str]] = RENAMED) -> None:
    """Raise :class:`ParameterError` when ``params`` (a mapping of keywords or settings) uses an old name,
    e.g. ``"alpha was renamed: pass wbar_fraction (the disturbance bound as a fraction of ddq_max). Got:
    alpha=0.3"``."""
    for old, (new, what) in renamed.items():
        if old in params:
            raise ParameterError(f"{old} was renamed: pass {new} ({what}). Got: {old}={params[old]!r}")


def per_joint(name: str, value: Any, n: int, *, low: float = 0.0, high: float = np.inf) -> np.ndarray:
    """``value`` (scalar or ``(n,)``) as a float array ``(n,)`` checked to lie in ``[low, high]``."""
    arr = as_per_joint(name, value, n)
    if not np.all(np.isfinite(arr)) or np.any(arr < low) or np.any(arr > high):
        raise ParameterError(f"{name} must be finite and within [{low}, {high}]. Got: {value!r}")
    return arr


def position_ranges(limits: Any, n: int) -> tuple[np.ndarray, np.ndarray]:
    """``(q_lo, q_hi)``, each ``(n,)``, from a ``JointLimits``, an ``(n, 2)`` range array or None."""
    if limits is None:
        return np.full(n, -np.inf), np.full(n, np.inf)
    if hasattr(limits, "q_min"):
        return np.asarray(limits.q_min, dtype=np.float64), np.asarray(limits.q_max, dtype=np.float64)
    ranges = np.asarray(limits, dtype=np.float64).reshape(n, 2)
    return ranges[:, 0], ranges[:, 1]


class Disturbance:
    """Base class: a joint-acceleration disturbance ``w`` with ``|w| <= bound``.

    Args:
        wbar: disturbance bound, rad/s², scalar or ``(n,)``, ``>= 0``.
        wbar_fraction: bound as a fraction of ``ddq_max`` (``wbar = wbar_fraction * ddq_max``), in
            ``[0, 1)``. Give one of ``wbar`` / ``wbar_fraction``.

    Lifecycle: :meth:`reset` at every episode start (fixes ``n`` and the bound, draws
    per-episode parameters from ``rng``), then :meth:`sample` once per physics substep.
    """

    name: ClassVar[str] = ""
    needs_bound: ClassVar[bool] = True

    def __new__(cls, *args: Any, **kwargs: Any) -> Disturbance:
        refuse_renamed(kwargs)  # before __init__, whose signature no longer has the old names
        return super().__new__(cls)

    def __init__(self, wbar: Any = None, wbar_fraction: Any = None) -> None:
        if self.needs_bound and (wbar is None) == (wbar_fraction is None):
            raise ParameterError(
                f"{self.name} disturbance must be given exactly one of wbar (rad/s²) or wbar_fraction (fraction "
                f"of ddq_max). Got: wbar={wbar!r}, wbar_fraction={wbar_fraction!r}"
            )
        self.wbar = wbar
        self.wbar_fraction = wbar_fraction
        self._bound: np.ndarray | None = None

    # ------------------------------------------------------------------ configuration
    @property
    def config(self) -> dict[str, Any]:
        """The spec that rebuilds this disturbance with :func:`make_disturbance`."""
        params = inspect.signature(type(self).__init__).parameters
        return {"type": self.name, **{k: getattr(self, k) for k in params if k != "self"}}

    def configure(self, n_joints: int, ddq_max: Any = None) -> None:
        """Fix the number of joints and resolve the bound (``wbar_fraction`` needs ``ddq_max``, ``(n,)``)."""
        n = int(n_joints)
        if self.wbar_fraction is not None:
            if ddq_max is None:
                raise ParameterError(
                    f"wbar_fraction must come with known acceleration limits (env.unwrapped.joint_limits). Got: "
                    f"wbar_fraction={self.wbar_fraction!r} for an env without joint_limits; give wbar in rad/s² "
                    f"instead"
                )
            fraction = per_joint("wbar_fraction", self.wbar_fraction, n, high=np.nextafter(1.0, 0.0))
            self._bound = fraction * per_joint("ddq_max", ddq_max, n)
        elif self.wbar is not None:
            self._bound = per_joint("wbar", self.wbar, n)
        else:
            self._bound = np.zeros(n)
        self._check(n)

    def _check(self, n: int) -> None:
        """Validate model-specific parameters once ``n`` and the bound are known."""

    @property
    def bound(self) -> np.ndarray:
        """Per-joint bound on ``|w|``, rad/s², shape ``(n,)`` (known after :meth:`configure`)."""
        if self._bound is None:
            raise ParameterError(f"{self.name} disturbance must be reset (or configured) before use. Got: no n_joints")
        return self._bound

    @property
    def n(self) -> int:
        return self.bound.shape[0]

    # ------------------------------------------------------------------ sampling
    def reset(self, rng: np.random.Generator, n_joints: int, ddq_max: Any = None) -> None:
        """Start an episode: configure for ``n_joints`` and draw per-episode parameters."""
        self.configure(n_joints, ddq_max)
        self._reset_episode(rng)

    def _reset_episode(self, rng: np.random.Generator) -> None:
        """Draw per-episode parameters (override when the model has any)."""

    def sample(self, rng: np.random.Generator, q: np.ndarray, dq: np.ndarray, limits: Any, t: float) -> np.ndarray:
        """Disturbance for one substep, rad/s², shape ``(n,)``, ``|w| <= bound``.

        Args:
            rng: random generator (the env's ``np_random``).
            q, dq: joint positions and velocities at the substep's start, ``(n,)``.
            limits: position limits: a ``JointLimits``, an ``(n, 2)`` range array (``±inf`` for
                unlimited joints) or None.
            t: simulation time at the substep's start, s.
        """
        bound = self.bound
        w = self._sample(rng, np.asarray(q, dtype=np.float64), np.asarray(dq, dtype=np.float64), limits, float(t))
        return np.clip(np.asarray(w, dtype=np.float64), -bound, bound)

    def _sample(self, rng: np.random.Generator, q: np.ndarray, dq: np.ndarray, limits: Any, t: float) -> np.ndarray:
        raise NotImplementedError

    def __repr__(self) -> str:
        args = ", ".join(f"{k}={v!r}" for k, v in self.config.items() if k != "type" and v is not None)
        return f"{type(self).__name__}({args})"
