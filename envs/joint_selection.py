"""Which joints of a MuJoCo model a monitor or a disturbance acts on, and where their state lives.

:class:`JointIndices` resolves joint names (or, by default, the joints driven by the model's
joint-transmission actuators, in actuator order: :func:`safe_joints.engine.selection.actuated_joint_ids`,
the wrapper's default too) to the indices a substep hook needs: ``qpos`` address, ``dof`` address
and nominal position range. Any hinge/slide joint can be named, actuated or not, whatever its
actuator (unlike :func:`safe_joints.select_joints`, which picks the joints the wrapper *controls*
and checks their actuators).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np

from safe_joints.core.errors import ParameterError, UnsupportedEnvError
from safe_joints.engine.selection import actuated_joint_ids

__all__ = ["JointIndices", "actuated_joint_ids", "limits_of_selection"]

_ONE_DOF = (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))


def _joint_name(model: mujoco.MjModel, joint_id: int) -> str:
    return mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, joint_id) or f"joint{joint_id}"


@dataclass(frozen=True)
class JointIndices:
    """``n`` selected 1-dof joints of a model.

    Attributes:
        names: joint names, length ``n``.
        joint_ids: joint ids, int array ``(n,)``.
        qpos_ids: indices into ``data.qpos``, int array ``(n,)``.
        dof_ids: indices into ``data.qvel`` / ``qfrc_applied``, int array ``(n,)``.
        limited: whether each joint has a position range, bool array ``(n,)``.
        ranges: nominal position ranges ``[lo, hi]`` (rad or m), float array ``(n, 2)``; ``±inf``
            for unlimited joints.
    """

    names: tuple[str, ...]
    joint_ids: np.ndarray
    qpos_ids: np.ndarray
    dof_ids: np.ndarray
    limited: np.ndarray
    ranges: np.ndarray

    @property
    def n(self) -> int:
        return len(self.names)

    @classmethod
    def from_model(cls, model: mujoco.MjModel, joints: Sequence[str] | None = None) -> JointIndices:
        """Select ``joints`` (names) of ``model``, or its actuated hinge/slide joints when None.

        Raises:
            ParameterError: a name is unknown, repeated, or not a hinge/slide joint.
            UnsupportedEnvError: ``joints`` is None and no actuator drives a hinge/slide joint.
        """
        if joints is None:
            ids = actuated_joint_ids(model)
            if not ids:
                raise UnsupportedEnvError(
                    "env must have actuators driving hinge or slide joints (or pass joints=[names]). "
                    f"Got: {model.nu} actuators, none with a joint transmission to a 1-dof joint"
                )
        else:
            if isinstance(joints, str):
                joints = [joints]
            ids = []
            for name in joints:
                j = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, str(name))
                if j < 0:
                    known = [_joint_name(model, i) for i in range(model.njnt)]
                    raise ParameterError(f"joints must name joints of the model {known}. Got: {name!r}")
                if int(model.jnt_type[j]) not in _ONE_DOF:
                    raise ParameterError(f"joints must be hinge or slide joints. Got: {name!r} (a free or ball joint)")
                if j in ids:
                    raise ParameterError(f"joints must not repeat a joint. Got: {name!r} twice")
                ids.append(j)
            if not ids:
                raise ParameterError("joints must name at least one joint. Got: an empty list")
        joint_ids = np.asarray(ids, dtype=np.intp)
        limited = np.asarray(model.jnt_limited[joint_ids], dtype=bool)
        ranges = np.array(model.jnt_range[joint_ids], dtype=np.float64)
        ranges[~limited] = (-np.inf, np.inf)
        return cls(
            names=tuple(_joint_name(model, j) for j in ids),
            joint_ids=joint_ids,
            qpos_ids=np.asarray(model.jnt_qposadr[joint_ids], dtype=np.intp),
            dof_ids=np.asarray(model.jnt_dofadr[joint_ids], dtype=np.intp),
            limited=limited,
            ranges=ranges,
        )


def limits_of_selection(env: Any, selection: JointIndices) -> Any | None:
    """The ``safe_joints.JointLimits`` of the selected joints, from ``env.unwrapped.joint_limits``.

    ``joint_limits`` describes the actuated joints in actuator order; returns None when the env
    has none or when a selected joint is not among them.
    """
    unwrapped = getattr(env, "unwrapped", env)
    limits = getattr(unwrapped, "joint_limits", None)
    if limits is None:
        return None
    actuated = actuated_joint_ids(unwrapped.model)
    if len(actuated) != limits.n or any(int(j) not in actuated for j in selection.joint_ids):
        return None
    return limits[[actuated.index(int(j)) for j in selection.joint_ids]]
