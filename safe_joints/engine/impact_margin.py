"""Velocity margins for contact impacts: :func:`estimate_impact_margin`.

An impact (a finger hitting a table) stops the relative motion at the contact within one substep,
with constraint forces far beyond the motors and outside any ``|w| <= wbar``: no control of that
substep can cancel it, so the robust bounds cannot absorb it, and the velocity it leaves a light
joint with can exceed the joint's limit (see ``docs/results.md``, the callback recorder on
Pusher-v5). What the wrapper can do is move slowly enough that no impact can push a joint past
its limit: a ``velocity_margin``.

The model (``docs/theory.md``, "How large a velocity margin an impact needs"): a perfectly
inelastic impact at a set ``S`` of contacts with Jacobian ``J_S`` (rows in the contacts' frames)
maps the velocity ``dq`` to the closest velocity, in a metric ``W``, with ``J_S dq+ = 0``:

    dq+ = (I - P) dq,   P = W^-1 J_S^T (J_S W^-1 J_S^T)^+ J_S,

with the normal rows only (frictionless) or all three rows of each contact (sticking). Contacts
only push, so the set that takes the impulse may be any subset of the touching ones: every
non-empty subset is tried (up to :data:`EXACT_CONTACTS` contacts). MuJoCo solves contact forces
with the inertia ``M`` and then applies the integrator's implicit damping, ``Mt = M +
diag(implicit)``: both ``W = M`` and ``W = Mt`` are tried (the exact update mixes them; they differ
by the small ``h D / M``). If every controlled joint ``j`` enters the impact with ``|dq_j| <= s
dq_max_j`` (the other dofs at rest), then ``|dq+_i| <= s sum_j |(I - P)_ij| dq_max_j = s F_i
dq_max_i``; the largest over the cases is the *amplification* ``F_i`` (at least 1). ``dq`` is the
velocity the substep would end with without the impact, which the robust bounds keep within ``s
dq_max`` under any ``|w| <= wbar`` when ``s dq_max`` is the limit they enforce, so ``s = 1 / max_i
F_i``, i.e. ``velocity_margin = (1 - s) dq_max``, keeps every joint within ``dq_max`` after such an
impact.

``F`` depends on the configuration and the contact points, which only a simulation of the robot's
contacts gives: :func:`estimate_impact_margin` takes the largest ``F_i`` over the contact states a
random-control rollout of the env visits. It is a sampled bound, not a proof. Outside it: contact
states never visited; moving objects and the uncontrolled dofs of the arm's trees (taken at
rest); contacts of other bodies with each other (an object pinned to the table by the arm is
treated as free); elastic contacts (``solref`` damping ratio below 1); MuJoCo's friction cone
(its projection is not a mix of the frictionless and sticking cases: both are a heuristic for it);
the rotational rows of ``condim`` 4 and 6 contacts; a second impact before the bounds have
braked the joints back inside ``s dq_max``; and a saturated impact substep's controls, which are
the wrapper's search's, not the commanded ones.
"""

from __future__ import annotations

import itertools
import math
import numbers
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

import gymnasium as gym
import mujoco
import numpy as np
import numpy.typing as npt

from ..core.checks import as_count, as_per_joint
from ..core.errors import ParameterError
from ..core.impact_scales import ImpactRows, braking_room, velocity_scales
from .actuators import implicit_diagonal
from .selection import select_joints

__all__ = ["ImpactMargin", "impact_amplification", "estimate_impact_margin"]

_RCOND = 1e-9  # pseudo-inverse cut-off: contacts whose rows are (almost) dependent, e.g. two on one edge
EXACT_CONTACTS = 8  # up to this many contacts at once, every subset of them is tried (255 at most)


@dataclass(frozen=True, eq=False)
class ImpactMargin:
    """What :func:`estimate_impact_margin` found, per controlled joint (arrays ``(n,)``).

    Attributes:
        joints: names of the controlled joints.
        dq_max: the nominal velocity limits, rad/s.
        amplification: the largest ``F_i`` over the sampled contact states (1: no contact met).
        scale: ``s``, the one fraction of ``dq_max`` all joints may move at (``1 / max_i F_i``).
        velocity_margin: ``(1 - scales) dq_max``, rad/s: the ``SafeJointsWrapper(velocity_margin=...)``.
        substeps, contact_substeps: substeps simulated, and those with a contact on the controlled
            joints' kinematic trees.
        worst_qpos: ``(nq,)`` ``data.qpos`` of the contact state with the smallest ``s`` (None: no
            contact met).
        scales: per joint, the fraction of ``dq_max`` it may move at (:func:`safe_joints.core.impact_scales.
            velocity_scales`: ``scale`` raised where no sampled impact binds; None: ``scale`` for every joint).
        post_impact: per joint, the largest ``|dq+_i| / dq_max_i`` over the sampled impacts with every joint at
            ``scales`` (at most 1; None: ``min(F s, 1)``).
        rows, row_joint: the sampled impacts' undominated rows ``(k, n)`` and the joint each bounds ``(k,)``
            (:class:`safe_joints.core.impact_scales.ImpactRows`), from which :meth:`merged` recomputes the
            scales of several rollouts; None when built by hand.
    """

    joints: tuple[str, ...]
    dq_max: np.ndarray
    amplification: np.ndarray
    scale: float
    velocity_margin: np.ndarray
    substeps: int
    contact_substeps: int
    worst_qpos: np.ndarray | None
    scales: np.ndarray | None = None
    post_impact: np.ndarray | None = None
    rows: np.ndarray | None = None
    row_joint: np.ndarray | None = None

    @classmethod
    def merged(cls, results: Sequence[ImpactMargin]) -> ImpactMargin:
        """One margin over several estimates of the same joints and ``dq_max`` (e.g. seeds): the largest
        amplification, the scales of all their rows together, their substeps summed, the worst state of the
        smallest scale."""
        first = results[0] if len(results) else None
        if first is None or any(r.joints != first.joints or not np.array_equal(r.dq_max, first.dq_max)
                                or r.rows is None or r.row_joint is None for r in results):
            raise ParameterError("results must be estimate_impact_margin results of the same joints and dq_max. "
                                 f"Got: {len(results)} results")
        n = first.dq_max.size
        kept = ImpactRows(n)
        for r in results:  # (each joint's rows of all the results, pruned together)
            for i in range(n):
                kept.add_rows(i, r.rows[r.row_joint == i])
        rows, row_joint = kept.all_rows()
        worst = min(results, key=lambda r: r.scale)
        return _margin(first.joints, first.dq_max, np.max([r.amplification for r in results], axis=0), rows,
                       row_joint, sum(r.substeps for r in results), sum(r.contact_substeps for r in results),
                       worst.worst_qpos)

    def position_margin(self, ddq_max: npt.ArrayLike, wbar: npt.ArrayLike, dt: float) -> np.ndarray:
        """Braking room (rad, ``(n,)``) for the ``SafeJointsWrapper(position_margin=...)`` after the impacts
        found. With the sampled rows (an estimate): :func:`safe_joints.core.impact_scales.braking_room`, the
        largest extra room over the rows and every entry velocity, a joint thrown from rest included. Without
        them (built by hand) the heuristic: for a joint that was moving toward its limit at the velocity the
        bounds allow, ``v0 = scales dq_max`` (the room to brake from ``v0`` the bounds keep themselves), and
        leaves the impact at up to ``v = post_impact dq_max`` (``min(F s, 1) dq_max`` with one scale), braking with
        ``b = ddq_max - wbar`` (rad/s²) in control periods of ``dt`` (s, the env's ``dt``, not MuJoCo's
        timestep): ``(v² - v0²) / (2 b) + (v - v0) dt / 2``
        (docs/theory.md, "How large a position margin an impact needs").

        The heuristic is not a bound: ``F`` sums what the other joints' momentum adds, and a joint at rest
        on its narrowed limit (or moving away) can be thrown toward it by that part alone, which needs
        up to ``v² / (2 b) + v dt / 2`` of room; 0 where ``F = 1`` does not mean no room is needed.
        ``ParameterError`` for a non-finite or non-positive ``ddq_max``, a negative ``wbar``, ``wbar >=
        ddq_max`` or a ``dt`` that is not a positive number."""
        n = len(self.joints)
        ddq_max = as_per_joint("ddq_max", ddq_max, n)
        wbar = as_per_joint("wbar", wbar, n)
        if not (np.isfinite(ddq_max).all() and (ddq_max > 0).all()):
            raise ParameterError(f"ddq_max must be positive and finite, rad/s². Got: {ddq_max}")
        if not (np.isfinite(wbar).all() and (wbar >= 0).all()):
            raise ParameterError(f"wbar must be non-negative and finite, rad/s². Got: {wbar}")
        if isinstance(dt, (bool, np.bool_)) or not isinstance(dt, numbers.Real) or not (math.isfinite(dt) and dt > 0):
            raise ParameterError(f"dt must be a positive number of seconds. Got: {dt!r}")
        brake = ddq_max - wbar
        if np.any(brake <= 0):
            j = int(np.argmin(brake))
            raise ParameterError(f"wbar must be below ddq_max to leave braking room. Got: wbar {wbar[j]:.4g} >= "
                                 f"ddq_max {ddq_max[j]:.4g} at joint {self.joints[j]!r}")
        if self.rows is not None and self.row_joint is not None and self.scales is not None:
            return braking_room(self.rows, self.row_joint, self.scales, self.dq_max, brake, float(dt))
        per_joint = self.scales is not None and self.post_impact is not None  # (one without the other: one scale)
        scales = self.scales if per_joint else np.full(n, self.scale)
        post = self.post_impact if per_joint else np.minimum(self.amplification * self.scale, 1.0)
        v0 = scales * self.dq_max
        v = np.maximum(np.minimum(post, 1.0) * self.dq_max, v0)
        return np.maximum((v**2 - v0**2) / (2.0 * brake) + (v - v0) * float(dt) / 2.0, 0.0)


class _ModelParts(NamedTuple):
    """What :func:`_amplification` needs of the model, the same at every state (built once per call)."""

    moved: np.ndarray  # (nbody,) bool: the bodies of the kinematic trees that contain one of the dofs
    implicit: np.ndarray  # (nv,) the integrator's implicit diagonal (actuators.implicit_diagonal)
    mass: np.ndarray  # (nv, nv) scratch for the dense inertia


def _model_parts(model: mujoco.MjModel, dofs: np.ndarray) -> _ModelParts:
    return _ModelParts(np.isin(model.body_treeid, model.dof_treeid[dofs]), implicit_diagonal(model),
                       np.zeros((model.nv, model.nv)))


def _contact_rows(model: mujoco.MjModel, data: mujoco.MjData, moved: np.ndarray) -> list[np.ndarray]:
    """The Jacobian rows ``(r, nv)`` of the relative velocity, in the contact's frame (row 0: the
    normal, then the tangents, ``r = 1`` for a frictionless ``condim`` 1 contact, else 3), of each
    active contact that touches a body in ``moved``."""
    jac1, jac2 = np.zeros((3, model.nv)), np.zeros((3, model.nv))
    rows = []
    for i in range(data.ncon):
        con = data.contact[i]
        b1, b2 = model.geom_bodyid[con.geom1], model.geom_bodyid[con.geom2]
        # efc_address < 0: within the margin but excluded (gap) or disabled, no constraint force
        if con.efc_address < 0 or not (moved[b1] or moved[b2]):
            continue
        mujoco.mj_jac(model, data, jac1, None, con.pos, b1)
        mujoco.mj_jac(model, data, jac2, None, con.pos, b2)
        # condim 4 and 6 also resist relative rotation when they stick: those rows are left out
        rows.append((con.frame.reshape(3, 3) @ (jac2 - jac1))[: 3 if con.dim >= 3 else 1])
    return rows


def _subsets(k: int) -> list[tuple[int, ...]]:
    """The non-empty subsets of ``k`` contacts (every one up to :data:`EXACT_CONTACTS`; beyond, the
    single contacts, the pairs and all of them)."""
    if k <= EXACT_CONTACTS:
        return [c for size in range(1, k + 1) for c in itertools.combinations(range(k), size)]
    return [*itertools.combinations(range(k), 1), *itertools.combinations(range(k), 2), tuple(range(k))]


def _as_dq_max(dq_max: Any, n: int) -> np.ndarray:
    arr = as_per_joint("dq_max", dq_max, n, what="a positive number")
    if not (np.isfinite(arr).all() and (arr > 0).all()):
        raise ParameterError(f"dq_max must be positive and finite, rad/s. Got: {dq_max!r}")
    return arr


def _cases(model: mujoco.MjModel, data: mujoco.MjData, dofs: np.ndarray, dq_max: np.ndarray,
           parts: _ModelParts) -> np.ndarray | None:
    """Per impact case at ``data``'s contacts on the bodies ``parts.moved`` (a contact subset, frictionless or
    sticking, a metric), ``(c, n, n)``: ``|(I - P)_ij| dq_max_j / dq_max_i`` of the controlled dofs (the rows
    of :mod:`safe_joints.core.impact_scales`); None without such a contact."""
    rows = _contact_rows(model, data, parts.moved)
    if not rows:
        return None
    full, implicit = parts.mass, parts.implicit
    mujoco.mj_fullM(model, data, full)
    # MuJoCo solves the contact forces with M and applies the implicit damping after: both metrics
    metrics = [np.linalg.inv(full)] + ([np.linalg.inv(full + np.diag(implicit))] if implicit.any() else [])
    sticking = any(r.shape[0] > 1 for r in rows)
    eye = np.eye(model.nv)
    ratio = dq_max[None, :] / dq_max[:, None]
    cases = [np.eye(dofs.size)]  # (no impulse at all: the velocities unchanged)
    for subset in _subsets(len(rows)):
        # a contact pushes only: any subset of the contacts may be the one that takes the impulse
        jacobians = [np.array([rows[c][0] for c in subset])]
        if sticking:
            jacobians.append(np.vstack([rows[c] for c in subset]))
        for jac in jacobians:
            for w_inv in metrics:
                gram = jac @ w_inv @ jac.T
                post = eye - w_inv @ jac.T @ np.linalg.pinv(gram, rcond=_RCOND) @ jac
                cases.append(np.abs(post[np.ix_(dofs, dofs)]) * ratio)
    return np.array(cases)


def _amplification(cases: np.ndarray) -> np.ndarray:
    """``F`` ``(n,)`` of :func:`impact_amplification` from :func:`_cases`: each joint's largest row sum."""
    return cases.sum(axis=2).max(axis=0)


def _margin(joints: tuple[str, ...], dq_max: np.ndarray, amplification: np.ndarray, rows: np.ndarray,
            row_joint: np.ndarray, substeps: int, contact_substeps: int, worst_qpos: np.ndarray | None) -> ImpactMargin:
    """The :class:`ImpactMargin` of sampled impacts' ``rows`` (the uniform scale from ``amplification``)."""
    scale = min(1.0, float(1.0 / amplification.max()))
    _, scales = velocity_scales(rows)  # (each at least the rows' uniform scale, which is `scale`: the same sums)
    post = np.zeros(dq_max.size)
    np.maximum.at(post, row_joint, rows @ scales)
    post = np.minimum(np.maximum(post, scales), 1.0)
    return ImpactMargin(joints=joints, dq_max=dq_max, amplification=amplification, scale=scale,
                        velocity_margin=(1.0 - scales) * dq_max, substeps=substeps, contact_substeps=contact_substeps,
                        worst_qpos=worst_qpos, scales=scales, post_impact=post, rows=rows, row_joint=row_joint)


def impact_amplification(model: mujoco.MjModel, data: mujoco.MjData, dofs: npt.ArrayLike,
                         dq_max: npt.ArrayLike) -> np.ndarray:
    """``F`` ``(n,)`` at ``data``'s active contacts (after ``mj_forward`` or ``mj_fwdPosition``; after
    ``mj_step`` they are those of the substep's start, or of its last RK4 stage): the largest ratio
    ``|dq+_i| / (s dq_max_i)`` an inelastic impact there can give the controlled dof ``dofs[i]``
    (integer dof addresses) from velocities ``|dq_j| <= s dq_max_j`` (rad/s) of the controlled
    dofs, the others at rest, over the contact subsets, frictionless and sticking, and both metrics
    of the module docstring; at least 1. All ones without a contact on the dofs' kinematic trees."""
    try:
        as_array = np.asarray(dofs)
    except (TypeError, ValueError):
        as_array = np.array([None])
    if (as_array.dtype.kind not in "iu" or as_array.size == 0 or as_array.min() < 0
            or as_array.max() >= model.nv):
        raise ParameterError(f"dofs must be integer dof addresses in [0, {model.nv}). Got: {dofs!r}")
    dofs = as_array.astype(np.intp).reshape(-1)
    dq_max = _as_dq_max(dq_max, dofs.size)
    cases = _cases(model, data, dofs, dq_max, _model_parts(model, dofs))
    return np.ones(dofs.size) if cases is None else _amplification(cases)


def estimate_impact_margin(env: gym.Env, dq_max: npt.ArrayLike, *, joints: Sequence[str] | None = None,
                           steps: int = 20_000,
                           episode_steps: int = 100, seed: int = 0) -> ImpactMargin:
    """The ``velocity_margin`` that keeps the controlled joints within ``dq_max`` (rad/s, scalar or
    ``(n,)``) after the inelastic impacts of ``steps`` env steps of uniformly random controls
    (``ctrlrange``, ``[-1, 1]`` for an unlimited control; held for ``frame_skip`` substeps, 1 if the
    env has none; the env reset with ``seed`` first and every ``episode_steps`` steps).

    ``env`` is a MuJoCo env, best unwrapped (``gym.make(id)``): it is reset, then stepped here with
    ``mujoco.mj_step`` on its own ``MjData``, so wrappers and their substep hooks are bypassed;
    ``joints`` as in :func:`~safe_joints.select_joints`. After every substep the position stage
    (``mj_fwdPosition``) gives the contacts of the state reached, and :func:`impact_amplification`
    is taken there. Returns an :class:`ImpactMargin`; the module docstring says what the bound covers.
    """
    steps = as_count("steps", steps)
    episode_steps = as_count("episode_steps", episode_steps)
    seed = as_count("seed", seed, minimum=0)
    base = getattr(env, "unwrapped", None)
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
    parts = _model_parts(model, dofs)
    amplification = np.ones(dofs.size)
    rows = ImpactRows(dofs.size)
    best_scale, worst_qpos, contacts = 1.0, None, 0
    env.reset(seed=seed)
    for k in range(steps):
        if k and k % episode_steps == 0:
            env.reset()
        data.ctrl[:] = rng.uniform(low, high)
        for _ in range(frame_skip):
            mujoco.mj_step(model, data)
            # mj_step leaves contacts and inertia of the substep's start (Euler) or of its last stage
            # (RK4); the position stage at the new qpos makes them this state's (the next mj_step
            # computes everything again, so the trajectory is unchanged)
            mujoco.mj_fwdPosition(model, data)
            cases = _cases(model, data, dofs, dq_max, parts)
            if cases is None:
                continue
            contacts += 1
            rows.add(cases)
            factor = _amplification(cases)
            amplification = np.maximum(amplification, factor)
            scale = 1.0 / float(factor.max())  # factor >= 1: the empty impulse is one of the cases
            if scale < best_scale:
                best_scale, worst_qpos = scale, data.qpos.copy()
    kept, row_joint = rows.all_rows()
    return _margin(selection.names, dq_max, amplification, kept, row_joint, steps * frame_skip, contacts, worst_qpos)
