"""The arrays one wrapped env step shares between the wrapper, the controller and the compiled loops.

Plain NamedTuples of numpy arrays (numba accepts them as kernel arguments), so every kernel reads
fields by name. numpy only: the math core and the per-step kernels import this without MuJoCo.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

__all__ = ["AccelForce", "ControlArrays", "CountLimits", "ForwardSnapshot", "ProjectionSetup", "StateLog",
           "VelocityTerms"]


class VelocityTerms(NamedTuple):
    """The part of the integrator's implicit term that is not the constant diagonal ``implicit`` of
    :class:`ControlArrays`, evaluated at every substep (:mod:`safe_joints.engine.implicit`): MuJoCo's
    ``implicit`` and ``implicitfast`` realise ``(M - h qDeriv) a = f``, and ``-h qDeriv`` is
    ``diag(implicit)`` plus this ``deriv`` (Coriolis terms under ``implicit``; actuators of any
    transmission, tendon damping and fluid forces on the controlled trees).
    """

    deriv: np.ndarray  # (nv, nv) -h qDeriv - diag(implicit) on the rows of G and C; (0, 0): the term is diagonal
    qderiv: np.ndarray  # (nD,) data.qDeriv (MuJoCo's sparse dof-dof layout, rows D_rowadr/D_rownnz/D_colind)
    rowadr: np.ndarray  # (nv,) intp, model.D_rowadr
    rownnz: np.ndarray  # (nv,) intp, model.D_rownnz
    colind: np.ndarray  # (nD,) intp, model.D_colind
    frc_low: np.ndarray  # (n,) the controlled joints' actuatorfrcrange as MuJoCo clamps it (-inf if not limited)
    frc_high: np.ndarray  # (n,)
    h: float  # timestep, s
    bias: int  # 1: qDeriv includes -d qfrc_bias / d qvel (integrator implicit), 0: not (implicitfast)


class ControlArrays(NamedTuple):
    """What the controller computes controls from, and where it writes them, for ``n`` controlled
    joints (dofs G) of a model with ``nv`` dofs and ``nu`` actuators (float64 unless said otherwise).

    Owned by :class:`~safe_joints.engine.controller.AccelerationController`; the ``data.*`` fields are views
    of the env's ``MjData`` arrays (their addresses are fixed for the life of the ``MjData``).
    """

    accel: np.ndarray  # (nv,) commanded joint acceleration, rad/s², on the controlled dofs (0 elsewhere)
    implicit: np.ndarray  # (nv,) h (damping - d qfrc_actuator/d dq) the integrator treats implicitly
    dofs: np.ndarray  # (n,) intp, dof addresses of the controlled joints (G)
    tree: np.ndarray  # (nc,) intp, uncontrolled dofs of the controlled joints' kinematic trees (C)
    others: np.ndarray  # (no,) intp, the dofs of the other trees (O)
    qadr: np.ndarray  # (n,) intp, qpos addresses of the controlled joints
    acts: np.ndarray  # (n,) intp, actuator of each controlled joint
    actuators: Any  # safe_joints.engine.actuators.ActuatorModel of the controlled joints (a NamedTuple of (n,) arrays)
    bounds: np.ndarray  # (2, n) lower/upper acceleration bounds of the step, rad/s²
    force: np.ndarray  # (nv,) scratch: M a
    work: np.ndarray  # (4, nv) scratch; row 3: the realised acceleration a of G and C being solved for
    mass: np.ndarray  # (nv, nv) scratch: the dense inertia M (filled when C is not empty or under constraints)
    block_dofs: np.ndarray  # (n + nc,) intp, G then C: the rows and columns of the trees' block of M
    block: np.ndarray  # (n + nc, n + nc) scratch: that block of M + diag(implicit) + deriv, or its elimination
    block_rhs: np.ndarray  # (n + nc,) scratch: a right-hand side solved with it
    ctrl_sum: np.ndarray  # (n,) sum of the controls applied over the step's substeps
    qpos: np.ndarray  # (nq,) data.qpos
    qvel: np.ndarray  # (nv,) data.qvel
    qacc: np.ndarray  # (nv,) data.qacc
    bias: np.ndarray  # (nv,) data.qfrc_bias
    passive: np.ndarray  # (nv,) data.qfrc_passive
    qfrc_actuator: np.ndarray  # (nv,) data.qfrc_actuator
    qfrc_gravcomp: np.ndarray  # (nv,) data.qfrc_gravcomp
    qfrc_constraint: np.ndarray  # (nv,) data.qfrc_constraint
    qfrc_applied: np.ndarray  # (nv,) data.qfrc_applied
    ctrl: np.ndarray  # (nu,) data.ctrl
    velocity: Any  # VelocityTerms: the implicit term beyond ``implicit`` (deriv (0, 0) where there is none)


class ProjectionSetup(NamedTuple):
    """How :func:`safe_joints.core.step_kernels.project_action` computes one step's bounds."""

    packed: np.ndarray  # (5, n) rows q_min, q_max, dq_max, ddq_max, wbar_max of the bound limits
    wbar: np.ndarray  # (n,) disturbance bound, rad/s²
    limited: np.ndarray  # (n,) bool, joints with a position range
    dt: float  # control period, s
    half_h: float  # h/2 under Euler/implicitfast (bounds for p = q - h dq / 2), 0 under RK4
    method: int  # method code of safe_joints.core.joint_kernel
    scale: bool  # True: map [-1, 1] affinely onto [lower, upper]; False: clip


class CountLimits(NamedTuple):
    """The limits :func:`safe_joints.core.step_kernels.count_violations` counts logged states against (``n``
    joints): the robot's nominal limits, not the narrowed ones the bounds use."""

    q_min: np.ndarray  # (n,) rad (m for slide joints)
    q_max: np.ndarray  # (n,)
    dq_max: np.ndarray  # (n,) rad/s
    limited: np.ndarray  # (n,) bool, joints with a position range (the others are counted on velocity only)
    tol: float  # slack, rad and rad/s


class AccelForce(NamedTuple):
    """A change of the joint accelerations realised as a generalised force, for a model with ``nv`` dofs.

    At every stage the force ``f = (M(q) + diag(damping)) accel`` replaces, in ``data.qfrc_applied``,
    the one added at the previous stage (``qfrc_applied += f - added; added = f``), so the
    accelerations change by ``accel`` at every stage state, whatever else writes ``qfrc_applied``.
    """

    accel: np.ndarray  # (nv,) acceleration change, rad/s² (e.g. a disturbance w on the disturbed dofs, 0 elsewhere)
    force: np.ndarray  # (nv,) scratch: the force of the current stage, N·m
    added: np.ndarray  # (nv,) the force currently added to qfrc_applied by this term, N·m (0 at the step's start)


class StateLog(NamedTuple):
    """Where a compiled substep loop records joint states after every substep of a step."""

    qadr: np.ndarray  # (n,) intp, qpos addresses of the logged joints
    dofs: np.ndarray  # (n,) intp, their dof addresses
    q: np.ndarray  # (rows, n) positions, one row per logged substep
    dq: np.ndarray  # (rows, n) velocities
    row: np.ndarray  # (1,) int64, the next row to write; the loop advances it by one per substep


class ForwardSnapshot(NamedTuple):
    """The state at which the native-action conversion last ran MuJoCo's position and velocity stages
    (``mj_fwdPosition``, ``mj_fwdVelocity``), so that an Euler/implicitfast step's first substep can
    skip recomputing them: it does so only while ``fresh[0]`` is 1 and the state still equals these
    copies (for a model with ``nq`` positions, ``nv`` dofs, ``nmocap`` mocap bodies)."""

    fresh: np.ndarray  # (1,) int64, 1 after the conversion, 0 once a step consumed it
    qpos: np.ndarray  # (nq,) copy of data.qpos
    qvel: np.ndarray  # (nv,) copy of data.qvel
    mocap_pos: np.ndarray  # (nmocap, 3) copy of data.mocap_pos
    mocap_quat: np.ndarray  # (nmocap, 4) copy of data.mocap_quat
    data_mocap_pos: np.ndarray  # (nmocap, 3) data.mocap_pos
    data_mocap_quat: np.ndarray  # (nmocap, 4) data.mocap_quat
    usable: bool  # False when mj_step1 does more than those stages and the sensors (energy enabled)
