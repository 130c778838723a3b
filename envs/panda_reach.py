"""``SafeJoints/PandaReach-v0``: a Franka Emika Panda with position servos reaching joint-space targets."""

from __future__ import annotations

from typing import Any

import mujoco
import numpy as np
from gymnasium import utils

from safe_joints import JointLimits

from .joint_target_env import JointTargetEnv

__all__ = ["PANDA_DDQ_FACTOR", "PANDA_LIMITS", "PANDA_PUBLISHED_DDQ_MAX", "PandaReachEnv"]

#: Franka's published acceleration limits, rad/s² (Franka Control Interface documentation,
#: "Robot and interface specifications"); not all deliverable at once by the torque limits.
PANDA_PUBLISHED_DDQ_MAX = np.array([15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0])

#: Uniform factor on the published ddq_max: the smallest over seeds 0, 1, 2 printed by
#: ``python -m benchmarks.safety.panda_torque_check`` ("smallest factor over the seeds: 0.14844"; seeds
#: 0.14844, 0.16211, 0.16699; per seed 20000 random states plus local searches for every joint's
#: worst state, 5 % of each torque limit in reserve), rounded down. The states checked are those of
#: the viability kernel of the scaled limits, the only ones the safety wrapper lets the arm reach
#: (docstring of ``envs.torque_check``); on the whole box |dq| <= dq_max the same script finds
#: 0.06380, since there joint 2's gravity and velocity terms alone need up to ~79.6 of its 87 N m.
PANDA_DDQ_FACTOR = 0.14

#: Franka's published position and velocity limits (same source) and the deliverable accelerations.
PANDA_LIMITS = JointLimits(
    q_min=[-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973],
    q_max=[2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973],
    dq_max=[2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61],
    ddq_max=PANDA_DDQ_FACTOR * PANDA_PUBLISHED_DDQ_MAX,  # 2.1 1.05 1.4 1.75 2.1 2.8 2.8
)

DEFAULT_CAMERA_CONFIG: dict[str, Any] = {
    "distance": 1.9,
    "elevation": -20.0,
    "azimuth": 135.0,
    "lookat": np.array([0.15, 0.0, 0.45]),
}


class PandaReachEnv(JointTargetEnv, utils.EzPickle):
    r"""
    ## Description
    A Franka Emika Panda arm (7 DoF, no hand, fixed base; `envs/assets/panda.xml`: Franka's
    modified-DH kinematics and the identified feasible inertial parameters of Gaz et al., RA-L
    2019) whose joints are driven by position servos with Franka's torque limits. The task is
    the joint-space reaching task of `SafeJoints/ArmReach-v0`: reach a target drawn at every
    reset, a third of whose coordinates lie beyond a limit on average.

    | Joint | q_min   | q_max   | dq_max | ddq_max (published) | ddq_max (here) | torque (N m) |
    |-------|---------|---------|--------|---------------------|----------------|--------------|
    | 1     | -2.8973 | 2.8973  | 2.175  | 15                  | 2.1            | 87           |
    | 2     | -1.7628 | 1.7628  | 2.175  | 7.5                 | 1.05           | 87           |
    | 3     | -2.8973 | 2.8973  | 2.175  | 10                  | 1.4            | 87           |
    | 4     | -3.0718 | -0.0698 | 2.175  | 12.5                | 1.75           | 87           |
    | 5     | -2.8973 | 2.8973  | 2.61   | 15                  | 2.1            | 12           |
    | 6     | -0.0175 | 3.7525  | 2.61   | 20                  | 2.8            | 12           |
    | 7     | -2.8973 | 2.8973  | 2.61   | 20                  | 2.8            | 12           |

    `env.joint_limits` holds these limits (`PANDA_LIMITS`). Its `ddq_max` is the published one
    times 0.14 (`PANDA_DDQ_FACTOR`), the factor `benchmarks/safety/panda_torque_check.py` finds: the
    largest for which the servos' torque limits deliver every $|\ddot q| \le \ddot q_{max}$ at every
    state it samples and searches in the viability kernel of these limits ($|\dot q_j| \le
    \min(\dot q_{max,j}, \sqrt{2 \ddot q_{max,j} d_j})$, $d_j$ the distance to the limit joint $j$
    moves toward: the states a safety wrapper with these limits can reach), keeping 5 % of each
    torque limit in reserve. Joint 2 binds: at the kernel's worst states its gravity (up to ~50 N m)
    and velocity terms still need ~76 of its 87 N m (~80 on the whole box $|\dot q| \le \dot
    q_{max}$, where the factor would be 0.063). States outside that kernel (a `qvel` reset
    option far from rest) are not covered.

    The servos (MJCF `<position>`, kp and kv of libfranka's joint-impedance examples) apply
    $\mathrm{clip}(k_p (u - q) - k_v \dot q, \pm\tau_{max})$; joints carry an estimated rotor
    armature and a small viscous damping. Nothing collides. A red sphere (site `target`, rendering
    only) marks where the flange would be at the target clipped to the joint range. Physics: implicitfast, timestep
    0.002 s, 25 substeps per step: control period *dt = 0.05 s* (as ArmReach);
    `frame_skip=10` gives 0.02 s.

    ## Action Space
    `Box(q_min, q_max, (7,), float32)`: the servos' joint position targets, rad.

    ## Observation Space
    `Box(-inf, inf, (28,), float64)`: $q$ (7, rad), $\dot q$ (7, rad/s), the target $q^*$ (7, rad)
    and $q^* - q$ (7, rad), in joint order 1 … 7.

    ## Rewards
    *reward = reward_dist + reward_ctrl*, *reward_dist* $= -\|q - q^*\|_2$ (rad, after the step),
    *reward_ctrl* $= -w_{ctrl}\,\mathrm{mean}_j (\tau_j / \tau_{max,j})^2$ with $\tau$ the servo
    torques at the end of the step and $w_{ctrl}$ = `reward_control_weight`. `info` holds
    `reward_dist`, `reward_ctrl` and `distance`.

    ## Starting State
    $q$ uniform in the middle half of each range (`reset_noise_scale` 0.5), $|\dot q| \le 0.05\,\dot
    q_{max}$, targets $q^*_j \sim \mathcal{U}[q_{min,j} - 0.25 r_j,\ q_{max,j} + 0.25 r_j]$;
    `reset(options={"qpos", "qvel", "target"})` fixes any of them.

    ## Episode End
    Never terminates; `gymnasium.make` truncates after 100 steps (5 s).

    ## Arguments
    As ArmReach: `xml_file` (`"panda.xml"`), `frame_skip` (`25`), `default_camera_config`,
    `reset_noise_scale` (0.5), `target_margin` (0.25), `reward_control_weight` (1e-3).

    ## Version History
    * v0: Initial version.
    """

    DQ_MAX = np.array(PANDA_LIMITS.dq_max)
    DDQ_MAX = np.array(PANDA_LIMITS.ddq_max)

    XML_FILE = "panda.xml"
    FRAME_SKIP = 25
    CAMERA_CONFIG = DEFAULT_CAMERA_CONFIG

    def reset_model(self) -> np.ndarray:
        observation = super().reset_model()
        self._show_target()
        return observation

    def _show_target(self) -> None:
        """Put the rendered marker (mocap body ``target``) where the flange is at the clipped target."""
        scratch = mujoco.MjData(self.model)
        scratch.qpos[self._qpos_ids] = np.clip(self.target, self._q_range[:, 0], self._q_range[:, 1])
        mujoco.mj_kinematics(self.model, scratch)
        self.data.mocap_pos[0] = scratch.site("flange").xpos
        mujoco.mj_kinematics(self.model, self.data)  # the site's world position, for a render before any step
