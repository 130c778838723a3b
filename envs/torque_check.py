"""Which joint accelerations a robot's actuators can always deliver, by sampling its state space.

At a state ``(q, dq)`` the joint torques that give the accelerations ``a`` are (inverse dynamics,
armature included in ``M``)

    tau = A a + bias(q, dq) - passive(q, dq),   A = M(q) + diag(implicit_diagonal),

plus up to ``frictionloss`` per joint. Over the box ``|a_j| <= ddq_max_j`` the largest
``|tau_i|`` is ``sum_j |A_ij| ddq_max_j + |bias_i - passive_i| + frictionloss_i`` (every sign
combination of ``a`` is admissible), so the actuators deliver every admissible ``a`` at that state
iff this is ``<= tau_max_i`` for every joint ``i``. :func:`sample_torque_demand` evaluates the
terms at sampled states, :func:`check_ddq_max` scales ``ddq_max`` until every row fits.

``implicit_diagonal`` (:func:`safe_joints.engine.actuators.implicit_diagonal`, the wrapper's own) is what
MuJoCo's integrator adds to ``M`` when it integrates velocity-dependent forces implicitly (joint
damping under Euler, also the servos' ``kv`` under implicitfast and implicit, nothing under RK4;
implicit adds the Coriolis terms' velocity derivative ``h d qfrc_bias / d dq`` at each state,
:func:`safe_joints.engine.implicit.velocity_matrix`), so that ``A``
maps the acceleration of one physics substep to the actuator torque exactly (checked for motors
under Euler and servos under implicitfast in ``tests/test_envs.py`` and ``tests/test_panda_env.py``).
The torque limit ``tau_max`` of a servo is its ``forcerange`` (or ``actuatorfrcrange``): this holds
where its ``ctrlrange`` never binds first, which the env's ``joint_limits`` ensure by keeping the
joint inside :func:`safe_joints.held_range` (the range where the clipped target still gives the
torque asked for).

**Which states.** :func:`check_ddq_max` over the whole box ``|dq| <= dq_max`` is sufficient but
pessimistic: the safety wrapper never lets a joint run at full speed near the limit it moves
toward. It keeps every joint in the robust viability kernel of its limits (``docs/theory.md``,
``safe_joints.is_viable``), ``|dq_j| <= dq_max_j`` and ``dq_j <= sqrt(2 A_j (q_max_j - q_j))``,
``-dq_j <= sqrt(2 A_j (q_j - q_min_j))`` with ``A = ddq_max - wbar``. That set grows with ``A``,
so the *kernel of ddq_max* (``A = ddq_max``, :func:`kernel_velocity_caps`) contains it for every
disturbance bound ``wbar``, and it also contains every state inside a control step: from a state
at time ``tau`` of the step the joint could still follow ``a + wbar`` (``>= -ddq_max``) to the
step's end and brake there with ``ddq_max - wbar`` (both no harder than ``ddq_max``) and stop
inside the limits, so braking with ``ddq_max`` from ``tau`` stops inside them too. (Under Euler
and implicitfast the wrapper keeps ``(q - h dq / 2, dq)`` in the kernel of limits narrowed by
``h dq_max / 2``, a subset of this set in ``q``; ``position_margin``/``velocity_margin`` shrink it
further.) By induction from a reset inside the set, the state never leaves it if the torques
deliver every ``|a| <= ddq_max`` everywhere in it; the disturbance is not an actuator torque
(``envs`` applies it as ``qfrc_applied``) and needs none. So the torque check may be restricted to
that set, which depends on ``ddq_max`` itself: :func:`kernel_ddq_factor` finds by bisection the
largest ``t`` for which ``t ddq_max`` passes on the states of the kernel of ``t ddq_max``
(monotone: a larger ``t`` needs more torque at faster states). Caveat: a state *outside* the
kernel (a reset or ``qvel`` chosen outside it, an impact, a constraint the torque could not
cancel) is not covered: the wrapper's full-braking recovery may then need more torque than the
servos have.
"""

from __future__ import annotations

from typing import NamedTuple

import mujoco
import numpy as np

from safe_joints import ParameterError, implicit_diagonal, velocity_matrix

__all__ = ["DriftError", "KernelFactor", "TorqueCheck", "TorqueDemand", "check_ddq_max", "kernel_ddq_factor",
           "kernel_velocity_caps", "sample_torque_demand"]


def kernel_velocity_caps(q: np.ndarray, q_range: np.ndarray, dq_max: np.ndarray,
                         ddq_max: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The viability kernel's speed caps at positions ``q`` (rad, ``(..., n)``), rad/s.

    Returns ``(toward_min, toward_max)``: the kernel of ``ddq_max`` (rad/s², ``(n,)``) holds
    ``-toward_min <= dq <= toward_max`` with ``toward_max = min(dq_max, sqrt(2 ddq_max (q_max - q)))``
    and ``toward_min = min(dq_max, sqrt(2 ddq_max (q - q_min)))`` (``q_range`` ``(n, 2)``, rad).
    """
    q = np.asarray(q, dtype=np.float64)
    toward_min = np.sqrt(2.0 * ddq_max * np.maximum(q - q_range[:, 0], 0.0))
    toward_max = np.sqrt(2.0 * ddq_max * np.maximum(q_range[:, 1] - q, 0.0))
    return np.minimum(dq_max, toward_min), np.minimum(dq_max, toward_max)


class DriftError(ParameterError):
    """The drift alone (damping, gravity, Coriolis, frictionloss at the velocity limit) takes a joint's
    torque limit: no acceleration is deliverable, whatever ``ddq_max``; the velocity limit must come down."""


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

    def __init__(self, model: mujoco.MjModel, qpos_ids: np.ndarray, dof_ids: np.ndarray) -> None:
        # implicit also integrates the Coriolis terms implicitly: h d qfrc_bias / d qvel joins A, with the state
        self.coriolis = int(model.opt.integrator) == int(mujoco.mjtIntegrator.mjINT_IMPLICIT)
        self.model, self.data = model, mujoco.MjData(model)
        self.qpos_ids, self.dof_ids = qpos_ids, dof_ids
        self.full = np.zeros((model.nv, model.nv))
        self.damping = np.diag(implicit_diagonal(model)[dof_ids])

    def __call__(self, q: np.ndarray, dq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        m, d = self.model, self.data
        d.qpos[:], d.qvel[:] = m.qpos0, 0.0
        d.qpos[self.qpos_ids], d.qvel[self.dof_ids] = q, dq
        mujoco.mj_forward(m, d)
        mujoco.mj_fullM(m, d, self.full)
        ids = self.dof_ids
        drift = np.abs(d.qfrc_bias[ids] - d.qfrc_passive[ids]) + m.dof_frictionloss[ids]
        A = self.full[np.ix_(ids, ids)] + self.damping
        if self.coriolis:
            A += (velocity_matrix(m, d, bias=True) - velocity_matrix(m, d, bias=False))[np.ix_(ids, ids)]
        return np.abs(A), drift


def sample_torque_demand(model: mujoco.MjModel, qpos_ids: np.ndarray, dof_ids: np.ndarray,
                         q_range: np.ndarray, dq_max: np.ndarray, *,
                         samples: int = 20000, seed: int = 0, refine_ddq_max: np.ndarray | None = None,
                         refine_starts: int = 8, refine_steps: int = 300,
                         kernel_ddq_max: np.ndarray | None = None) -> TorqueDemand:
    """Inverse-dynamics terms of the joints ``dof_ids`` at ``samples`` random states.

    Configurations: uniform in ``q_range`` (``(n, 2)``, rad) for two samples in three, a random
    corner of the range for the third. Velocities ``dq_j = s_j cap_j`` with ``s`` a random vertex
    of ``[-1, 1]^n`` for every other sample (the centripetal and Coriolis terms are largest there),
    uniform in it otherwise, and ``cap_j`` = ``dq_max_j`` (rad/s, ``(n,)``): the box ``|dq| <=
    dq_max``; with ``kernel_ddq_max`` (rad/s², ``(n,)``), the kernel's speed cap toward the limit
    ``dq_j`` points to (:func:`kernel_velocity_caps`): the states of the viability kernel of those
    accelerations. The other dofs of the model stay at ``qpos0`` and rest.

    With ``refine_ddq_max`` (rad/s², ``(n,)``), each row's worst states are sought further: from the
    ``refine_starts`` samples with the largest required torque of row ``i`` at that acceleration
    box, a random local search of ``refine_steps`` steps (Gaussian moves of ``q``, 0.2 rad shrinking
    to 0.01 rad, kept in the range; each ``s_j`` flipped with probability ``1/n``, and in the
    kernel also moved by a Gaussian step, 0.2 shrinking to 0.01, kept in ``[-1, 1]``, so that the
    velocity stays in the kernel at the new ``q``; an improvement is kept) climbs that torque; the
    final state of every search is appended to the samples. Random samples alone miss the worst
    states of a 7-DoF arm by several percent of the torque limit.
    """
    qpos_ids, dof_ids = np.asarray(qpos_ids, dtype=np.intp), np.asarray(dof_ids, dtype=np.intp)
    q_range, dq_max = np.asarray(q_range, dtype=np.float64), np.asarray(dq_max, dtype=np.float64)
    n = len(dof_ids)
    rng = np.random.default_rng(seed)
    evaluate = _Evaluator(model, qpos_ids, dof_ids)
    kernel = None if kernel_ddq_max is None else np.asarray(kernel_ddq_max, dtype=np.float64)

    def velocity(q: np.ndarray, s: np.ndarray) -> np.ndarray:
        if kernel is None:
            return dq_max * s
        toward_min, toward_max = kernel_velocity_caps(q, q_range, dq_max, kernel)
        return s * np.where(s >= 0.0, toward_max, toward_min)

    states, mats, drifts = [], [], []
    for k in range(samples):
        corner = np.where(rng.random(n) < 0.5, q_range[:, 0], q_range[:, 1])
        q = corner if k % 3 == 2 else rng.uniform(q_range[:, 0], q_range[:, 1])
        s = rng.choice([-1.0, 1.0], n) if k % 2 else rng.uniform(-1.0, 1.0, n)
        a, b = evaluate(q, velocity(q, s))
        states.append((q, s))
        mats.append(a)
        drifts.append(b)
    demand = TorqueDemand(np.array(mats), np.array(drifts))
    if refine_ddq_max is None:
        return demand
    ddq = np.asarray(refine_ddq_max, dtype=np.float64)
    required = demand.required(ddq)
    for i in range(n):
        for k0 in np.argsort(required[:, i])[-refine_starts:]:
            q, s = states[k0]
            best = required[k0, i]
            a_best, b_best = mats[k0], drifts[k0]
            for k in range(refine_steps):
                sigma = 0.2 * 0.05 ** (k / max(1, refine_steps - 1))
                q2 = np.clip(q + rng.normal(0.0, sigma, n), q_range[:, 0], q_range[:, 1])
                s2 = np.where(rng.random(n) < 1.0 / n, -s, s)
                if kernel is not None:
                    s2 = np.clip(s2 + rng.normal(0.0, sigma, n), -1.0, 1.0)
                a, b = evaluate(q2, velocity(q2, s2))
                value = a[i] @ ddq + b[i]
                if value > best:
                    q, s, best, a_best, b_best = q2, s2, value, a, b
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
        raise DriftError(
            f"tau_max[{i}] must exceed the drift |bias - passive| + frictionloss with the reserve. Got: "
            f"{tau_max[i]} N m, drift {demand.drift[s, i]:.4g} N m at sample {s} (reserve {reserve})")
    factor = min(1.0, float(np.min(room / (demand.abs_matrix @ ddq_max))))
    reduced = factor * ddq_max
    ratio_checked = np.max(demand.required(reduced), axis=0) / tau_max
    return TorqueCheck(reduced, ratio_given, ratio_checked, factor, demand.drift.max(axis=0), len(demand.drift))


class KernelFactor(NamedTuple):
    """Result of :func:`kernel_ddq_factor`.

    Attributes:
        factor: the largest ``t`` found for which ``t ddq_max`` passes on its kernel's states.
        failing: the smallest ``t`` found that fails (``1.0`` untested when ``factor`` is 1).
        check: :func:`check_ddq_max` of ``factor ddq_max`` on the states of its kernel.
        evaluations: number of sampled-and-searched state sets (one per tested ``t``).
    """

    factor: float
    failing: float
    check: TorqueCheck
    evaluations: int


def kernel_ddq_factor(model: mujoco.MjModel, qpos_ids: np.ndarray, dof_ids: np.ndarray, q_range: np.ndarray,
                      dq_max: np.ndarray, ddq_max: np.ndarray, tau_max: np.ndarray, *,
                      reserve: float = 0.05, samples: int = 20000,
                      seed: int = 0, refine_starts: int = 8, refine_steps: int = 300,
                      tol: float = 0.01) -> KernelFactor:
    """Largest ``t`` in ``(0, 1]`` whose ``t ddq_max`` the torques deliver on the kernel of ``t ddq_max``.

    ``t`` passes when, at the states :func:`sample_torque_demand` samples and searches (seed
    ``seed`` for every ``t``, so neighbouring ``t`` see nearly the same states) with velocities in
    the viability kernel of ``t ddq_max`` and the search aimed at that acceleration box, every row's
    required torque is within ``(1 - reserve) tau_max`` (N m, ``(n,)``). Bisection on ``t``
    (``t = 1`` tested first) until the bracket is narrower than ``tol`` times its upper end.
    ``ddq_max`` rad/s², ``(n,)``; the other arguments as in :func:`sample_torque_demand`.

    Raises:
        ParameterError: ``tol`` outside ``(0, 1)``, or no ``t`` down to ``tol`` passes.
    """
    if not 0.0 < tol < 1.0:
        raise ParameterError(f"tol must be in (0, 1). Got: {tol!r}")
    ddq_max, tau_max = np.asarray(ddq_max, dtype=np.float64), np.asarray(tau_max, dtype=np.float64)
    if not 0.0 <= reserve < 1.0:
        raise ParameterError(f"reserve must be in [0, 1). Got: {reserve!r}")
    cap = (1.0 - reserve) * tau_max

    def passes(t: float) -> tuple[bool, TorqueDemand]:
        demand = sample_torque_demand(model, qpos_ids, dof_ids, q_range, dq_max,
                                      samples=samples, seed=seed, refine_ddq_max=t * ddq_max,
                                      refine_starts=refine_starts, refine_steps=refine_steps,
                                      kernel_ddq_max=t * ddq_max)
        return bool(np.all(demand.required(t * ddq_max) <= cap)), demand

    low, high, evaluations, best = 0.0, 1.0, 1, None
    ok, demand = passes(1.0)
    if ok:
        return KernelFactor(1.0, 1.0, check_ddq_max(demand, ddq_max, tau_max, reserve=reserve), evaluations)
    while high - low > tol * high and high > tol:  # the second: nothing passed down to t = tol
        mid = 0.5 * (low + high)
        ok, demand = passes(mid)
        evaluations += 1
        if ok:
            low, best = mid, demand
        else:
            high = mid
    if best is None:
        raise ParameterError(f"ddq_max must be deliverable on its kernel for some factor above {high:.3g}. "
                             f"Got: ddq_max {ddq_max} rad/s², tau_max {tau_max} N m (reserve {reserve})")
    return KernelFactor(low, high, check_ddq_max(best, low * ddq_max, tau_max, reserve=reserve), evaluations)
