"""Velocity margins for contact impacts: :func:`estimate_impact_margin`.

An impact (a finger hitting a table) stops the relative motion at the contact within one substep,
with constraint forces far beyond the motors and outside any ``|w| <= wbar``: no control of that
substep can cancel it, so the robust bounds cannot absorb it, and the velocity it leaves a light
joint with can exceed the joint's limit (see ``docs/results.md``, the callback recorder on
Pusher-v5). What the wrapper can do is move slowly enough that no impact can push a joint past
its limit: a ``velocity_margin``.

The model (``docs/theory.md``, "Impacts"): a perfectly inelastic impact at contacts with Jacobian
``J`` (rows in the contacts' frames) maps the velocity ``dq`` to the closest velocity, in the metric
``Mt = M + diag(implicit)`` of the substep's velocity update, with ``J dq+ = 0``:

    dq+ = (I - P) dq,   P = Mt^-1 J^T (J Mt^-1 J^T)^+ J,

with the normal rows only (a frictionless impact) or all three rows of each contact (the contact
sticks); MuJoCo's soft, frictional contacts lie between, and the larger of the two bounds is used.
If every controlled joint ``j`` enters the impact with ``|dq_j| <= s dq_max_j`` (and the other
dofs at rest), then ``|dq+_i| <= s sum_j |(I - P)_ij| dq_max_j = s F_i dq_max_i``: the
*amplification* ``F_i``. ``dq`` here is the velocity the substep would end with without the
impact (MuJoCo solves the contact forces with the substep's velocity update: the impact projects
the unconstrained update), which the robust bounds keep within ``|dq_j| <= s dq_max_j`` under any
``|w| <= wbar`` when ``s dq_max`` is the velocity limit they enforce. So ``s = 1 / max_i F_i``
keeps every joint within ``dq_max`` after any such impact, with the margin
``velocity_margin = (1 - s) dq_max``.

``F`` depends on the configuration and the contact points, which only a simulation of the robot's
contacts gives: :func:`estimate_impact_margin` takes the largest ``F_i`` over the contact states a
random-control rollout of the env visits. It is a sampled bound, not a proof: contact states never
visited, moving objects (their velocities are taken as 0) and elastic contacts (``solref`` with a
damping ratio below 1) are outside it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np

from ._checks import as_per_joint
from .actuators import implicit_diagonal
from .errors import ParameterError
from .selection import select_joints

__all__ = ["ImpactMargin", "impact_amplification", "estimate_impact_margin"]

_RCOND = 1e-9  # pseudo-inverse cut-off: contacts whose rows are (almost) dependent, e.g. two on one edge


@dataclass(frozen=True, eq=False)
class ImpactMargin:
    """What :func:`estimate_impact_margin` found, per controlled joint (arrays ``(n,)``).

    Attributes:
        joints: names of the controlled joints.
        dq_max: the nominal velocity limits, rad/s.
        amplification: the largest ``F_i`` over the sampled contact states (1: no contact met).
        scale: ``s``, the fraction of ``dq_max`` the joints may move at.
        velocity_margin: ``(1 - s) dq_max``, rad/s: the ``SafeJointsWrapper(velocity_margin=...)``.
        substeps, contact_substeps: substeps simulated, and those with a contact on the controlled
            joints' kinematic trees.
        worst_qpos: ``(nq,)`` ``data.qpos`` of the contact state with the smallest ``s`` (None: no
            contact met).
    """

    joints: tuple[str, ...]
    dq_max: np.ndarray
    amplification: np.ndarray
    scale: float
    velocity_margin: np.ndarray
    substeps: int
    contact_substeps: int
    worst_qpos: np.ndarray | None


def _tree_bodies(model: mujoco.MjModel, dofs: np.ndarray) -> np.ndarray:
    """``(nbody,)`` bool: the bodies of the kinematic trees that contain one of ``dofs``."""
    return np.isin(model.body_treeid, model.dof_treeid[dofs])


def _contact_rows(model: mujoco.MjModel, data: mujoco.MjData, moved: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(normal, all)``: the Jacobian rows ``(k, nv)`` / ``(3k, nv)`` of the relative velocity, in their
    frames, at the ``k`` active contacts that touch a body in ``moved``."""
    jac1, jac2 = np.zeros((3, model.nv)), np.zeros((3, model.nv))
    normal, every = [], []
    for i in range(data.ncon):
        con = data.contact[i]
        b1, b2 = model.geom_bodyid[con.geom1], model.geom_bodyid[con.geom2]
        # efc_address < 0: within the margin but excluded (gap) or disabled, no constraint force
        if con.efc_address < 0 or not (moved[b1] or moved[b2]):
            continue
        mujoco.mj_jac(model, data, jac1, None, con.pos, b1)
        mujoco.mj_jac(model, data, jac2, None, con.pos, b2)
        frame = con.frame.reshape(3, 3)  # rows: the normal, then the two tangents
        rows = frame @ (jac2 - jac1)
        normal.append(rows[0])
        every.append(rows if con.dim >= 3 else rows[:1])  # condim 1: frictionless
    if not normal:
        return np.zeros((0, model.nv)), np.zeros((0, model.nv))
    return np.array(normal), np.vstack(every)


def _as_dq_max(dq_max: Any, n: int) -> np.ndarray:
    arr = as_per_joint("dq_max", dq_max, n, what="a positive number")
    if not (np.isfinite(arr).all() and (arr > 0).all()):
        raise ParameterError(f"dq_max must be positive and finite, rad/s. Got: {dq_max!r}")
    return arr


def _amplification(model: mujoco.MjModel, data: mujoco.MjData, dofs: np.ndarray, dq_max: np.ndarray,
                   moved: np.ndarray, full: np.ndarray) -> np.ndarray | None:
    """``F`` of :func:`impact_amplification`, or None without a contact on the bodies ``moved``
    (``full``: ``(nv, nv)`` scratch for the dense inertia)."""
    normal, every = _contact_rows(model, data, moved)
    if normal.shape[0] == 0:
        return None
    mujoco.mj_fullM(model, data, full)
    mt_inv = np.linalg.inv(full + np.diag(implicit_diagonal(model)))
    worst = np.zeros(dofs.size)
    for rows in (normal, every):
        gram = rows @ mt_inv @ rows.T
        post = np.eye(model.nv) - mt_inv @ rows.T @ np.linalg.pinv(gram, rcond=_RCOND) @ rows
        worst = np.maximum(worst, np.abs(post[np.ix_(dofs, dofs)]) @ dq_max / dq_max)
    return worst


def impact_amplification(model: mujoco.MjModel, data: mujoco.MjData, dofs: Any, dq_max: Any) -> np.ndarray:
    """``F`` ``(n,)`` at ``data``'s active contacts (after ``mj_forward`` or a step): the largest
    ratio ``|dq+_i| / (s dq_max_i)`` an inelastic impact there can give controlled dof ``dofs[i]``
    (dof addresses) from velocities ``|dq_j| <= s dq_max_j`` (rad/s) of the controlled dofs, the
    others at rest; the worse of a frictionless and a sticking impact (module docstring). All ones
    without a contact on the controlled dofs' kinematic trees."""
    dofs = np.asarray(dofs, dtype=np.intp).reshape(-1)
    if dofs.size == 0 or dofs.min() < 0 or dofs.max() >= model.nv:
        raise ParameterError(f"dofs must be dof addresses in [0, {model.nv}). Got: {dofs.tolist()}")
    dq_max = _as_dq_max(dq_max, dofs.size)
    factor = _amplification(model, data, dofs, dq_max, _tree_bodies(model, dofs), np.zeros((model.nv, model.nv)))
    return np.ones(dofs.size) if factor is None else factor


def _as_positive_int(name: str, value: Any) -> int:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ParameterError(f"{name} must be a positive integer. Got: {value!r}")
    return int(value)


def estimate_impact_margin(env: gym.Env, dq_max: Any, *, joints: Any = None, steps: int = 20_000,
                           episode_steps: int = 100, seed: int = 0) -> ImpactMargin:
    """The ``velocity_margin`` that keeps the controlled joints within ``dq_max`` (rad/s, scalar or
    ``(n,)``) after the inelastic impacts of ``steps`` env steps of uniformly random controls
    (held for ``frame_skip`` substeps, the env reset every ``episode_steps`` steps).

    ``env`` is a MuJoCo env (``env.unwrapped.model``/``data``; it is reset and stepped here, not
    wrapped); ``joints`` as in :func:`~safe_joints.select_joints`. The physics runs on the env's own
    ``MjData`` through ``mujoco.mj_step``, checking the contacts of every substep (those MuJoCo found
    at its start state). Returns an
    :class:`ImpactMargin`; see the module docstring for what the bound covers.
    """
    steps = _as_positive_int("steps", steps)
    episode_steps = _as_positive_int("episode_steps", episode_steps)
    base = env.unwrapped
    model, data = getattr(base, "model", None), getattr(base, "data", None)
    if not isinstance(model, mujoco.MjModel) or not isinstance(data, mujoco.MjData):
        raise ParameterError(f"env must be a MuJoCo env (env.unwrapped.model and .data). Got: {type(base).__name__}")
    selection = select_joints(model, joints)
    dofs = selection.dof_adr
    dq_max = _as_dq_max(dq_max, dofs.size)
    frame_skip = int(getattr(base, "frame_skip", 1))
    rng = np.random.default_rng(seed)
    low, high = model.actuator_ctrlrange[:, 0].copy(), model.actuator_ctrlrange[:, 1].copy()
    unlimited = model.actuator_ctrllimited == 0
    low[unlimited], high[unlimited] = -1.0, 1.0  # (an unlimited control: a unit draw)
    moved, full, start = _tree_bodies(model, dofs), np.zeros((model.nv, model.nv)), np.zeros(model.nq)
    amplification = np.ones(dofs.size)
    best_scale, worst_qpos, contacts = 1.0, None, 0
    env.reset(seed=seed)
    for k in range(steps):
        if k and k % episode_steps == 0:
            env.reset()
        data.ctrl[:] = rng.uniform(low, high)
        for _ in range(frame_skip):
            np.copyto(start, data.qpos)
            mujoco.mj_step(model, data)
            # after mj_step, data's contacts, inertia and body poses are those of the substep's start
            # state (computed before the integration), not of the new qpos
            factor = _amplification(model, data, dofs, dq_max, moved, full)
            if factor is None:
                continue
            contacts += 1
            amplification = np.maximum(amplification, factor)
            scale = float(1.0 / factor.max())
            if scale < best_scale:
                best_scale, worst_qpos = scale, start.copy()
    scale = min(1.0, float(1.0 / amplification.max()))
    return ImpactMargin(joints=selection.names, dq_max=dq_max, amplification=amplification, scale=scale,
                        velocity_margin=(1.0 - scale) * dq_max, substeps=steps * frame_skip,
                        contact_substeps=contacts, worst_qpos=worst_qpos)
