"""``SafeJoints/ArmReach-v0``: a 7-DoF arm with Baxter's left-arm limits reaching joint-space targets."""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import utils

from safe_joints import JointLimits

from .joint_target_env import JointTargetEnv

__all__ = ["BAXTER_LIMITS", "ArmReachEnv"]

#: Baxter's left-arm limits (Zanolli & Del Prete 2022, Sec. IV-B); the MJCF's joint ranges are these.
BAXTER_LIMITS = JointLimits(
    q_min=[-1.7016, -2.147, -3.0541, -0.05, -3.059, -1.5707, -3.059],
    q_max=[1.7016, 1.047, 3.0541, 2.618, 3.059, 2.094, 3.059],
    dq_max=[2.0, 2.0, 2.0, 2.0, 4.0, 4.0, 4.0],
    ddq_max=[12.0, 2.0, 30.0, 30.0, 30.0, 30.0, 30.0],
)

DEFAULT_CAMERA_CONFIG: dict[str, Any] = {
    "distance": 2.2,
    "elevation": -25.0,
    "azimuth": 135.0,
    "lookat": np.array([0.3, 0.0, 0.1]),
}


class ArmReachEnv(JointTargetEnv, utils.EzPickle):
    r"""
    ## Description
    A 7-DoF serial arm with the joint layout (shoulder yaw/pitch, elbow roll/pitch, wrist
    roll/pitch/roll: `s0 s1 e0 e1 w0 w1 w2`) and the limits of Baxter's left arm used in the
    joint-space experiment of Zanolli & Del Prete (2022):

    | Joint | q_min   | q_max  | dq_max (rad/s) | ddq_max (rad/s²) | torque limit (N m) |
    |-------|---------|--------|----------------|------------------|--------------------|
    | s0    | -1.7016 | 1.7016 | 2              | 12               | 50                 |
    | s1    | -2.147  | 1.047  | 2              | 2                | 60                 |
    | e0    | -3.0541 | 3.0541 | 2              | 30               | 50                 |
    | e1    | -0.05   | 2.618  | 2              | 30               | 50                 |
    | w0    | -3.059  | 3.059  | 4              | 30               | 15                 |
    | w1    | -1.5707 | 2.094  | 4              | 30               | 15                 |
    | w2    | -3.059  | 3.059  | 4              | 30               | 15                 |

    The task is to reach a joint-space target drawn at every reset, a third of whose coordinates
    lie beyond a limit on average, so a good policy presses against the limits.
    `env.joint_limits` holds the limits as a `safe_joints.JointLimits`, so
    `safe_joints.SafeJointsWrapper(env)` needs no arguments.

    The links are light (4.8 kg in all; upper arm 0.364 m, forearm 0.375 m) and
    gravity-compensated (`gravcomp="1"`); the joints carry the reflected inertia of geared motors
    (armature 0.6, 8, 0.4, 0.4, 0.12, 0.12, 0.12 kg m²) and damping (1 N m s/rad, 0.2 on the
    wrist). With these the motors realise every $|a| \le \ddot q_{max}$ at every
    $|\dot q| \le \dot q_{max}$ anywhere in the joint range, using at most about 70 % of any
    torque limit (`tests/test_envs.py` checks it), and random torques stay well-behaved under
    Euler (velocities up to ~25 rad/s, no instability). Links have no contacts
    (`contype = conaffinity = 0`), so only the joint limits and the commanded torques move the joints.

    The physics runs MuJoCo's (semi-implicit) Euler integrator, timestep 0.01 s, 5 substeps per
    step: control period *dt = 5 × 0.01 = 0.05 s*, the paper's (as in Pusher-v5).

    ## Action Space
    `Box(-tau_max, tau_max, (7,), float32)` with `tau_max = [50, 60, 50, 50, 15, 15, 15]`: the joint
    torques, N m (motors `s0_motor` … `w2_motor`, gear 1).

    ## Observation Space
    `Box(-inf, inf, (28,), float64)`: joint angles $q$ (7, rad), joint velocities $\dot q$
    (7, rad/s), target $q^*$ (7, rad) and $q^* - q$ (7, rad), in joint order `s0 … w2`.

    ## Rewards
    *reward = reward_dist + reward_ctrl*, with *reward_dist* $= -\|q - q^*\|_2$ (rad, after the
    step) and *reward_ctrl* $= -w_{ctrl}\,\mathrm{mean}_j (u_j / \tau_{max,j})^2$, $u$ the motor
    controls in effect at the end of the step (clipped to their range; with a safety wrapper these
    are the torques it computed) and $w_{ctrl}$ = `reward_control_weight`. `info` holds
    `reward_dist`, `reward_ctrl` and `distance` $= \|q - q^*\|_2$.

    ## Starting State
    $q \sim \mathcal{U}[c - s\,r/2,\ c + s\,r/2]$ per joint ($c$ the middle and $r$ the width of the
    range), $\dot q \sim \mathcal{U}[-0.1 s\,\dot q_{max},\ 0.1 s\,\dot q_{max}]$, with $s$ =
    `reset_noise_scale` (default 0.5: the middle half of each range, at most 5 % of dq_max).
    Targets $q^*_j \sim \mathcal{U}[q_{min,j} - m\,r_j,\ q_{max,j} + m\,r_j]$ with $m$ =
    `target_margin` (default 0.25: each coordinate lies beyond a limit with probability 1/3).
    `reset(options={"qpos": [..], "qvel": [..], "target": [..]})` fixes any of them.

    ## Episode End
    Never terminates; `gymnasium.make` truncates after 100 steps (5 s).

    ## Arguments
    | Parameter               | Type      | Default           | Description                                   |
    |-------------------------|-----------|-------------------|-----------------------------------------------|
    | `xml_file`              | **str**   | `"arm_reach.xml"` | MJCF file (name in `envs/assets`, or a path)  |
    | `frame_skip`            | **int**   | `5`               | substeps per step; dt = 0.01 × frame_skip     |
    | `default_camera_config` | **dict**  | oblique view      | `mj_camera` properties for rendering          |
    | `reset_noise_scale`     | **float** | `0.5`             | start-state spread in [0, 1] (Starting State) |
    | `target_margin`         | **float** | `0.25`            | targets beyond the limits, × range            |
    | `reward_control_weight` | **float** | `1e-3`            | weight $w_{ctrl}$ of the control cost         |

    ## Version History
    * v0: Initial version.
    """

    DQ_MAX = np.array(BAXTER_LIMITS.dq_max)
    DDQ_MAX = np.array(BAXTER_LIMITS.ddq_max)

    XML_FILE = "arm_reach.xml"
    FRAME_SKIP = 5
    CAMERA_CONFIG = DEFAULT_CAMERA_CONFIG
