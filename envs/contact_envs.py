"""Contact models beyond Pusher-v5's table: ``SafeJoints/BoxWall-v0`` (an arm pushing a free box into a
wall, a chain of contacts) and ``SafeJoints/DoubleImpact-v0`` (elastic posts that throw the arm from one
impact into the next), with :func:`arm_contacts`, the contacts that touch an env's controlled joints.

Both are the joint-space reaching task of :class:`~envs.joint_target_env.JointTargetEnv` on one 3-DoF
horizontal arm whose links meet obstacles: the targets lie anywhere in the joint ranges (and beyond them),
so reaching them presses the arm into the obstacles, which is what a safety layer under contact must
survive. They are test environments for what the motors cannot cancel: an impact stops a link within a
substep with forces far beyond the motors (``info["saturated_substeps"]`` of the safety wrapper counts
those substeps).
"""

from __future__ import annotations

from typing import Any

import mujoco
import numpy as np
from gymnasium import utils

from safe_joints import ParameterError

from .joint_target_env import JointTargetEnv

__all__ = ["BoxWallEnv", "DoubleImpactEnv", "arm_contacts"]

DEFAULT_CAMERA_CONFIG: dict[str, Any] = {"distance": 1.6, "elevation": -70.0, "azimuth": 90.0,
                                         "lookat": np.array([0.15, 0.0, 0.0])}
_RESET_TRIES = 1000  # collision-free start states are most of the draws (a dozen tries at worst, measured)


def arm_contacts(env: Any, joints: Any = None) -> int:
    """How many of the env's active contacts (``mjData.contact`` rows with a constraint, after the last
    step or ``mj_forward``) touch a body moved by the joints ``joints`` (names; default
    ``env.unwrapped.joint_names``, else every actuated joint's), i.e. one of their kinematic trees."""
    base = env.unwrapped
    m, d = base.model, base.data
    names = getattr(base, "joint_names", None) if joints is None else joints
    if names is None:
        ids = {int(m.actuator_trnid[a, 0]) for a in range(m.nu)
               if int(m.actuator_trntype[a]) == int(mujoco.mjtTrn.mjTRN_JOINT)}
    else:
        ids = {mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name) if isinstance(name, str) else -1
               for name in names}
        if -1 in ids:  # mj_name2id's "no such joint"; jnt_bodyid[-1] would silently pick the last joint
            raise ParameterError(f"joints must name joints of the model. Got: {list(names)!r}")
    trees = {int(m.body_treeid[m.jnt_bodyid[j]]) for j in ids}
    count = 0
    for i in range(d.ncon):
        con = d.contact[i]
        if con.efc_address < 0:  # within the margin but excluded (gap) or disabled: no force
            continue
        if {int(m.body_treeid[m.geom_bodyid[con.geom1]]), int(m.body_treeid[m.geom_bodyid[con.geom2]])} & trees:
            count += 1
    return count


class _ContactArmEnv(JointTargetEnv):
    """The 3-DoF arm of both contact envs: its limits, and resets that start clear of every obstacle."""

    # rad/s and rad/s²: the motors (10, 5, 1.5 N m) deliver every |a| <= DDQ_MAX at every |dq| <= DQ_MAX
    # anywhere in the range with about half their torque (tests/test_contact_envs.py)
    DQ_MAX = np.array([2.0, 2.5, 4.0])
    DDQ_MAX = np.array([8.0, 10.0, 20.0])
    FRAME_SKIP = 5
    CAMERA_CONFIG = DEFAULT_CAMERA_CONFIG

    def reset_model(self) -> np.ndarray:
        """:meth:`JointTargetEnv.reset_model` drawn again until no link touches an obstacle (a start in
        contact would begin with an impulse the motors cannot cancel); a ``qpos`` given as a reset option
        is taken as it is."""
        for _ in range(_RESET_TRIES):
            obs = super().reset_model()  # (set_state runs mj_forward: the contacts are this state's)
            if "qpos" in self._reset_options or not arm_contacts(self):
                return obs
        raise ParameterError(f"reset must find a start state clear of the obstacles. Got: {_RESET_TRIES} draws "
                             "in contact (reset_noise_scale too large for this model?)")


class BoxWallEnv(_ContactArmEnv, utils.EzPickle):
    r"""
    ## Description
    A 3-DoF horizontal arm (shoulder, elbow and wrist hinges about vertical axes; links 0.30, 0.25 and
    0.10 m of 1.0, 0.6 and 0.2 kg) in a walled pen on a table, with a free 0.3 kg box (8 cm cube, friction
    0.5) in front of it. The arm floats above the table and meets the box and the four walls with its
    links; pushing the box into a wall makes a chain of contacts (arm → box → wall, the box also sliding on
    the table). The task is joint-space reaching as in `SafeJoints/ArmReach-v0`: the target is drawn at
    every reset and often lies inside an obstacle or beyond a limit, so a good policy presses into them.

    | Joint    | range (rad) | dq_max (rad/s) | ddq_max (rad/s²) | torque limit (N m) |
    |----------|-------------|----------------|------------------|--------------------|
    | shoulder | ±1.6        | 2              | 8                | 10                 |
    | elbow    | ±2.4        | 2.5            | 10               | 5                  |
    | wrist    | ±2.0        | 4              | 20               | 1.5                |

    `env.joint_limits` holds them, so `safe_joints.SafeJointsWrapper(env)` needs no arguments;
    `train/configs/BoxWall-v0.yaml` adds the margins derived for this model's impacts
    (`safe_joints.estimate_impact_margin`, docs/results.md "Contacts beyond Pusher's table").

    The physics runs MuJoCo's Euler integrator, timestep 0.01 s, 5 substeps per step: dt = 0.05 s.

    ## Action Space
    `Box([-10, -5, -1.5], [10, 5, 1.5], (3,), float32)`: the joint torques, N m.

    ## Observation Space
    `Box(-inf, inf, (16,), float64)`: joint angles $q$ (3, rad), velocities $\dot q$ (3, rad/s), target
    $q^*$ (3, rad), $q^* - q$ (3, rad), then the box's position $(x, y)$ (m) and velocity (m/s) on the table.

    ## Rewards
    As `SafeJoints/ArmReach-v0`: *reward* $= -\|q - q^*\|_2 - w_{ctrl}\,\mathrm{mean}_j (u_j / \tau_{max,j})^2$;
    `info` holds `reward_dist`, `reward_ctrl` and `distance`.

    ## Starting State
    As `SafeJoints/ArmReach-v0` (the middle half of each range, at most 5 % of `dq_max`, targets up to a
    quarter of the range beyond the limits), drawn again while a link touches the box or a wall; the box at
    rest at $(0.42, 0)$ m, 12 cm before the front wall.

    ## Episode End
    Never terminates; `gymnasium.make` truncates after 100 steps (5 s).

    ## Arguments
    The arguments of `SafeJoints/ArmReach-v0`, with `xml_file` default `"box_wall.xml"`.

    ## Version History
    * v0: Initial version.
    """

    XML_FILE = "box_wall.xml"
    EXTRA_OBSERVATIONS = 4

    def _get_obs(self) -> np.ndarray:
        d = self.data
        box = d.qpos.shape[0] - 7  # the free joint comes last: 3 position, 4 quaternion entries
        vel = d.qvel.shape[0] - 6  # (3 linear, 3 angular)
        return np.concatenate((super()._get_obs(), d.qpos[box:box + 2], d.qvel[vel:vel + 2]))


class DoubleImpactEnv(_ContactArmEnv, utils.EzPickle):
    r"""
    ## Description
    The arm of `SafeJoints/BoxWall-v0` among five elastic posts (radius 2 cm) on a 0.45 m circle, 0.6 rad
    apart: the forearm and the hand fit between two posts, so a link that hits one post is thrown back
    (contact damping ratio 0.05: a lightly damped spring, not MuJoCo's inelastic default) and can hit the
    next within a few control steps, while the safety wrapper is still braking from the first impact. The
    task, limits, torques, integrator and episode length are those of `SafeJoints/BoxWall-v0`.

    | Joint    | range (rad) | dq_max (rad/s) | ddq_max (rad/s²) | torque limit (N m) |
    |----------|-------------|----------------|------------------|--------------------|
    | shoulder | ±1.6        | 2              | 8                | 10                 |
    | elbow    | ±2.4        | 2.5            | 10               | 5                  |
    | wrist    | ±2.0        | 4              | 20               | 1.5                |

    ## Action Space
    `Box([-10, -5, -1.5], [10, 5, 1.5], (3,), float32)`: the joint torques, N m.

    ## Observation Space
    `Box(-inf, inf, (12,), float64)`: $q$, $\dot q$, $q^*$ and $q^* - q$ (3 each).

    ## Rewards
    As `SafeJoints/BoxWall-v0`.

    ## Starting State
    As `SafeJoints/BoxWall-v0`, drawn again while a link touches a post.

    ## Episode End
    Never terminates; `gymnasium.make` truncates after 100 steps (5 s).

    ## Arguments
    The arguments of `SafeJoints/ArmReach-v0`, with `xml_file` default `"double_impact.xml"`.

    ## Version History
    * v0: Initial version.
    """

    XML_FILE = "double_impact.xml"
