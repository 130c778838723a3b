"""The actuated joints of a MuJoCo model and what their actuators can do.

* :func:`select_joints` finds the actuated one-DoF joints (hinge, slide) of a model and their motor
  actuators, and rejects what the inverse dynamics cannot handle, with a clear error.
* :func:`estimate_ddq_max` estimates the acceleration every joint can always reach.

The controls that realise a commanded acceleration are set by
:class:`safe_joints.controller.AccelerationController`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np

from .errors import ParameterError, UnsupportedEnvError

__all__ = ["JointSelection", "select_joints", "estimate_ddq_max"]

_ONE_DOF = (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))


@dataclass(frozen=True, eq=False)
class JointSelection:
    """Actuated one-DoF joints of a model, in actuator order (all arrays have shape ``(n,)``).

    Attributes:
        names: joint names.
        joint_ids, qpos_adr, dof_adr, actuator_ids: MuJoCo indices.
        gain: joint torque (or force) per unit of control, ``gear * gainprm[0]``.
        ctrl_low, ctrl_high: control range (``±inf`` if unlimited), forcerange folded in.
        limited: whether the joint has a position range.
        q_low, q_high: the model's position range (meaningful where ``limited``).
    """

    names: tuple[str, ...]
    joint_ids: np.ndarray
    qpos_adr: np.ndarray
    dof_adr: np.ndarray
    actuator_ids: np.ndarray
    gain: np.ndarray
    ctrl_low: np.ndarray
    ctrl_high: np.ndarray
    limited: np.ndarray
    q_low: np.ndarray
    q_high: np.ndarray

    @property
    def n(self) -> int:
        return len(self.names)


def _name(model: mujoco.MjModel, obj: Any, idx: int) -> str:
    return mujoco.mj_id2name(model, obj, idx) or f"#{idx}"


def _check_motor(model: mujoco.MjModel, a: int) -> None:
    name = _name(model, mujoco.mjtObj.mjOBJ_ACTUATOR, a)
    if model.actuator_trntype[a] != mujoco.mjtTrn.mjTRN_JOINT:
        raise UnsupportedEnvError(
            f"actuator {name!r} must drive a joint directly (transmission 'joint'). "
            f"Got: {mujoco.mjtTrn(model.actuator_trntype[a]).name}"
        )
    kinds = (model.actuator_dyntype[a], model.actuator_gaintype[a], model.actuator_biastype[a])
    if kinds != (mujoco.mjtDyn.mjDYN_NONE, mujoco.mjtGain.mjGAIN_FIXED, mujoco.mjtBias.mjBIAS_NONE):
        raise UnsupportedEnvError(
            f"actuator {name!r} must be a motor (dyntype none, gaintype fixed, biastype none). Got: "
            f"{mujoco.mjtDyn(kinds[0]).name}, {mujoco.mjtGain(kinds[1]).name}, {mujoco.mjtBias(kinds[2]).name}"
        )


def _ancestors(model: mujoco.MjModel, dof: int) -> set[int]:
    out = set()
    parent = int(model.dof_parentid[dof])
    while parent >= 0:
        out.add(parent)
        parent = int(model.dof_parentid[parent])
    return out


def select_joints(model: mujoco.MjModel,
                  joints: Sequence[str | int] | str | int | None = None) -> JointSelection:
    """The actuated hinge/slide joints of ``model`` (or the subset ``joints``: names or ids, or one of them).

    Raises :class:`~safe_joints.UnsupportedEnvError` for actuators that are not motors on a joint,
    actuated free/ball joints, joints with several actuators, unselected dofs in the kinematic chain
    of a selected joint, above or below it (their accelerations would couple through the mass
    matrix), and when no selected joint has a position range.
    """
    by_joint: dict[int, int] = {}
    for a in range(model.nu):
        _check_motor(model, a)
        j = int(model.actuator_trnid[a, 0])
        jname = _name(model, mujoco.mjtObj.mjOBJ_JOINT, j)
        if model.jnt_type[j] not in _ONE_DOF:
            raise UnsupportedEnvError(
                f"actuated joints must be hinge or slide joints. Got: {mujoco.mjtJoint(model.jnt_type[j]).name} "
                f"joint {jname!r}"
            )
        if j in by_joint:
            raise UnsupportedEnvError(f"each joint must have one actuator. Got: several on joint {jname!r}")
        by_joint[j] = a
    if not by_joint:
        raise UnsupportedEnvError("env must have actuated hinge or slide joints. Got: no actuator")
    if isinstance(joints, (str, int, np.integer)):  # one joint, not a sequence of characters
        joints = [joints]
    if joints is not None and len(joints) == 0:
        raise ParameterError(f"joints must name at least one joint. Got: {list(joints)!r}")
    if joints is None:
        chosen = list(by_joint)
    else:
        chosen = []
        for item in joints:
            if isinstance(item, (int, np.integer)):
                j = int(item)
            else:
                j = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, item)
            if j not in by_joint:
                known = [_name(model, mujoco.mjtObj.mjOBJ_JOINT, k) for k in by_joint]
                raise ParameterError(f"joints must name actuated hinge/slide joints {known}. Got: {item!r}")
            chosen.append(int(j))
        chosen.sort(key=lambda j: by_joint[j])
    dofs = [int(model.jnt_dofadr[j]) for j in chosen]
    selected = set(dofs)
    for dof in range(model.nv):  # ancestors and descendants of selected dofs couple through M
        if dof in selected:
            continue
        lineage = _ancestors(model, dof)
        if lineage & selected or any(dof in _ancestors(model, d) for d in dofs):
            other = _name(model, mujoco.mjtObj.mjOBJ_JOINT, int(model.dof_jntid[dof]))
            raise UnsupportedEnvError(
                f"every dof in the kinematic chain of a selected joint must be selected and actuated. "
                f"Got: joint {other!r} is in that chain but not selected"
            )
    acts = np.array([by_joint[j] for j in chosen])
    gain = model.actuator_gear[acts, 0] * model.actuator_gainprm[acts, 0]
    lo = np.where(model.actuator_ctrllimited[acts] > 0, model.actuator_ctrlrange[acts, 0], -np.inf)
    hi = np.where(model.actuator_ctrllimited[acts] > 0, model.actuator_ctrlrange[acts, 1], np.inf)
    force_lo = np.where(model.actuator_forcelimited[acts] > 0, model.actuator_forcerange[acts, 0], -np.inf)
    force_hi = np.where(model.actuator_forcelimited[acts] > 0, model.actuator_forcerange[acts, 1], np.inf)
    g = model.actuator_gainprm[acts, 0]
    lo = np.maximum(lo, np.where(g > 0, force_lo / g, force_hi / g))
    hi = np.minimum(hi, np.where(g > 0, force_hi / g, force_lo / g))
    jids = np.array(chosen)
    limited = model.jnt_limited[jids].astype(bool)
    if not limited.any():
        raise UnsupportedEnvError("env must have at least one actuated joint with a position range. Got: none limited")
    return JointSelection(
        names=tuple(_name(model, mujoco.mjtObj.mjOBJ_JOINT, j) for j in chosen),
        joint_ids=jids,
        qpos_adr=model.jnt_qposadr[jids].astype(np.intp),
        dof_adr=np.array(dofs, dtype=np.intp),
        actuator_ids=acts.astype(np.intp),
        gain=gain.astype(np.float64),
        ctrl_low=lo,
        ctrl_high=hi,
        limited=limited,
        q_low=model.jnt_range[jids, 0].astype(np.float64),
        q_high=model.jnt_range[jids, 1].astype(np.float64),
    )


def estimate_ddq_max(model: mujoco.MjModel, selection: JointSelection | None = None, *,
                     dq_max: Any = 0.0, samples: int = 256, safety: float = 0.5, seed: int = 0) -> np.ndarray:
    """Acceleration each selected joint can always reach with its actuators, rad/s², ``(n,)``.

    Samples ``samples`` configurations (uniform in the joint ranges, ``±pi`` for unlimited joints;
    the other dofs at ``qpos0``) and velocities ``|dq| <= dq_max``, and returns ``s * r`` with
    ``r_j = tau_max_j / M_jj(qpos0)`` (the shape of the estimate) and the largest ``s`` such that
    every row satisfies ``sum_j |M_ij| s r_j + |bias_i - passive_i| <= tau_max_i`` at every sample,
    times ``safety`` (the default 0.5 keeps half the torque for contact forces and model error).
    ``tau_max`` is the smaller magnitude of the control range times the gain.

    Raises :class:`~safe_joints.UnsupportedEnvError` if the actuators are unlimited or cannot even
    hold the joints at some sampled state.
    """
    sel = select_joints(model) if selection is None else selection
    tau_max = np.minimum(-sel.ctrl_low, sel.ctrl_high) * np.abs(sel.gain)
    if not np.all(np.isfinite(tau_max)) or np.any(tau_max <= 0):
        raise UnsupportedEnvError(
            f"actuators must have a finite, two-sided control range to estimate ddq_max. Got: tau_max {tau_max}")
    rng = np.random.default_rng(seed)
    data = mujoco.MjData(model)
    dofs = sel.dof_adr
    dq_max = np.broadcast_to(np.asarray(dq_max, dtype=np.float64), (sel.n,))
    full = np.zeros((model.nv, model.nv))
    low = np.where(sel.limited, sel.q_low, -np.pi)
    high = np.where(sel.limited, sel.q_high, np.pi)
    mats, spares = [], []
    for i in range(samples):
        data.qpos[:] = model.qpos0
        data.qvel[:] = 0.0
        if i > 0:
            data.qpos[sel.qpos_adr] = rng.uniform(low, high)
            data.qvel[dofs] = rng.uniform(-dq_max, dq_max)
        mujoco.mj_forward(model, data)
        mujoco.mj_fullM(model, data, full)
        mats.append(np.abs(full[np.ix_(dofs, dofs)]) + np.diag(model.dof_damping[dofs] * model.opt.timestep))
        load = np.abs(data.qfrc_bias[dofs] - data.qfrc_passive[dofs])
        spare = tau_max - load
        if np.any(spare <= 0):
            j = int(np.argmin(spare))
            raise UnsupportedEnvError(
                f"actuators must be able to hold the joints. Got: joint {sel.names[j]!r} needs {load[j]:.4g} "
                f"of {tau_max[j]:.4g} at a sampled state"
            )
        spares.append(spare)
    mats, spares = np.array(mats), np.array(spares)
    shape = tau_max / np.diagonal(mats[0])
    scale = float(np.min(spares / (mats @ shape)))
    return safety * scale * shape
