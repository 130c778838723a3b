"""``SafeJoints/JointReach-v0``: joint-space target reaching with any fixed-base MJCF robot."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import mujoco
import numpy as np

from safe_joints import ParameterError, control_callback_suspended

from .joint_target_env import JointTargetEnv, asset_path

__all__ = ["JointReachEnv"]

#: control period the default ``frame_skip`` aims at, s (the one of ArmReach and PandaReach)
DEFAULT_DT = 0.05

DEFAULT_CAMERA_CONFIG: dict[str, Any] = {"distance": 2.5, "elevation": -25.0, "azimuth": 135.0,
                                         "lookat": np.array([0.2, 0.0, 0.4])}


class JointReachEnv(JointTargetEnv):
    r"""
    ## Description
    The joint-space reaching task of `SafeJoints/ArmReach-v0` on a robot of your own: any
    fixed-base MJCF file whose controlled joints are hinge (or slide) joints, limited or continuous
    (guarded in velocity and acceleration only), each driven by one torque motor or one MuJoCo
    position servo, with a torque limit: the actuator's `forcerange`, the joint's
    `actuatorfrcrange`, a motor's `ctrlrange`, or `torque_limits` for a model without any.
    At every reset a joint-space target is drawn, part of which lies beyond the joint limits.
    `env.joint_limits` is a `safe_joints.JointLimits` with the XML joint ranges and the given
    `dq_max` and `ddq_max` (when `ddq_max` is omitted, the accelerations the actuators can always
    deliver at every state with $|\dot q| \le \dot q_{max}$, found by sampling:
    `JointTargetEnv.deliverable_ddq_max`); without `dq_max` it is None (then give the limits to
    the safety wrapper yourself).

    ## Action Space
    The model's actuators, `Box(ctrlrange)`: joint torques (N m) for motors, joint position
    targets (rad) for position servos.

    ## Observation Space
    `Box(-inf, inf, (4n,), float64)`: $q$, $\dot q$, the target $q^*$ and $q^* - q$ of the
    controlled joints, in their order.

    ## Rewards
    *reward* $= -\|q - q^*\|_2 - w_{ctrl}\,\mathrm{mean}_j (\tau_j / \tau_{max,j})^2$ with
    $\tau$ the actuator torques at the end of the step and $\tau_{max}$ their limits
    (`env.torque_limits()`: the tightest of `forcerange` times the gear, `actuatorfrcrange`,
    `torque_limits` and, for motors, `ctrlrange`).

    ## Starting State
    As ArmReach: $q$ in the middle half of each range, $|\dot q| \le 0.05\,\dot q_{max}$ (0 without
    `dq_max`), targets up to 25 % of the range beyond the limits; `reset(options=...)` fixes any.

    ## Episode End
    Never terminates; `gymnasium.make` truncates after 100 steps.

    ## Arguments
    | Parameter               | Type          | Default            | Description                                |
    |-------------------------|---------------|--------------------|--------------------------------------------|
    | `xml_file`              | **str**       | required           | MJCF file (a path, or a name in envs/assets) |
    | `joints`                | **list[str]** | actuated joints    | controlled joints, by name                 |
    | `dq_max`                | **array**     | None               | velocity limits, rad/s, `(n,)` or scalar   |
    | `ddq_max`               | **array**     | deliverable        | acceleration limits, rad/s², `(n,)` or scalar |
    | `torque_limits`         | **array**     | from the model     | N m, `(n,)` or scalar, where none in the model |
    | `frame_skip`            | **int**       | dt closest to 0.05 s | physics substeps per step                |
    | `reset_noise_scale`, `target_margin`, `reward_control_weight`, `default_camera_config` | | as ArmReach | |

    ## Version History
    * v0: Initial version.
    """

    CAMERA_CONFIG = DEFAULT_CAMERA_CONFIG

    def __init__(self, xml_file: str | None = None, joints: Sequence[str] | None = None, dq_max: Any = None,
                 ddq_max: Any = None, frame_skip: int | None = None, **kwargs: Any) -> None:
        if not isinstance(xml_file, str) or not xml_file:
            raise ParameterError(f"xml_file must be the path of an MJCF file. Got: {xml_file!r}")
        if frame_skip is None:
            # the model's timestep decides the substeps of a DEFAULT_DT control period
            with control_callback_suspended():  # MuJoCo calls a Python mjcb_control while it compiles
                timestep = float(mujoco.MjModel.from_xml_path(asset_path(xml_file)).opt.timestep)
            frame_skip = max(1, int(round(DEFAULT_DT / timestep)))
        super().__init__(xml_file=xml_file, frame_skip=frame_skip, joints=joints, dq_max=dq_max, ddq_max=ddq_max,
                         **kwargs)
