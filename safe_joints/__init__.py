"""safe_joints: robust joint position, velocity and acceleration bounds for acceleration control.

Implements Zanolli & Del Prete, "Robust Satisfaction of Joint Position and Velocity Bounds in
Discrete-Time Acceleration Control of Robot Manipulators" (2022), and a Gymnasium wrapper that
applies it to joint-space MuJoCo environments.

Two halves: the math core (limits, bounds, viability, errors) needs only numpy and numba and is
imported eagerly, so ``from safe_joints import acc_bounds, JointLimits`` works on a robot's control
computer without MuJoCo or Gymnasium; the MuJoCo side (joint selection, the substep loop, the
wrapper) is imported on first use of one of its names.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from .core.bounds import METHODS, AccBounds, ActiveConstraints, Constraint, acc_bounds, acc_bounds_with_active
from .core.checks import as_count, as_per_joint, as_torque_limits
from .core.errors import (
    ActionError,
    ConcurrentStepError,
    DisturbanceBoundWarning,
    DisturbanceTooLargeError,
    LifecycleError,
    LimitsError,
    ModelChangedError,
    ParameterError,
    SafeJointsError,
    SlowPathWarning,
    StateError,
    UnsupportedEnvError,
)
from .core.jit import KernelCacheWarning, clear_kernel_cache, kernel_cache_dir
from .core.limits import JointLimits
from .core.status import StepStatus, decode_status
from .core.viability import check_dt, is_viable, max_wbar

if TYPE_CHECKING:  # the MuJoCo side, for type checkers and IDEs
    from .engine.actuators import ActuatorModel, actuator_model, implicit_diagonal, torque_limit
    from .engine.arrays import AccelForce, StateLog
    from .engine.capacity import HeldRange, held_range
    from .engine.dynamics import estimate_ddq_max
    from .engine.hooks import CompiledWork, SubstepHook
    from .engine.impact_margin import ImpactMargin, estimate_impact_margin, impact_amplification
    from .engine.implicit import velocity_matrix
    from .engine.mjlib import control_callback_suspended
    from .engine.selection import JointIndices, actuated_joint_ids, select_joints
    from .engine.substeps import SubstepLoop
    from .gym.calibrate import WbarCalibration, calibrate_wbar
    from .gym.env_limits import declared_joints, limits_of_selection, resolve_joint_limits
    from .gym.hooked import HookedWrapper, StaleHook
    from .gym.suggest import SuggestedLimits, suggest_limits
    from .gym.wrapper import SafeJointsWrapper

__version__ = "0.1.0"

# Public names of the MuJoCo side -> the module that defines them (imported on first access).
_LAZY = {
    "WbarCalibration": "gym.calibrate",
    "calibrate_wbar": "gym.calibrate",
    "estimate_ddq_max": "engine.dynamics",
    "HeldRange": "engine.capacity",
    "held_range": "engine.capacity",
    "select_joints": "engine.selection",
    "JointIndices": "engine.selection",
    "actuated_joint_ids": "engine.selection",
    "limits_of_selection": "gym.env_limits",
    "declared_joints": "gym.env_limits",
    "resolve_joint_limits": "gym.env_limits",
    "SuggestedLimits": "gym.suggest",
    "suggest_limits": "gym.suggest",
    "ImpactMargin": "engine.impact_margin",
    "estimate_impact_margin": "engine.impact_margin",
    "impact_amplification": "engine.impact_margin",
    "SubstepHook": "engine.hooks",
    # the extension API: what a user's own disturbance or monitor wrapper is built from (see envs/)
    "CompiledWork": "engine.hooks",
    "AccelForce": "engine.arrays",
    "StateLog": "engine.arrays",
    "HookedWrapper": "gym.hooked",
    "StaleHook": "gym.hooked",
    "SubstepLoop": "engine.substeps",
    "control_callback_suspended": "engine.mjlib",
    # for env authors: MuJoCo's actuator force law and integrator terms as the bounds read them
    "ActuatorModel": "engine.actuators",
    "actuator_model": "engine.actuators",
    "torque_limit": "engine.actuators",
    "implicit_diagonal": "engine.actuators",
    "velocity_matrix": "engine.implicit",
    "SafeJointsWrapper": "gym.wrapper",
}


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'safe_joints' has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{module}", __name__), name)
    globals()[name] = value  # later lookups skip this function
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))


__all__ = [
    "AccBounds",
    "AccelForce",
    "ActionError",
    "ActiveConstraints",
    "ActuatorModel",
    "CompiledWork",
    "ConcurrentStepError",
    "Constraint",
    "DisturbanceBoundWarning",
    "DisturbanceTooLargeError",
    "HeldRange",
    "HookedWrapper",
    "ImpactMargin",
    "JointIndices",
    "JointLimits",
    "KernelCacheWarning",
    "LifecycleError",
    "LimitsError",
    "METHODS",
    "ModelChangedError",
    "ParameterError",
    "SafeJointsError",
    "SafeJointsWrapper",
    "SlowPathWarning",
    "StaleHook",
    "StateError",
    "StateLog",
    "StepStatus",
    "SubstepHook",
    "SubstepLoop",
    "SuggestedLimits",
    "UnsupportedEnvError",
    "WbarCalibration",
    "acc_bounds",
    "acc_bounds_with_active",
    "actuated_joint_ids",
    "actuator_model",
    "as_count",
    "as_per_joint",
    "as_torque_limits",
    "calibrate_wbar",
    "check_dt",
    "clear_kernel_cache",
    "control_callback_suspended",
    "declared_joints",
    "decode_status",
    "estimate_ddq_max",
    "estimate_impact_margin",
    "held_range",
    "impact_amplification",
    "implicit_diagonal",
    "is_viable",
    "kernel_cache_dir",
    "limits_of_selection",
    "max_wbar",
    "resolve_joint_limits",
    "select_joints",
    "suggest_limits",
    "torque_limit",
    "velocity_matrix",
]
