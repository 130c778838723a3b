"""Common base of the joint-space target-reaching tasks (:mod:`envs.single_joint`, :mod:`envs.arm_reach`,
:mod:`envs.panda_reach`, :mod:`envs.reach_env`).

The robot has ``n`` hinge (or slide) joints, limited or continuous, each driven by one actuator that
is either a torque motor (an action is a joint torque, N m) or a MuJoCo position servo (an action is
the joint position target, rad; its torque is clamped to its ``forcerange`` or the joint's
``actuatorfrcrange``, or to the ``torque_limits`` given for a model without either). At every reset a
joint-space target is drawn, part of which lies beyond the joint limits: a good policy presses
against the limits, which is where a safety layer is needed.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from os import path
from typing import Any, ClassVar

import mujoco
import numpy as np
from gymnasium import utils
from gymnasium.envs.mujoco import MujocoEnv
from gymnasium.spaces import Box

from safe_joints import (
    JointIndices,
    JointLimits,
    ParameterError,
    actuated_joint_ids,
    as_count,
    as_torque_limits,
    control_callback_suspended,
)

from .actuators import (
    POSITION_SERVO,
    actuator_kind,
    check_two_sided,
    joint_actuators,
    joint_torque_limit,
    limit_torques,
)
from .reach_limits import env_joint_limits, env_torque_check, required_torque_bound
from .torque_check import TorqueCheck

__all__ = ["ASSETS", "JointTargetEnv"]

ASSETS = path.join(path.dirname(__file__), "assets")
_RESET_OPTIONS = ("qpos", "qvel", "target")


def asset_path(xml_file: str) -> str:
    """``xml_file`` as given when it is a path (``/``, ``.``, ``~``), else a file of ``envs/assets``."""
    if xml_file.startswith(("/", ".", "~")):
        return path.expanduser(xml_file)
    return path.join(ASSETS, xml_file)


class JointTargetEnv(MujocoEnv):
    """Reach a joint-space target with ``n`` motor- or servo-driven joints (see the subclasses' docs).

    Subclasses set the defaults of ``xml_file``, ``frame_skip`` and ``default_camera_config``
    (``XML_FILE``, ``FRAME_SKIP``, ``CAMERA_CONFIG``) and may set ``DQ_MAX`` and ``DDQ_MAX``
    (``(n,)``, rad/s and rad/s²), the defaults of ``dq_max`` and ``ddq_max``. The position limits
    are the XML joint ranges of the controlled joints: ``joints`` (names), by default the joints of
    the model's joint-transmission actuators in actuator order. Each controlled joint must be a
    hinge or slide joint driven by exactly one actuator, a motor or a position servo. Its torque
    limit: the actuator's ``forcerange`` (times the gear), the joint's ``actuatorfrcrange``, a motor's
    ``ctrlrange`` (the tightest binds), or else ``torque_limits`` (N m, scalar or ``(n,)``, e.g. a
    datasheet's), which become the joints' ``actuatorfrcrange`` (narrowing one the model has), so the
    simulated actuators respect them; finding ``ddq_max`` needs one for every joint. A joint without
    a range (a continuous joint) is guarded in velocity and acceleration only: its ``joint_limits``
    position range is ``(-inf, inf)``, and its resets, targets and torque-check samples span
    ``[-pi, pi]``. ``joint_limits`` is a
    :class:`~safe_joints.JointLimits` when ``dq_max`` and ``ddq_max`` are known, else None. Its position
    range is the joint range narrowed where a position servo's target, clipped to its ``ctrlrange``,
    could not give every torque these limits may ask for (``held_range``, a
    :class:`~safe_joints.HeldRange` from :func:`~safe_joints.held_range`: a Menagerie servo whose
    ``ctrlrange`` is its joint range cannot push further at the end of it); resets start inside it.
    """

    DQ_MAX: ClassVar[np.ndarray | None] = None
    DDQ_MAX: ClassVar[np.ndarray | None] = None
    XML_FILE: ClassVar[str]
    FRAME_SKIP: ClassVar[int]
    CAMERA_CONFIG: ClassVar[dict[str, Any]]
    #: observations a subclass appends to the ``4 n`` of the task (its :meth:`_get_obs` adds them)
    EXTRA_OBSERVATIONS: ClassVar[int] = 0

    metadata: dict[str, Any] = {"render_modes": ["human", "rgb_array", "depth_array", "rgbd_tuple"]}

    def __init__(
        self,
        xml_file: str | None = None,
        frame_skip: int | None = None,
        default_camera_config: dict[str, Any] | None = None,
        reset_noise_scale: float = 0.5,
        target_margin: float = 0.25,
        reward_control_weight: float = 1e-3,
        joints: Sequence[str] | None = None,
        dq_max: Any = None,
        ddq_max: Any = None,
        torque_limits: Any = None,
        **kwargs: Any,
    ) -> None:
        xml_file = self.XML_FILE if xml_file is None else xml_file
        frame_skip = self.FRAME_SKIP if frame_skip is None else frame_skip
        default_camera_config = self.CAMERA_CONFIG if default_camera_config is None else default_camera_config
        # EzPickle rebuilds type(self) with these keyword arguments, so the subclasses need not call it
        utils.EzPickle.__init__(self, xml_file=xml_file, frame_skip=frame_skip,
                                default_camera_config=default_camera_config, reset_noise_scale=reset_noise_scale,
                                target_margin=target_margin, reward_control_weight=reward_control_weight,
                                joints=joints, dq_max=dq_max, ddq_max=ddq_max, torque_limits=torque_limits, **kwargs)
        as_count("frame_skip", frame_skip)
        for name, value, high in (
            ("reset_noise_scale", reset_noise_scale, 1.0),
            ("target_margin", target_margin, np.inf),
            ("reward_control_weight", reward_control_weight, np.inf),
        ):
            if not (isinstance(value, (int, float)) and 0.0 <= value <= high):
                raise ParameterError(f"{name} must be a number in [0, {high}]. Got: {value!r}")
        self._reset_noise_scale = float(reset_noise_scale)
        self._target_margin = float(target_margin)
        self._reward_control_weight = float(reward_control_weight)
        self._reset_options: dict[str, Any] = {}
        dq_max = self.DQ_MAX if dq_max is None else dq_max
        ddq_max = self.DDQ_MAX if ddq_max is None else ddq_max

        # the observation size needs n before MujocoEnv loads the model: read it from a first load
        with control_callback_suspended():  # MuJoCo calls a Python mjcb_control while it compiles
            model = mujoco.MjModel.from_xml_path(asset_path(xml_file))
            n = self._expected_n(model, joints, dq_max)
            MujocoEnv.__init__(
                self,
                asset_path(xml_file),
                int(frame_skip),
                observation_space=Box(low=-np.inf, high=np.inf, shape=(4 * n + self.EXTRA_OBSERVATIONS,),
                                      dtype=np.float64),
                default_camera_config=default_camera_config,
                **kwargs,
            )
        self.metadata = {**type(self).metadata, "render_fps": int(np.round(1.0 / self.dt))}
        self._given_torque_limits = torque_limits
        selection = self._select(xml_file, joints, n, torque_limits)
        self.joint_names = selection.names
        self._qpos_ids, self._dof_ids = selection.qpos_ids, selection.dof_ids
        self._limited = selection.limited
        # a continuous joint's resets, targets and torque-check samples span one revolution
        self._q_range = np.where(selection.limited[:, None], selection.ranges, [-np.pi, np.pi])
        self._torque_limits = np.array([joint_torque_limit(self.model, a) for a in self._actuator_ids])
        self._bound_unlimited_controls()
        self.held_range = None  # where the actuators give every torque the limits may ask for (_make_limits)
        self.joint_limits = self._make_limits(dq_max, ddq_max)
        self.target = 0.5 * (self._q_range[:, 0] + self._q_range[:, 1])

    # ------------------------------------------------------------------ construction
    @staticmethod
    def _expected_n(model: mujoco.MjModel, joints: Sequence[str] | None, dq_max: Any) -> int:
        if joints is not None:
            return 1 if isinstance(joints, str) else len(joints)
        if np.ndim(dq_max) == 1:
            return int(np.size(dq_max))
        return len(actuated_joint_ids(model))

    def _select(self, xml_file: str, joints: Sequence[str] | None, n: int, torque_limits: Any) -> JointIndices:
        m = self.model
        got = f"{m.nu} actuators on {len(actuated_joint_ids(m))} joints in {xml_file!r}"
        want = f"xml_file must define {n} motors or position servos on {n} distinct hinge or slide joints"
        if joints is None and len(actuated_joint_ids(m)) != n:
            raise ParameterError(f"{want}. Got: {got}")
        selection = JointIndices.from_model(m, joints)
        if selection.n != n:
            raise ParameterError(f"{want}. Got: {got}")
        actuators = joint_actuators(m, selection)
        if torque_limits is not None:
            limit_torques(m, selection.joint_ids, as_torque_limits(torque_limits, n))
        check_two_sided(m, selection, actuators)
        self._actuator_ids = np.asarray(actuators, dtype=np.intp)
        self._gear_at = self._actuator_ids * m.actuator_gear.shape[1]  # flat index of actuator_gear[a, 0]
        self.actuator_kinds = tuple(actuator_kind(m, int(a)) for a in actuators)
        return selection

    def _bound_unlimited_controls(self) -> None:
        """Give the action space finite bounds where a controlled joint's actuator has no ``ctrlrange``
        (MujocoEnv's box is then ``[0, 0]``; Gen3's servos of its continuous joints have none): a servo's
        target spans the joint's range (``[-pi, pi]`` for a continuous joint), a motor's torque its limit."""
        low, high = self.action_space.low.copy(), self.action_space.high.copy()
        for j, a in enumerate(self._actuator_ids):
            if self.model.actuator_ctrllimited[a]:
                continue
            if self.actuator_kinds[j] == POSITION_SERVO:
                low[a], high[a] = self._q_range[j]
            else:  # a motor's control is a force: torque / (gain gear)
                per_unit = abs(self.model.actuator_gainprm[a, 0] * self.model.actuator_gear[a, 0])
                high[a] = self._torque_limits[j] / per_unit
                low[a] = -high[a]
        self.action_space = Box(low=low, high=high, dtype=self.action_space.dtype)

    def _make_limits(self, dq_max: Any, ddq_max: Any) -> JointLimits | None:
        return env_joint_limits(self, dq_max, ddq_max)

    def torque_check(self, dq_max: Any, ddq_max: Any = None, *, samples: int = 2000, reserve: float = 0.05,
                     seed: int = 0, refine_starts: int = 8, refine_steps: int = 300) -> TorqueCheck:
        """Which accelerations the actuators can always deliver at ``|dq| <= dq_max`` (rad/s, ``(n,)``):
        :func:`envs.reach_limits.env_torque_check` (``ddq_max`` rad/s², ``(n,)``, default
        ``torque_limit / max M_jj``; ``reserve`` of each torque limit kept free)."""
        return env_torque_check(self, dq_max, ddq_max, samples=samples, reserve=reserve, seed=seed,
                                refine_starts=refine_starts, refine_steps=refine_steps)

    # ------------------------------------------------------------------ gymnasium API
    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        self.do_simulation(action, self.frame_skip)
        observation = self._get_obs()
        reward, info = self._get_rew(observation)
        if self.render_mode == "human":
            self.render()
        # truncation is left to the TimeLimit wrapper added by gymnasium.make
        return observation, reward, False, False, info

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Reset; ``options`` may fix ``"qpos"``, ``"qvel"`` and/or ``"target"`` (each ``(n,)``)."""
        options = dict(options or {})
        unknown = sorted(set(options) - set(_RESET_OPTIONS))
        if unknown:
            raise ParameterError(f"reset options must be among {list(_RESET_OPTIONS)}. Got: {unknown}")
        n = len(self._dof_ids)
        for key, value in options.items():
            arr = np.asarray(value, dtype=np.float64)
            if arr.shape != (n,) or not np.all(np.isfinite(arr)):
                raise ParameterError(f"reset option {key!r} must be a finite array of shape ({n},). Got: {value!r}")
            options[key] = arr
        self._reset_options = options
        try:
            return super().reset(seed=seed)
        finally:
            self._reset_options = {}

    def reset_model(self) -> np.ndarray:
        s, n = self._reset_noise_scale, len(self._dof_ids)
        q_min, q_max = self._q_range[:, 0], self._q_range[:, 1]
        low, high = q_min, q_max  # the initial positions: inside the guarded range (joint_limits)
        if self.joint_limits is not None:
            low = np.where(self._limited, self.joint_limits.q_min, q_min)
            high = np.where(self._limited, self.joint_limits.q_max, q_max)
        mid, half = 0.5 * (low + high), 0.5 * (high - low)
        q0 = mid + s * half * self.np_random.uniform(-1.0, 1.0, size=n)
        dq_max = np.zeros(n) if self.joint_limits is None else self.joint_limits.dq_max
        dq0 = 0.1 * s * dq_max * self.np_random.uniform(-1.0, 1.0, size=n)
        margin = self._target_margin * (q_max - q_min)
        target = self.np_random.uniform(q_min - margin, q_max + margin)
        self.target = self._reset_options.get("target", target)
        qpos, qvel = self.init_qpos.copy(), self.init_qvel.copy()
        qpos[self._qpos_ids] = self._reset_options.get("qpos", q0)
        qvel[self._dof_ids] = self._reset_options.get("qvel", dq0)
        self.set_state(qpos, qvel)
        return self._get_obs()

    # ------------------------------------------------------------------ task
    @property
    def joint_positions(self) -> np.ndarray:
        """Actuated joint positions, rad, ``(n,)``."""
        return self.data.qpos[self._qpos_ids].copy()

    @property
    def joint_velocities(self) -> np.ndarray:
        """Actuated joint velocities, rad/s, ``(n,)``."""
        return self.data.qvel[self._dof_ids].copy()

    def _get_obs(self) -> np.ndarray:
        d, target = self.data, self.target
        q = d.qpos[self._qpos_ids]  # a copy (fancy indexing)
        return np.concatenate((q, d.qvel[self._dof_ids], target, target - q))

    def _get_rew(self, observation: np.ndarray | None = None) -> tuple[float, dict[str, Any]]:
        """Reward and its terms for the current state; ``observation``: this state's :meth:`_get_obs`, whose
        entries ``3 n`` to ``4 n`` (``target - q``) give the distance (the same floating-point operations as
        ``np.linalg.norm(q - target)``: a square root of a dot product, whose terms do not change sign)."""
        n = self._qpos_ids.shape[0]
        error = (self.data.qpos[self._qpos_ids] - self.target) if observation is None else observation[3 * n:4 * n]
        distance = math.sqrt(error.dot(error))
        load = self.joint_torques / self._torque_limits
        # np.mean(np.square(load)) as a sum, then a division by n
        reward_ctrl = -self._reward_control_weight * (float(np.add.reduce(load * load)) / n)
        reward_dist = -distance
        info = {"reward_dist": reward_dist, "reward_ctrl": reward_ctrl, "distance": distance}
        return reward_dist + reward_ctrl, info

    @property
    def joint_torques(self) -> np.ndarray:
        """Torques the controlled joints' actuators apply, N m, ``(n,)``, as of the last ``mj_forward``.

        ``actuator_force`` (after MuJoCo clamped the control to ``ctrlrange`` and the force to
        ``forcerange``) times the gear: for a gear-1 motor, the clipped control.
        """
        # actuator_gear[a, 0] read as a flat take (mjNGEAR = 6 entries per actuator): this runs at every step
        return self.data.actuator_force[self._actuator_ids] * self.model.actuator_gear.take(self._gear_at)

    def torque_limits(self) -> np.ndarray:
        """Largest torque each controlled joint's actuator can give, N m, ``(n,)`` (:func:`joint_torque_limit`)."""
        return self._torque_limits.copy()

    def required_torque_bound(self) -> np.ndarray:
        """Upper bound of the torque needed, at the current state, for any ``|a| <= ddq_max``, N m, ``(n,)``
        (:func:`envs.reach_limits.required_torque_bound`; call after ``mj_forward``)."""
        return required_torque_bound(self)
