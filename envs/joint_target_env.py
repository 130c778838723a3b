"""Common base of the joint-space target-reaching tasks (:mod:`envs.single_joint`, :mod:`envs.arm_reach`).

The robot has ``n`` motor-actuated, limited hinge joints (gear 1, so an action is a joint torque).
At every reset a joint-space target is drawn, part of which lies beyond the joint limits: a good
policy presses against the limits, which is where a safety layer is needed.
"""

from __future__ import annotations

from os import path
from typing import Any, ClassVar

import mujoco
import numpy as np
from gymnasium import utils
from gymnasium.envs.mujoco import MujocoEnv
from gymnasium.spaces import Box

from safe_joints import JointLimits
from safe_joints.errors import ParameterError

from .joint_selection import actuated_joint_ids

__all__ = ["ASSETS", "JointTargetEnv"]

ASSETS = path.join(path.dirname(__file__), "assets")
_RESET_OPTIONS = ("qpos", "qvel", "target")


def asset_path(xml_file: str) -> str:
    """``xml_file`` as given when it is a path (``/``, ``.``, ``~``), else a file of ``envs/assets``."""
    if xml_file.startswith(("/", ".", "~")):
        return path.expanduser(xml_file)
    return path.join(ASSETS, xml_file)


class JointTargetEnv(MujocoEnv):
    """Reach a joint-space target with ``n`` torque-controlled joints (see the subclasses' docs).

    Subclasses set ``DQ_MAX`` and ``DDQ_MAX`` (``(n,)``, rad/s and rad/s²) and the defaults of
    ``xml_file``, ``frame_skip`` and ``default_camera_config`` (``XML_FILE``, ``FRAME_SKIP``,
    ``CAMERA_CONFIG``); the position limits are the XML joint ranges of the actuated joints.
    """

    DQ_MAX: ClassVar[np.ndarray]
    DDQ_MAX: ClassVar[np.ndarray]
    XML_FILE: ClassVar[str]
    FRAME_SKIP: ClassVar[int]
    CAMERA_CONFIG: ClassVar[dict[str, Any]]

    metadata: dict[str, Any] = {"render_modes": ["human", "rgb_array", "depth_array", "rgbd_tuple"]}

    def __init__(
        self,
        xml_file: str | None = None,
        frame_skip: int | None = None,
        default_camera_config: dict[str, Any] | None = None,
        reset_noise_scale: float = 0.5,
        target_margin: float = 0.25,
        reward_control_weight: float = 1e-3,
        **kwargs: Any,
    ) -> None:
        xml_file = self.XML_FILE if xml_file is None else xml_file
        frame_skip = self.FRAME_SKIP if frame_skip is None else frame_skip
        default_camera_config = self.CAMERA_CONFIG if default_camera_config is None else default_camera_config
        # EzPickle rebuilds type(self) with these arguments, so the subclasses need not call it
        utils.EzPickle.__init__(self, xml_file, frame_skip, default_camera_config, reset_noise_scale, target_margin,
                                reward_control_weight, **kwargs)
        if not isinstance(frame_skip, (int, np.integer)) or isinstance(frame_skip, bool) or frame_skip < 1:
            raise ParameterError(f"frame_skip must be a positive integer. Got: {frame_skip!r}")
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

        n = len(self.DQ_MAX)
        MujocoEnv.__init__(
            self,
            asset_path(xml_file),
            int(frame_skip),
            observation_space=Box(low=-np.inf, high=np.inf, shape=(4 * n,), dtype=np.float64),
            default_camera_config=default_camera_config,
            **kwargs,
        )
        self.metadata = {**type(self).metadata, "render_fps": int(np.round(1.0 / self.dt))}

        joint_ids = actuated_joint_ids(self.model)
        if len(joint_ids) != n or self.model.nu != n or not all(self.model.jnt_limited[joint_ids]):
            raise ParameterError(
                f"xml_file must define {n} motors on {n} distinct limited hinge joints. Got: {self.model.nu} "
                f"actuators on {len(joint_ids)} joints in {xml_file!r}"
            )
        self._qpos_ids = np.asarray(self.model.jnt_qposadr[joint_ids], dtype=np.intp)
        self._dof_ids = np.asarray(self.model.jnt_dofadr[joint_ids], dtype=np.intp)
        q_range = self.model.jnt_range[joint_ids]
        self.joint_limits = JointLimits(q_range[:, 0], q_range[:, 1], self.DQ_MAX, self.DDQ_MAX)
        self._ctrl_scale = np.max(np.abs(self.model.actuator_ctrlrange), axis=1)
        self.target = 0.5 * (self.joint_limits.q_min + self.joint_limits.q_max)

    # ------------------------------------------------------------------ gymnasium API
    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        self.do_simulation(action, self.frame_skip)
        observation = self._get_obs()
        reward, info = self._get_rew()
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
        n = self.joint_limits.n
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
        limits, s = self.joint_limits, self._reset_noise_scale
        n = limits.n
        mid, half = 0.5 * (limits.q_min + limits.q_max), 0.5 * limits.q_range
        q0 = mid + s * half * self.np_random.uniform(-1.0, 1.0, size=n)
        dq0 = 0.1 * s * limits.dq_max * self.np_random.uniform(-1.0, 1.0, size=n)
        margin = self._target_margin * limits.q_range
        target = self.np_random.uniform(limits.q_min - margin, limits.q_max + margin)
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
        q, dq = self.joint_positions, self.joint_velocities
        return np.concatenate([q, dq, self.target, self.target - q])

    def _get_rew(self) -> tuple[float, dict[str, Any]]:
        distance = float(np.linalg.norm(self.joint_positions - self.target))
        ctrl = np.clip(self.data.ctrl, self.model.actuator_ctrlrange[:, 0], self.model.actuator_ctrlrange[:, 1])
        reward_ctrl = -self._reward_control_weight * float(np.mean(np.square(ctrl / self._ctrl_scale)))
        reward_dist = -distance
        info = {"reward_dist": reward_dist, "reward_ctrl": reward_ctrl, "distance": distance}
        return reward_dist + reward_ctrl, info

    def torque_limits(self) -> np.ndarray:
        """Largest torque each motor can give, N m, ``(n,)`` (``|ctrlrange|`` times ``|gear|``)."""
        return self._ctrl_scale * np.abs(self.model.actuator_gear[:, 0])

    def required_torque_bound(self) -> np.ndarray:
        """Upper bound of the torque needed, at the current state, for any ``|a| <= ddq_max``, ``(n,)``.

        ``|(M + h diag(damping_implicit)) a + bias - passive|`` is maximised over the box of ``a``
        by ``|M + h D| @ ddq_max + |bias - passive|`` (Euler treats damping implicitly; RK4 does not).
        Call after ``mj_forward``.
        """
        m, d = self.model, self.data
        M = np.zeros((m.nv, m.nv))
        mujoco.mj_fullM(m, d, M)
        if int(m.opt.integrator) != int(mujoco.mjtIntegrator.mjINT_RK4):
            M += np.diag(m.opt.timestep * m.dof_damping)
        idx = self._dof_ids
        drift = (d.qfrc_bias - d.qfrc_passive)[idx]
        return np.abs(M[np.ix_(idx, idx)]) @ self.joint_limits.ddq_max + np.abs(drift)
