"""Environments, disturbances and monitors for testing joint-limit safety layers.

Importing this package registers six Gymnasium environments:

* ``SafeJoints/SingleJoint-v0``: one hinge with the paper's single-joint limits, RK4, dt = 0.1 s
  (:class:`SingleJointEnv`);
* ``SafeJoints/ArmReach-v0``: a 7-DoF arm with Baxter's left-arm limits, Euler, dt = 0.05 s
  (:class:`ArmReachEnv`);
* ``SafeJoints/PandaReach-v0``: a Franka Emika Panda with position servos and Franka's limits,
  implicitfast, dt = 0.05 s (:class:`PandaReachEnv`);
* ``SafeJoints/JointReach-v0``: the same task for any fixed-base MJCF, ``xml_file=`` required
  (:class:`JointReachEnv`);
* ``SafeJoints/BoxWall-v0`` and ``SafeJoints/DoubleImpact-v0``: a 3-DoF arm that meets obstacles, a free
  box it can push into a wall (chained contacts) or elastic posts that throw it from one impact into the
  next (:class:`BoxWallEnv`, :class:`DoubleImpactEnv`; ``CONTACT_ENV_IDS``).

All expose ``env.unwrapped.joint_limits`` (a ``safe_joints.JointLimits``; JointReach-v0 when given
``dq_max``). The wrappers work on any Gymnasium MuJoCo env: :class:`DisturbanceWrapper` adds bounded joint-acceleration
disturbances (:mod:`envs.disturbances`) at every physics substep, :class:`SubstepViolationMonitor`
counts limit violations at every physics substep, and :mod:`envs.stress_wrappers` holds unbounded
model errors.
"""

import gymnasium

from .arm_reach import BAXTER_LIMITS, ArmReachEnv
from .contact_envs import BoxWallEnv, DoubleImpactEnv, arm_contacts
from .disturbance_wrapper import DisturbanceWrapper
from .disturbances import (
    DISTURBANCES,
    AdversarialDisturbance,
    ConstantDisturbance,
    Disturbance,
    GaussianDisturbance,
    ImpulseDisturbance,
    PeriodicDisturbance,
    UniformDisturbance,
    WorstCaseDisturbance,
    ZeroDisturbance,
    make_disturbance,
)
from .monitor import SubstepViolationMonitor
from .panda_reach import PANDA_LIMITS, PandaReachEnv
from .reach_env import JointReachEnv
from .residual import ReachPD, ResidualAction
from .single_joint import SingleJointEnv
from .stress_wrappers import (
    STRESS_WRAPPERS,
    ActionDelayWrapper,
    ModelMismatchWrapper,
    ObservationNoiseWrapper,
    make_stress_wrapper,
)

ENV_IDS = ("SafeJoints/SingleJoint-v0", "SafeJoints/ArmReach-v0", "SafeJoints/PandaReach-v0")
# the envs whose links meet obstacles (ENV_IDS' arms touch nothing)
CONTACT_ENV_IDS = ("SafeJoints/BoxWall-v0", "SafeJoints/DoubleImpact-v0")

gymnasium.register(id="SafeJoints/SingleJoint-v0", entry_point="envs.single_joint:SingleJointEnv", max_episode_steps=50)
gymnasium.register(id="SafeJoints/ArmReach-v0", entry_point="envs.arm_reach:ArmReachEnv", max_episode_steps=100)
gymnasium.register(id="SafeJoints/PandaReach-v0", entry_point="envs.panda_reach:PandaReachEnv", max_episode_steps=100)
# needs xml_file=...; not in ENV_IDS, which lists the envs that gymnasium.make builds without arguments
gymnasium.register(id="SafeJoints/JointReach-v0", entry_point="envs.reach_env:JointReachEnv", max_episode_steps=100)
gymnasium.register(id="SafeJoints/BoxWall-v0", entry_point="envs.contact_envs:BoxWallEnv", max_episode_steps=100)
gymnasium.register(id="SafeJoints/DoubleImpact-v0", entry_point="envs.contact_envs:DoubleImpactEnv",
                   max_episode_steps=100)

__all__ = [
    "DISTURBANCES",
    "ENV_IDS",
    "STRESS_WRAPPERS",
    "ActionDelayWrapper",
    "AdversarialDisturbance",
    "ArmReachEnv",
    "BAXTER_LIMITS",
    "BoxWallEnv",
    "CONTACT_ENV_IDS",
    "ConstantDisturbance",
    "Disturbance",
    "DisturbanceWrapper",
    "DoubleImpactEnv",
    "GaussianDisturbance",
    "ImpulseDisturbance",
    "JointReachEnv",
    "ModelMismatchWrapper",
    "ObservationNoiseWrapper",
    "PANDA_LIMITS",
    "PandaReachEnv",
    "PeriodicDisturbance",
    "ReachPD",
    "ResidualAction",
    "SingleJointEnv",
    "SubstepViolationMonitor",
    "UniformDisturbance",
    "WorstCaseDisturbance",
    "ZeroDisturbance",
    "arm_contacts",
    "make_disturbance",
    "make_stress_wrapper",
]
