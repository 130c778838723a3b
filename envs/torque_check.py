"""Which joint accelerations a robot's actuators can always deliver, by sampling its state space.

At a state ``(q, dq)`` the joint torques that give the accelerations ``a`` are (inverse dynamics,
armature included in ``M``)

    tau = A a + bias(q, dq) - passive(q, dq),   A = M(q) + diag(implicit_damping),

plus up to ``frictionloss`` per joint. Over the box ``|a_j| <= ddq_max_j`` the largest
``|tau_i|`` is ``sum_j |A_ij| ddq_max_j + |bias_i - passive_i| + frictionloss_i`` (every sign
combination of ``a`` is admissible), so the actuators deliver every admissible ``a`` at that state
iff this is ``<= tau_max_i`` for every joint ``i``. :func:`sample_torque_demand` evaluates the
terms at sampled states, :func:`check_ddq_max` scales ``ddq_max`` until every row fits.

``implicit_damping`` (:func:`implicit_damping`) is what MuJoCo's integrator adds to ``M`` when it
integrates velocity-dependent forces implicitly, so that ``A`` maps the acceleration of one physics
substep to the actuator torque exactly (checked for motors under Euler and servos under
implicitfast in ``tests/test_envs.py`` and ``tests/test_panda_env.py``).
"""

from __future__ import annotations

from typing import NamedTuple

import mujoco
import numpy as np

from safe_joints.errors import ParameterError

__all__ = ["TorqueCheck", "TorqueDemand", "check_ddq_max", "implicit_damping", "sample_torque_demand"]


def implicit_damping(model: mujoco.MjModel, dof_ids: np.ndarray, actuator_ids: np.ndarray | None = None) -> np.ndarray:
    """``h`` times the velocity derivative MuJoCo integrates implicitly at each dof, kg m², ``(n,)``.

    RK4: nothing. Euler: the joint damping ``h D``. implicit / implicitfast: also the actuators'
    ``-d force / d dq``, for a position servo ``kv gear²`` (``actuator_ids[k]`` drives
    ``dof_ids[k]``). MuJoCo drops a servo's term while its force is clamped to ``forcerange``, so
    with it the matrix is exact for unclamped servos and an upper bound for clamped ones.
    """
    integrator = int(model.opt.integrator)
    dof_ids = np.asarray(dof_ids, dtype=np.intp)
    if integrator == int(mujoco.mjtIntegrator.mjINT_RK4):
        return np.zeros(len(dof_ids))
    damping = np.array(model.dof_damping[dof_ids], dtype=np.float64)
    implicit = (int(mujoco.mjtIntegrator.mjINT_IMPLICIT), int(mujoco.mjtIntegrator.mjINT_IMPLICITFAST))
    if integrator in implicit and actuator_ids is not None:
        acts = np.asarray(actuator_ids, dtype=np.intp)
        affine = model.actuator_biastype[acts] == int(mujoco.mjtBias.mjBIAS_AFFINE)
        # biasprm[2] = -kv for MJCF <position>/<velocity>; the force's dq-derivative in joint space
        damping += np.where(affine, -model.actuator_biasprm[acts, 2], 0.0) * model.actuator_gear[acts, 0] ** 2
    return model.opt.timestep * damping


class TorqueDemand(NamedTuple):
    """Inverse-dynamics terms at ``S`` sampled states of ``n`` joints.

    Attributes:
        abs_matrix: ``|A|`` at every sample, kg m², ``(S, n, n)`` (rows: torques, columns: accelerations).
        drift: ``|bias - passive| + frictionloss`` at every sample, N m, ``(S, n)``.
    """

    abs_matrix: np.ndarray
    drift: np.ndarray

    def required(self, ddq_max: np.ndarray) -> np.ndarray:
        """Largest torque needed for any ``|a| <= ddq_max`` at every sample, N m, ``(S, n)``."""
        return self.abs_matrix @ np.asarray(ddq_max, dtype=np.float64) + self.drift


class TorqueCheck(NamedTuple):
    """Result of :func:`check_ddq_max`, all ``(n,)``.

    Attributes:
        ddq_max: the deliverable accelerations, rad/s² (the given ones where they fit).
        ratio_given: worst required torque / ``tau_max`` over the samples with the given ``ddq_max``.
        ratio_checked: the same with the returned ``ddq_max`` (``<= 1 - reserve``).
        factor: returned / given ``ddq_max`` (a float in ``(0, 1]``).
        drift_max: largest ``|bias - passive| + frictionloss`` over the samples, N m.
        states: number of sampled states.
    """

    ddq_max: np.ndarray
    ratio_given: np.ndarray
    ratio_checked: np.ndarray
    factor: float
    drift_max: np.ndarray
    states: int


class _Evaluator:
    """``|A|`` and ``drift`` of the joints ``dof_ids`` at one state (other dofs at ``qpos0``, rest)."""

    def __init__(self, model: mujoco.MjModel, qpos_ids: np.ndarray, dof_ids: np.ndarray,
                 actuator_ids: np.ndarray | None) -> None:
        self.model, self.data = model, mujoco.MjData(model)
        self.qpos_ids, self.dof_ids = qpos_ids, dof_ids
        self.full = np.zeros((model.nv, model.nv))
        self.damping = np.diag(implicit_damping(model, dof_ids, actuator_ids))

    def __call__(self, q: np.ndarray, dq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        m, d = self.model, self.data
        d.qpos[:], d.qvel[:] = m.qpos0, 0.0
        d.qpos[self.qpos_ids], d.qvel[self.dof_ids] = q, dq
        mujoco.mj_forward(m, d)
        mujoco.mj_fullM(m, d, self.full)
        ids = self.dof_ids
        drift = np.abs(d.qfrc_bias[ids] - d.qfrc_passive[ids]) + m.dof_frictionloss[ids]
        return np.abs(self.full[np.ix_(ids, ids)] + self.damping), drift


def sample_torque_demand(model: mujoco.MjModel, qpos_ids: np.ndarray, dof_ids: np.ndarray,
                         q_range: np.ndarray, dq_max: np.ndarray, *, actuator_ids: np.ndarray | None = None,
                         samples: int = 20000, seed: int = 0, refine_ddq_max: np.ndarray | None = None,
                         refine_starts: int = 8, refine_steps: int = 300) -> TorqueDemand:
    """Inverse-dynamics terms of the joints ``dof_ids`` at ``samples`` random states.

    Configurations: uniform in ``q_range`` (``(n, 2)``, rad) for two samples in three, a random
    corner of the range for the third; velocities: a random vertex of ``|dq| <= dq_max`` (rad/s,
    ``(n,)``) for every other sample (the centripetal and Coriolis terms are largest there),
    uniform in the box otherwise. The other dofs of the model stay at ``qpos0`` and rest.
    ``actuator_ids`` (the actuator of each joint) adds the servos' implicit damping to ``A``.

    With ``refine_ddq_max`` (rad/s², ``(n,)``), each row's worst states are sought further: from the
    ``refine_starts`` samples with the largest required torque of row ``i`` at that acceleration
    box, a random local search of ``refine_steps`` steps (Gaussian moves of ``q``, 0.2 rad shrinking
    to 0.01 rad, kept in the range; each velocity sign flipped with probability ``1/n``; an
    improvement is kept) climbs that torque; the final state of every search is appended to the
    samples. Random samples alone miss the worst states of a 7-DoF arm by several percent of the
    torque limit.
    """
    qpos_ids, dof_ids = np.asarray(qpos_ids, dtype=np.intp), np.asarray(dof_ids, dtype=np.intp)
    q_range, dq_max = np.asarray(q_range, dtype=np.float64), np.asarray(dq_max, dtype=np.float64)
    n = len(dof_ids)
    rng = np.random.default_rng(seed)
    evaluate = _Evaluator(model, qpos_ids, dof_ids, actuator_ids)
    states, mats, drifts = [], [], []
    for s in range(samples):
        corner = np.where(rng.random(n) < 0.5, q_range[:, 0], q_range[:, 1])
        q = corner if s % 3 == 2 else rng.uniform(q_range[:, 0], q_range[:, 1])
        dq = dq_max * (rng.choice([-1.0, 1.0], n) if s % 2 else rng.uniform(-1.0, 1.0, n))
        a, b = evaluate(q, dq)
        states.append((q, dq))
        mats.append(a)
        drifts.append(b)
    demand = TorqueDemand(np.array(mats), np.array(drifts))
    if refine_ddq_max is None:
        return demand
    ddq = np.asarray(refine_ddq_max, dtype=np.float64)
    required = demand.required(ddq)
    for i in range(n):
        for s in np.argsort(required[:, i])[-refine_starts:]:
            q, dq = states[s]
            best = required[s, i]
            a_best, b_best = mats[s], drifts[s]
            for k in range(refine_steps):
                sigma = 0.2 * 0.05 ** (k / max(1, refine_steps - 1))
                q2 = np.clip(q + rng.normal(0.0, sigma, n), q_range[:, 0], q_range[:, 1])
                dq2 = np.where(rng.random(n) < 1.0 / n, -dq, dq)
                a, b = evaluate(q2, dq2)
                value = a[i] @ ddq + b[i]
                if value > best:
                    q, dq, best, a_best, b_best = q2, dq2, value, a, b
            mats.append(a_best)
            drifts.append(b_best)
    return TorqueDemand(np.array(mats), np.array(drifts))


def check_ddq_max(demand: TorqueDemand, ddq_max: np.ndarray, tau_max: np.ndarray, *,
                  reserve: float = 0.1) -> TorqueCheck:
    """Scale ``ddq_max`` down where the torques ``tau_max`` (N m, ``(n,)``) cannot always deliver it.

    Returns ``ddq_max`` unchanged when every row's worst required torque is within
    ``(1 - reserve) tau_max``, else ``t ddq_max`` with the largest uniform factor ``t`` for which
    every row fits at every sample: ``t = min_{s,i} ((1 - reserve) tau_max_i - drift_si) /
    (|A_si| ddq_max)``. A uniform factor, not a per-joint one, because every joint's acceleration
    loads every row through ``M``'s off-diagonal terms (for an arm they are a sizeable share of the
    worst rows), so lowering only the offending row's own joint cannot make that row fit.
    ``reserve`` in ``[0, 1)`` keeps a share of each torque limit for the states between the samples
    and for model error.

    Raises:
        ParameterError: ``reserve`` outside ``[0, 1)``, or a row's drift alone exceeds
            ``(1 - reserve) tau_max`` at some sample (no acceleration is deliverable there).
    """
    ddq_max = np.array(ddq_max, dtype=np.float64)
    tau_max = np.asarray(tau_max, dtype=np.float64)
    if not 0.0 <= reserve < 1.0:
        raise ParameterError(f"reserve must be in [0, 1). Got: {reserve!r}")
    cap = (1.0 - reserve) * tau_max
    ratio_given = np.max(demand.required(ddq_max), axis=0) / tau_max
    room = cap - demand.drift
    if np.any(room <= 0.0):
        s, i = np.unravel_index(int(np.argmin(room / tau_max)), room.shape)
        raise ParameterError(
            f"tau_max[{i}] must exceed the drift |bias - passive| + frictionloss with the reserve. Got: "
            f"{tau_max[i]} N m, drift {demand.drift[s, i]:.4g} N m at sample {s} (reserve {reserve})")
    factor = min(1.0, float(np.min(room / (demand.abs_matrix @ ddq_max))))
    reduced = factor * ddq_max
    ratio_checked = np.max(demand.required(reduced), axis=0) / tau_max
    return TorqueCheck(reduced, ratio_given, ratio_checked, factor, demand.drift.max(axis=0), len(demand.drift))
