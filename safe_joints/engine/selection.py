"""Which joints of a MuJoCo model the wrapper controls, and which actuators it passes through.

Two selections, one module: :class:`JointIndices` resolves any hinge/slide joints (by name, or the
actuated ones by default) to the indices a substep hook needs (``envs``' monitors and disturbances
use it); :func:`select_joints` picks the joints the wrapper *controls* and checks their actuators.
Both default to the same joints in the same order (:func:`actuated_joint_ids`).

:func:`select_joints` picks the controlled hinge/slide joints (by default every joint driven by a
joint-transmission actuator), builds their :class:`~safe_joints.engine.actuators.ActuatorModel`, and
sorts the rest of the model into

* *tree dofs*: uncontrolled dofs in the kinematic trees of the controlled joints (passive joints,
  fingers below an arm, a pendulum hanging from a link). They move with the controlled joints
  through the mass matrix, so the inverse dynamics solves for their accelerations too;
* *pass-through actuators*: every actuator that does not drive a controlled joint (a tendon
  gripper, servos on finger joints). Their controls come from the policy unchanged, and they must
  not act on a controlled joint.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np

from ..core.checks import as_torque_limits
from ..core.errors import ParameterError, UnsupportedEnvError
from .actuators import ActuatorModel, actuator_model
from .implicit import has_velocity_coupling

__all__ = ["JointIndices", "JointSelection", "actuated_joint_ids", "select_joints"]

_ONE_DOF = (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))
_MOMENT_SAMPLES = 4  # configurations at which pass-through actuators' moment arms are probed


@dataclass(frozen=True, eq=False)
class JointSelection:
    """Controlled one-DoF joints of a model, in actuator order (arrays ``(n,)`` unless stated).

    Attributes:
        names: joint names.
        joint_ids, qpos_adr, dof_adr, actuator_ids: MuJoCo indices.
        actuators: the controlled joints' :class:`~safe_joints.engine.actuators.ActuatorModel`.
        limited: whether the joint has a position range.
        q_low, q_high: the model's position range (meaningful where ``limited``).
        tree_dofs: ``(nc,)`` uncontrolled dofs in the controlled joints' kinematic trees.
        pass_through: ``(np,)`` ids of the actuators that drive no controlled joint, in actuator order.
        pass_low, pass_high: ``(np,)`` their control ranges (``±inf`` if unlimited).
        velocity_coupled: the integrator's implicit term on the controlled trees is more than its diagonal
            (:func:`~safe_joints.engine.implicit.has_velocity_coupling`): the inverse dynamics evaluates
            it at every substep.
    """

    names: tuple[str, ...]
    joint_ids: np.ndarray
    qpos_adr: np.ndarray
    dof_adr: np.ndarray
    actuator_ids: np.ndarray
    actuators: ActuatorModel
    limited: np.ndarray
    q_low: np.ndarray
    q_high: np.ndarray
    tree_dofs: np.ndarray
    pass_through: np.ndarray
    pass_low: np.ndarray
    pass_high: np.ndarray
    velocity_coupled: bool = False

    @property
    def n(self) -> int:
        """Number of controlled joints."""
        return len(self.names)


def _name(model: mujoco.MjModel, obj: Any, idx: int) -> str:
    return mujoco.mj_id2name(model, obj, idx) or f"#{idx}"


def _joint_actuators(model: mujoco.MjModel, default: bool) -> dict[int, list[int]]:
    """Joint id -> actuators with a joint transmission on it (hinge/slide joints only)."""
    by_joint: dict[int, list[int]] = {}
    for a in range(model.nu):
        if model.actuator_trntype[a] != int(mujoco.mjtTrn.mjTRN_JOINT):
            continue
        j = int(model.actuator_trnid[a, 0])
        if model.jnt_type[j] not in _ONE_DOF:
            if default:
                raise UnsupportedEnvError(
                    f"actuated joints must be hinge or slide joints. Got: {mujoco.mjtJoint(model.jnt_type[j]).name} "
                    f"joint {_name(model, mujoco.mjtObj.mjOBJ_JOINT, j)!r}")
            continue
        by_joint.setdefault(j, []).append(a)
    return by_joint


def actuated_joint_ids(model: mujoco.MjModel) -> list[int]:
    """Ids of the hinge/slide joints driven by joint-transmission actuators, in actuator order (a joint
    driven by several actuators appears once, at its first): the joints and order of the wrapper's
    default selection (:func:`select_joints` also refuses an actuated ball or free joint, which this skips)
    and of the monitors and disturbances in ``envs``."""
    return list(_joint_actuators(model, default=False))


def _chosen(model: mujoco.MjModel, joints: Sequence[str | int] | str | int | None,
            by_joint: dict[int, list[int]]) -> list[int]:
    if isinstance(joints, (str, int, np.integer)):  # one joint, not a sequence of characters
        joints = [joints]
    if joints is not None and len(joints) == 0:
        raise ParameterError(f"joints must name at least one joint. Got: {list(joints)!r}")
    if joints is None:
        if not by_joint:
            if model.nu == 0:
                raise UnsupportedEnvError("env must have actuated hinge or slide joints. Got: no actuator")
            raise UnsupportedEnvError(
                f"actuator {_name(model, mujoco.mjtObj.mjOBJ_ACTUATOR, 0)!r} must drive a hinge or slide joint "
                f"directly (transmission joint) for the joint to be controlled. "
                f"Got: {mujoco.mjtTrn(int(model.actuator_trntype[0])).name}")
        return list(by_joint)
    chosen = []
    for item in joints:
        if isinstance(item, (bool, np.bool_)) or not isinstance(item, (str, int, np.integer)):
            raise ParameterError(f"joints must be joint names or ids. Got: {item!r}")
        j = int(item) if isinstance(item, (int, np.integer)) else mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT,
                                                                                    item)
        if j not in by_joint:
            known = [_name(model, mujoco.mjtObj.mjOBJ_JOINT, k) for k in by_joint]
            raise ParameterError(f"joints must name actuated hinge/slide joints {known}. Got: {item!r}")
        if j in chosen:
            raise ParameterError(f"joints must not repeat a joint. Got: {item!r} twice")
        chosen.append(j)
    return sorted(chosen, key=lambda j: by_joint[j][0])


def _moments(model: mujoco.MjModel, rng: np.random.Generator) -> np.ndarray:
    """``(nu, nv)``: 1 where an actuator's moment arm on a dof is nonzero at some probed configuration."""
    data = mujoco.MjData(model)
    dense = np.zeros((model.nu, model.nv))
    touched = np.zeros((model.nu, model.nv), dtype=bool)
    limited = model.jnt_limited.astype(bool)
    for k in range(_MOMENT_SAMPLES):
        data.qpos[:] = model.qpos0
        if k:
            for j in np.flatnonzero((model.jnt_type == mujoco.mjtJoint.mjJNT_HINGE)
                                    | (model.jnt_type == mujoco.mjtJoint.mjJNT_SLIDE)):
                lo, hi = model.jnt_range[j] if limited[j] else (-1.0, 1.0)
                data.qpos[model.jnt_qposadr[j]] = rng.uniform(lo, hi)
        mujoco.mj_forward(model, data)
        mujoco.mju_sparse2dense(dense, data.actuator_moment, data.moment_rownnz, data.moment_rowadr,
                                data.moment_colind)
        touched |= dense != 0.0
    return touched.astype(np.float64)


def select_joints(model: mujoco.MjModel, joints: Sequence[str | int] | str | int | None = None, *,
                  torque_limits: Any = None) -> JointSelection:
    """The controlled hinge/slide joints of ``model`` (default: all driven by a joint-transmission
    actuator; or the subset ``joints``: names or ids, or one of them) and what else moves with them.

    ``torque_limits``: N m, scalar or ``(n,)`` positive (in the order of the selection: actuator
    order), the user's limits of the controlled joints' actuator torques, for a model without them
    (see :func:`~safe_joints.engine.actuators.actuator_model`); a :class:`~safe_joints.ParameterError`
    if not finite and positive.

    Raises :class:`~safe_joints.UnsupportedEnvError` for an actuator of a controlled joint that
    :func:`~safe_joints.engine.actuators.check_controllable` refuses, a controlled joint with several
    actuators or moved by a pass-through actuator (a tendon, site or body transmission), what
    couples the controlled trees to others through the integrator's implicit term
    (:func:`~safe_joints.engine.implicit.has_velocity_coupling`), an actuated free/ball joint in the default
    selection, and when no controlled joint has a position range.
    """
    by_joint = _joint_actuators(model, joints is None)
    chosen = _chosen(model, joints, by_joint)
    for j in chosen:
        if len(by_joint[j]) > 1:
            raise UnsupportedEnvError(f"each controlled joint must have one actuator. Got: several on joint "
                                      f"{_name(model, mujoco.mjtObj.mjOBJ_JOINT, j)!r}")
    acts = np.array([by_joint[j][0] for j in chosen], dtype=np.intp)
    user = None if torque_limits is None else as_torque_limits(torque_limits, len(chosen))
    actuators = actuator_model(model, acts, user)
    dofs = model.jnt_dofadr[chosen].astype(np.intp)
    others = np.array([a for a in range(model.nu) if a not in set(acts.tolist())], dtype=np.intp)
    moments = _moments(model, np.random.default_rng(0))
    for a in others:
        hit = np.flatnonzero(moments[a, dofs])
        if hit.size:
            raise UnsupportedEnvError(
                f"actuator {_name(model, mujoco.mjtObj.mjOBJ_ACTUATOR, int(a))!r} must not move a controlled joint "
                f"(each is driven by its own joint actuator alone). Got: its "
                f"{mujoco.mjtTrn(int(model.actuator_trntype[a])).name} transmission moves joint "
                f"{_name(model, mujoco.mjtObj.mjOBJ_JOINT, chosen[int(hit[0])])!r}")
    trees = set(model.dof_treeid[dofs].tolist())
    tree_dofs = np.array([v for v in range(model.nv) if model.dof_treeid[v] in trees and v not in set(dofs.tolist())],
                         dtype=np.intp)
    coupled = has_velocity_coupling(model, np.concatenate([dofs, tree_dofs]), moments, others)
    jids = np.array(chosen, dtype=np.intp)
    limited = model.jnt_limited[jids].astype(bool)
    if not limited.any():
        raise UnsupportedEnvError("env must have at least one actuated joint with a position range. Got: none limited")
    pass_limited = model.actuator_ctrllimited[others] > 0
    return JointSelection(
        names=tuple(_name(model, mujoco.mjtObj.mjOBJ_JOINT, j) for j in chosen),
        joint_ids=jids,
        qpos_adr=model.jnt_qposadr[jids].astype(np.intp),
        dof_adr=dofs,
        actuator_ids=acts,
        actuators=actuators,
        limited=limited,
        q_low=model.jnt_range[jids, 0].astype(np.float64),
        q_high=model.jnt_range[jids, 1].astype(np.float64),
        tree_dofs=tree_dofs,
        pass_through=others,
        pass_low=np.where(pass_limited, model.actuator_ctrlrange[others, 0], -np.inf),
        pass_high=np.where(pass_limited, model.actuator_ctrlrange[others, 1], np.inf),
        velocity_coupled=coupled,
    )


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
        """Number of selected joints."""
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
                    known = [_name(model, mujoco.mjtObj.mjOBJ_JOINT, i) for i in range(model.njnt)]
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
            names=tuple(_name(model, mujoco.mjtObj.mjOBJ_JOINT, j) for j in ids),
            joint_ids=joint_ids,
            qpos_ids=np.asarray(model.jnt_qposadr[joint_ids], dtype=np.intp),
            dof_ids=np.asarray(model.jnt_dofadr[joint_ids], dtype=np.intp),
            limited=limited,
            ranges=ranges,
        )
