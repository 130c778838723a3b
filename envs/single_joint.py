"""``SafeJoints/SingleJoint-v0``: the single-joint test of Zanolli & Del Prete (2022) as an RL task."""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import utils

from .joint_target_env import JointTargetEnv

__all__ = ["SingleJointEnv"]

DEFAULT_CAMERA_CONFIG: dict[str, Any] = {"trackbodyid": 0, "distance": 1.8, "elevation": -90.0, "azimuth": 90.0}


class SingleJointEnv(JointTargetEnv, utils.EzPickle):
    r"""
    ## Description
    One horizontal hinge (vertical axis, no gravity, inertia 0.1 kg m², damping 0.01 N m s/rad)
    driven by a torque motor, with the limits of the paper's single-joint experiment:
    $q \in [-2, 2]$ rad, $|\dot q| \le 5$ rad/s, $|\ddot q| \le 10$ rad/s². The task is to bring the
    joint to a target angle that is drawn at every reset and lies beyond a limit one time in three,
    so a good policy drives the joint against its limit. `env.joint_limits` holds the limits as a
    `safe_joints.JointLimits`, so `safe_joints.SafeJointsWrapper(env)` needs no arguments.

    The physics runs RK4 with timestep 0.01 s, 10 substeps per step: control period
    *dt = 10 × 0.01 = 0.1 s*, the paper's. RK4 integrates a constant acceleration exactly, so with
    an acceleration held by inverse dynamics the simulator reproduces the paper's exact-integration
    model. The motor (gear 1, ±2 N m) realises any $|a| \le 10$ at any $|\dot q| \le 5$ with a
    margin of almost 2× (1.05 N m needed).

    ## Action Space
    `Box(-2, 2, (1,), float32)`: the motor torque, N m (hinge `hinge`, actuator `hinge_motor`).

    ## Observation Space
    `Box(-inf, inf, (4,), float64)`:

    | Num | Observation                         | Unit  |
    |-----|-------------------------------------|-------|
    | 0   | joint angle $q$                     | rad   |
    | 1   | joint velocity $\dot q$             | rad/s |
    | 2   | target angle $q^*$                  | rad   |
    | 3   | $q^* - q$                           | rad   |

    ## Rewards
    *reward = reward_dist + reward_ctrl*, with *reward_dist* $= -|q - q^*|$ (after the step) and
    *reward_ctrl* $= -w_{ctrl}\,(u / 2)^2$, $u$ the motor control in effect at the end of the step
    (clipped to its range; with a safety wrapper this is the torque it computed, not the raw
    action) and $w_{ctrl}$ = `reward_control_weight`. `info` holds `reward_dist`, `reward_ctrl`
    and `distance` $= |q - q^*|$.

    ## Starting State
    $q \sim \mathcal{U}[-2s, 2s]$, $\dot q \sim \mathcal{U}[-0.5s, 0.5s]$ with $s$ =
    `reset_noise_scale` (default 0.5: $|q| \le 1$, $|\dot q| \le 0.25$, well inside the viability
    kernel). The target $q^* \sim \mathcal{U}[q_{min} - 4m, q_{max} + 4m]$ with $m$ =
    `target_margin` (default 0.25: $q^* \in [-3, 3]$, beyond $q_{max}$ with probability 1/6).
    `reset(options={"qpos": [..], "qvel": [..], "target": [..]})` fixes any of them.

    ## Episode End
    Never terminates; `gymnasium.make` truncates after 50 steps (5 s).

    ## Arguments
    | Parameter               | Type      | Default              | Description                                   |
    |-------------------------|-----------|----------------------|-----------------------------------------------|
    | `xml_file`              | **str**   | `"single_joint.xml"` | MJCF file (name in `envs/assets`, or a path)  |
    | `frame_skip`            | **int**   | `10`                 | substeps per step; dt = 0.01 × frame_skip     |
    | `default_camera_config` | **dict**  | top view             | `mj_camera` properties for rendering          |
    | `reset_noise_scale`     | **float** | `0.5`                | start-state spread in [0, 1] (Starting State) |
    | `target_margin`         | **float** | `0.25`               | targets beyond the limits, × range            |
    | `reward_control_weight` | **float** | `1e-3`               | weight $w_{ctrl}$ of the control cost         |

    ## Version History
    * v0: Initial version.
    """

    DQ_MAX = np.array([5.0])
    DDQ_MAX = np.array([10.0])

    XML_FILE = "single_joint.xml"
    FRAME_SKIP = 10
    CAMERA_CONFIG = DEFAULT_CAMERA_CONFIG
