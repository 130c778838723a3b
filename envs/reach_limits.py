"""The limits of a joint-space reaching env: its ranges, ``dq_max`` given, ``ddq_max`` from what its
actuators can always deliver (:mod:`envs.torque_check`), the range cut to where its servos hold.

Functions of a :class:`~envs.joint_target_env.JointTargetEnv` while it is built (they read its
``_torque_limits``, ``_q_range``, ``_limited``, ``_qpos_ids``/``_dof_ids`` and ``joint_names``).
"""

from __future__ import annotations

from typing import Any

import mujoco
import numpy as np

from safe_joints import (
    JointLimits,
    ParameterError,
    UnsupportedEnvError,
    held_range,
    implicit_diagonal,
    select_joints,
    suggest_limits,
)

from .torque_check import DriftError, TorqueCheck, check_ddq_max, sample_torque_demand

__all__ = ["env_joint_limits", "env_torque_check", "required_torque_bound"]


def env_joint_limits(env: Any, dq_max: Any, ddq_max: Any) -> JointLimits | None:
    """The :class:`~safe_joints.JointLimits` of a :class:`~envs.joint_target_env.JointTargetEnv` ``env``
    under construction (None without ``dq_max``): its joint ranges (a continuous joint's ``(-inf, inf)``),
    ``dq_max`` (rad/s), and ``ddq_max`` (rad/s²) as given or from :func:`env_torque_check`, capped so that
    the velocity limit admits the largest robust disturbance; the range then narrowed to where a servo's
    clipped target still gives every torque these limits may ask for (sets ``env.held_range``)."""
    # a continuous joint's limits have no position range (JointLimits' -inf, +inf)
    q_min = np.where(env._limited, env._q_range[:, 0], -np.inf)
    q_max = np.where(env._limited, env._q_range[:, 1], np.inf)
    if dq_max is None:
        if ddq_max is not None:
            raise ParameterError(f"dq_max must be given with ddq_max. Got: dq_max None, ddq_max {ddq_max!r}")
        return None
    if ddq_max is None:
        JointLimits(q_min, q_max, dq_max, 1.0)  # validates dq_max first
        unlimited = np.flatnonzero(env._torque_limits == np.inf)
        if unlimited.size:  # the torque check needs them (with ddq_max given, nothing does)
            raise ParameterError(
                f"the actuator of joint {env.joint_names[int(unlimited[0])]!r} must have a torque limit: it has "
                "none in the model (actuator forcerange or joint actuatorfrcrange); pass torque_limits=[...] (N m "
                f"per joint, e.g. the datasheet's) or ddq_max. Got: torque_limits {env._given_torque_limits!r}")
        # What the torques deliver, capped so that the velocity limit admits the largest robust
        # disturbance (max_wbar's alpha_3 >= 1/3 needs dq_max >= dt (ddq_max + ddq_max / 3)).
        velocity_cap = 0.75 * np.asarray(dq_max, dtype=np.float64) / env.dt
        try:
            check = env.torque_check(dq_max)
        except DriftError as exc:  # say which dq_max the actuators can hold
            raise ParameterError(suggest_limits(env, dq_max).refusal()) from exc
        ddq_max = np.minimum(check.ddq_max, velocity_cap)
    limits = JointLimits(q_min, q_max, dq_max, ddq_max)
    # a servo's target is clipped to its ctrlrange: near the end of it the servo cannot push further,
    # so the guarded range is where it still gives every torque these limits may ask for
    try:
        held = held_range(env.model, select_joints(env.model, env.joint_names), limits.dq_max, limits.ddq_max)
    except UnsupportedEnvError:  # joints the wrapper cannot control (it says why when built): no cut
        return limits
    env.held_range = held
    return limits.replace(q_min=np.where(env._limited, held.q_low, q_min),
                          q_max=np.where(env._limited, held.q_high, q_max))


def env_torque_check(env: Any, dq_max: Any, ddq_max: Any = None, *, samples: int = 2000, reserve: float = 0.05,
                     seed: int = 0, refine_starts: int = 8, refine_steps: int = 300) -> TorqueCheck:
    """Which accelerations the actuators can always deliver at ``|dq| <= dq_max`` (rad/s, ``(n,)``).

    :func:`envs.torque_check.check_ddq_max` of ``ddq_max`` (rad/s², ``(n,)``; default
    ``torque_limit / max M_jj``, each joint alone) keeping ``reserve`` of each torque limit free,
    in two passes of :func:`envs.torque_check.sample_torque_demand`: ``samples`` random states
    give a first reduced ``ddq_max``; the worst states of every joint at that acceleration box
    (what decides the final factor) are then refined by local search and added.
    """
    n = len(env._dof_ids)
    dq_max = np.broadcast_to(np.asarray(dq_max, dtype=np.float64), (n,))
    args = (env.model, env._qpos_ids, env._dof_ids, env._q_range, dq_max)
    demand = sample_torque_demand(*args, samples=samples, seed=seed)
    if ddq_max is None:
        if not np.all(np.isfinite(env._torque_limits)):
            raise ParameterError("ddq_max must be given for actuators without a torque limit. Got: torque limits "
                                 f"{env._torque_limits} N m")
        ddq_max = env._torque_limits / demand.abs_matrix[:, np.arange(n), np.arange(n)].max(axis=0)
    ddq_max = np.broadcast_to(np.asarray(ddq_max, dtype=np.float64), (n,))
    first = check_ddq_max(demand, ddq_max, env._torque_limits, reserve=reserve)
    demand = sample_torque_demand(*args, samples=samples, seed=seed,
                                  refine_ddq_max=first.ddq_max, refine_starts=refine_starts,
                                  refine_steps=refine_steps)
    return check_ddq_max(demand, ddq_max, env._torque_limits, reserve=reserve)


def required_torque_bound(env: Any) -> np.ndarray:
    """Upper bound of the torque ``env`` needs, at its current state, for any ``|a| <= ddq_max``, N m, ``(n,)``.

    ``|(M + diag(c)) a + bias - passive| + frictionloss`` is maximised over the box of ``a`` by
    ``|M + diag(c)| @ ddq_max + |bias - passive| + frictionloss``, with ``c`` what the
    integrator treats implicitly (:func:`safe_joints.engine.actuators.implicit_diagonal`: ``h D`` under
    Euler, plus ``h kv`` of the servos under implicitfast, nothing under RK4). Call after
    ``mj_forward``.
    """
    if env.joint_limits is None:
        raise ParameterError("required_torque_bound needs joint_limits (pass dq_max). Got: joint_limits None")
    m, d = env.model, env.data
    M = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, M)
    idx = env._dof_ids
    A = M[np.ix_(idx, idx)] + np.diag(implicit_diagonal(m)[idx])
    drift = np.abs((d.qfrc_bias - d.qfrc_passive)[idx]) + m.dof_frictionloss[idx]
    return np.abs(A) @ env.joint_limits.ddq_max + drift
