"""safe_joints: robust joint position, velocity and acceleration bounds for acceleration control.

Implements Zanolli & Del Prete, "Robust Satisfaction of Joint Position and Velocity Bounds in
Discrete-Time Acceleration Control of Robot Manipulators" (2022), and a Gymnasium wrapper that
applies it to joint-space MuJoCo environments.
"""

from .bounds import METHODS, AccBounds, ActiveConstraints, Constraint, acc_bounds, acc_bounds_with_active
from .calibrate import WbarCalibration, calibrate_wbar
from .dynamics import estimate_ddq_max, select_joints
from .env_limits import resolve_joint_limits
from .errors import (
    ActionError,
    DisturbanceTooLargeError,
    LimitsError,
    ParameterError,
    SafeJointsError,
    StateError,
    UnsupportedEnvError,
)
from .limits import JointLimits
from .substeps import SubstepHook, SubstepLoop
from .viability import check_dt, is_viable, max_wbar
from .wrapper import SafeJointsWrapper

__version__ = "0.1.0"

__all__ = [
    "METHODS",
    "AccBounds",
    "ActiveConstraints",
    "ActionError",
    "Constraint",
    "DisturbanceTooLargeError",
    "JointLimits",
    "LimitsError",
    "ParameterError",
    "SafeJointsError",
    "SafeJointsWrapper",
    "StateError",
    "SubstepHook",
    "SubstepLoop",
    "UnsupportedEnvError",
    "WbarCalibration",
    "acc_bounds",
    "acc_bounds_with_active",
    "calibrate_wbar",
    "check_dt",
    "estimate_ddq_max",
    "is_viable",
    "max_wbar",
    "resolve_joint_limits",
    "select_joints",
]
