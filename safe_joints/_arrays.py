"""The arrays one wrapped env step shares between the wrapper, the controller and the compiled loops.

Plain NamedTuples of numpy arrays (numba accepts them as kernel arguments), so every kernel reads
fields by name. numpy only: the math core and the per-step kernels import this without MuJoCo.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

__all__ = ["ControlArrays", "ProjectionSetup"]


class ControlArrays(NamedTuple):
    """What the controller computes controls from, and where it writes them, for ``n`` controlled
    joints (dofs G) of a model with ``nv`` dofs and ``nu`` actuators (float64 unless said otherwise).

    Owned by :class:`~safe_joints.controller.AccelerationController`; the ``data.*`` fields are views
    of the env's ``MjData`` arrays (their addresses are fixed for the life of the ``MjData``).
    """

    accel: np.ndarray  # (nv,) commanded joint acceleration, rad/s², on the controlled dofs (0 elsewhere)
    implicit: np.ndarray  # (nv,) h (damping - d qfrc_actuator/d dq) the integrator treats implicitly
    dofs: np.ndarray  # (n,) intp, dof addresses of the controlled joints (G)
    tree: np.ndarray  # (nc,) intp, uncontrolled dofs of the controlled joints' kinematic trees (C)
    others: np.ndarray  # (no,) intp, the dofs of the other trees (O)
    qadr: np.ndarray  # (n,) intp, qpos addresses of the controlled joints
    acts: np.ndarray  # (n,) intp, actuator of each controlled joint
    actuators: Any  # safe_joints.actuators.ActuatorModel of the controlled joints (a NamedTuple of (n,) arrays)
    bounds: np.ndarray  # (2, n) lower/upper acceleration bounds of the step, rad/s²
    force: np.ndarray  # (nv,) scratch: M a
    work: np.ndarray  # (4, nv) scratch; row 3: the realised acceleration a of G and C being solved for
    mass: np.ndarray  # (nv, nv) scratch: the dense inertia M (filled when C is not empty or under constraints)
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


class ProjectionSetup(NamedTuple):
    """How :func:`safe_joints._step_kernels.project_action` computes one step's bounds."""

    packed: np.ndarray  # (5, n) rows q_min, q_max, dq_max, ddq_max, wbar_max of the bound limits
    wbar: np.ndarray  # (n,) disturbance bound, rad/s²
    limited: np.ndarray  # (n,) bool, joints with a position range
    dt: float  # control period, s
    half_h: float  # h/2 under Euler/implicitfast (bounds for p = q - h dq / 2), 0 under RK4
    method: int  # method code of safe_joints._bounds_kernel
    scale: bool  # True: map [-1, 1] affinely onto [lower, upper]; False: clip
