"""Typed exceptions of :mod:`safe_joints`.

Every error the library raises on bad input derives from :class:`SafeJointsError`, itself a
:class:`ValueError`, so ``except ValueError`` keeps working for callers that do not care which.
Messages follow one pattern: ``"<name> must <expectation>. Got: <value>"``.
"""

from __future__ import annotations

__all__ = [
    "SafeJointsError",
    "LimitsError",
    "StateError",
    "ParameterError",
    "DisturbanceTooLargeError",
    "UnsupportedEnvError",
    "ActionError",
    "ModelChangedError",
    "LifecycleError",
    "DisturbanceBoundWarning",
    "SlowPathWarning",
    "ConcurrentStepError",
]


class SafeJointsError(ValueError):
    """Base class of every error raised by :mod:`safe_joints`."""


class LimitsError(SafeJointsError):
    """Joint limits are invalid (ordering, sign, finiteness, length), or too tight for ``dt``."""


class StateError(SafeJointsError):
    """A joint state ``(q, dq)`` has the wrong shape or holds NaN/inf."""


class ParameterError(SafeJointsError):
    """A scalar parameter (``dt``, ``wbar``, ``method``, wrapper option) is out of its domain."""


class DisturbanceTooLargeError(SafeJointsError):
    """``wbar`` exceeds the largest disturbance for which robust viability can be guaranteed."""


class UnsupportedEnvError(SafeJointsError):
    """The environment cannot be wrapped (not MuJoCo, unsupported joints or actuators)."""


class ActionError(SafeJointsError):
    """An action passed to the wrapper has the wrong shape or holds NaN/inf."""


class ModelChangedError(SafeJointsError):
    """The env's model changed after the wrapper read it (mid-episode): call ``reset`` to re-read it."""


class LifecycleError(SafeJointsError):
    """The wrapper was used after ``close()``."""


class DisturbanceBoundWarning(UserWarning):
    """A disturbance attached to the same env can exceed the ``wbar`` the bounds are robust to."""


class SlowPathWarning(UserWarning):
    """The compiled substep loop is unavailable in this process (the struct offsets it reads from ``mjData``
    were not found on this MuJoCo build): every step runs the Python reference path, correct but slower."""


class ConcurrentStepError(SafeJointsError):
    """An env was stepped from a second thread while a step of the same env was running."""
