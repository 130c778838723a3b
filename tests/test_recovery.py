"""Recovery from states outside the robust kernel: inside the velocity limit, robustly, and back in.

A joint can start between its nominal limit and the narrowed one the bounds enforce (a reset at a
limit, after an impact, after domain randomisation). Checked here by closed-loop rollouts that share
nothing with the kernel but the commands it returns: each step is integrated exactly (constant
command plus a disturbance held over the step, so velocity is linear and position a parabola in t),
under five disturbance policies with ``|w| <= wbar``, for ~10^5 random joints and states per side.
What must hold (docs/theory.md "Recovery"):

* ``|dq| <= dq_max`` at every instant;
* the far limit is never passed;
* past the threatened limit the position never exceeds ``q0 + max(dq0, 0)^2 / (2 A)``,
  ``A = ddq_max - wbar`` (the braking distance of the outward velocity);
* the joint is back inside the narrowed range within a bounded number of steps and stays there.
"""

from __future__ import annotations

import numpy as np
import pytest

from safe_joints import JointLimits, acc_bounds, max_wbar

RTOL = 1e-9
POLICIES = ("push_out", "push_in", "oppose_motion", "alternate", "uniform")


def _problem(rng: np.random.Generator, size: int, dt: float) -> tuple[JointLimits, np.ndarray, np.ndarray, np.ndarray]:
    """Random joints (limits admissible for ``dt``), their ``wbar`` and start states past ``q_max``."""
    ddq = rng.uniform(0.1, 20.0, size)
    dq_max = dt * ddq * rng.uniform(1.5, 30.0, size)  # dq_max >= dt ddq_max (with room for wbar)
    q_range = dt * dt * ddq * rng.uniform(2.0, 2000.0, size)
    q_min = rng.uniform(-1.0, 0.0, size)
    limits = JointLimits(q_min=q_min, q_max=q_min + q_range, dq_max=dq_max, ddq_max=ddq)
    wbar = max_wbar(limits, dt) * rng.choice([0.0, 0.3, 0.7, 1.0], size)
    # between the narrowed limit and a nominal one up to half a range (or 2 dq_max^2/ddq_max) beyond it
    beyond = rng.uniform(0.0, 1.0, size) ** 2 * np.minimum(0.5 * q_range, 2.0 * dq_max**2 / ddq)
    q0 = limits.q_max + beyond
    dq0 = rng.uniform(-1.0, 1.0, size) * dq_max
    # the far side must be recoverable: moving toward q_min no faster than its kernel allows
    a = ddq - wbar
    dq0 = np.maximum(dq0, -np.sqrt(2.0 * a * (q0 - limits.q_min)))
    return limits, wbar, q0, dq0


def _disturbance(policy: str, k: int, dq: np.ndarray, wbar: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    if policy == "push_out":
        return wbar.copy()
    if policy == "push_in":
        return -wbar
    if policy == "oppose_motion":
        return -wbar * np.sign(dq)
    if policy == "alternate":
        return wbar * (1.0 if k % 2 else -1.0)
    return rng.uniform(-1.0, 1.0, wbar.shape) * wbar


def _rollout(limits: JointLimits, wbar: np.ndarray, q0: np.ndarray, dq0: np.ndarray, dt: float, policy: str,
             steps: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
    q, dq = q0.copy(), dq0.copy()
    size = q.shape[0]
    vel_excess = np.zeros(size)
    below_far = np.zeros(size)
    peak = q.copy()
    entered = np.full(size, -1)
    left_after = np.zeros(size, bool)
    for k in range(steps):
        lo, _ = acc_bounds(q, dq, limits, dt, wbar)  # in recovery lower == upper; elsewhere the lower bound
        w = _disturbance(policy, k, dq, wbar, rng)
        g = lo + w
        dq1 = dq + dt * g
        # position over the step: q + t dq + t^2 g / 2, extremes at the ends or the vertex t = -dq / g
        with np.errstate(divide="ignore", invalid="ignore"):
            tv = np.where(g != 0.0, np.clip(-dq / g, 0.0, dt), 0.0)
        qv = q + tv * dq + 0.5 * tv * tv * g
        q1 = q + dt * dq + 0.5 * dt * dt * g
        hi, low = np.maximum(np.maximum(q, q1), qv), np.minimum(np.minimum(q, q1), qv)
        vel_excess = np.maximum(vel_excess, np.abs(dq1) - limits.dq_max * (1 + RTOL))
        below_far = np.maximum(below_far, limits.q_min - low - RTOL * limits.q_range)
        peak = np.maximum(peak, hi)
        inside = (q1 <= limits.q_max + RTOL * limits.q_range) & (q1 >= limits.q_min - RTOL * limits.q_range)
        left_after |= (entered >= 0) & ~inside
        entered = np.where((entered < 0) & inside, k + 1, entered)
        q, dq = q1, dq1
    return {"vel_excess": vel_excess, "below_far": below_far, "peak": peak, "entered": entered,
            "left_after": left_after}


@pytest.mark.parametrize("dt", [0.002, 0.01, 0.05])
@pytest.mark.parametrize("policy", POLICIES)
def test_recovery_from_beyond_the_narrowed_limit_stays_inside_the_velocity_limit(dt, policy):
    rng = np.random.default_rng(int(dt * 1e4) + POLICIES.index(policy))
    size = 20_000  # x 5 policies = 10^5 states per dt
    limits, wbar, q0, dq0 = _problem(rng, size, dt)
    a = limits.ddq_max - wbar
    # bounded time: brake the outward velocity, reach the inward speed, travel the peak's excess back
    peak_bound = q0 + np.maximum(dq0, 0.0) ** 2 / (2.0 * a)
    speed_in = limits.dq_max - 2.0 * dt * wbar
    steps_bound = np.ceil((2.0 * limits.dq_max / a + (peak_bound - limits.q_max) / speed_in) / dt) + 3
    steps = int(min(steps_bound.max(), 4000))
    keep = steps_bound <= steps
    out = _rollout(limits, wbar, q0, dq0, dt, policy, steps, rng)
    assert np.max(out["vel_excess"]) <= 0.0, "velocity beyond dq_max"
    assert np.max(out["below_far"]) <= 0.0, "passed the far limit"
    slack = RTOL * limits.q_range + 1e-12
    assert np.all(out["peak"] <= peak_bound + slack), "farther out than the outward velocity's braking distance"
    entered = out["entered"]
    assert np.all(entered[keep] >= 0) and np.all(entered[keep] <= steps_bound[keep]), "not back inside in time"
    assert not out["left_after"].any(), "left the narrowed range after entering it"


def test_a_reset_at_rest_far_beyond_the_narrowed_limit_moves_in_at_most_at_dq_max():
    """The reported case: a margin larger than dq_max^2 / (2 ddq_max); full acceleration all the way
    in would pass dq_max (here 0.5 rad/s at 1 rad/s^2 over 0.4 rad: sqrt(0.8) = 0.89 rad/s)."""
    limits = JointLimits(q_min=[-1.0], q_max=[0.0], dq_max=[0.5], ddq_max=[1.0])
    dt = 0.05
    wbar = max_wbar(limits, dt)
    out = _rollout(limits, wbar, np.array([0.4]), np.array([0.0]), dt, "push_in", 200, np.random.default_rng(0))
    assert out["vel_excess"][0] <= 0.0 and out["entered"][0] > 0 and not out["left_after"][0]
    lo, hi = acc_bounds([0.2], [-0.5], limits, dt, wbar)  # already at -dq_max: no further inward push
    assert lo[0] == hi[0] >= wbar[0] - 1e-12


def test_full_braking_is_unchanged_where_the_other_side_does_not_bind():
    limits = JointLimits(q_min=[-2.0], q_max=[2.0], dq_max=[5.0], ddq_max=[10.0])
    for q, dq, want in [(2.04, 1.0, -10.0), (2.04, 0.0, -10.0), (2.04, -1.0, -10.0), (0.0, 5.05, -10.0),
                        (-2.04, 0.0, 10.0), (-2.04, 1.0, 10.0), (0.0, -5.05, 10.0)]:
        lo, hi = acc_bounds([q], [dq], limits, 0.1, 3.0)
        assert lo[0] == hi[0] == want, (q, dq)


@pytest.mark.parametrize("position_margin", [0.1, 0.25, 0.4])
def test_pusher_reset_at_its_limit_recovers_without_a_violating_substep(position_margin):
    """Pusher-v5 resets with the wrist flex at its upper limit (0 rad), between the nominal and the
    narrowed range; with zero actions the recovery used to pass dq_max (40 violating substeps, 0.846
    rad/s at position_margin 0.1). Counted by the independent substep recorder and by the wrapper."""
    import gymnasium as gym
    from wrapped_envs import SubstepRecorder, actuated_joint_names

    from safe_joints import SafeJointsWrapper

    env = gym.make("Pusher-v5")
    wrapped = SafeJointsWrapper(env, dq_max=0.5, position_margin=position_margin, velocity_margin=0.33)
    rec = SubstepRecorder(env, actuated_joint_names(env.unwrapped.model), 0.5)
    wrapped.reset(seed=0)
    rec.clear()
    reported = 0
    recovering = []
    for _ in range(100):
        *_, info = wrapped.step(np.zeros(wrapped.action_space.shape, np.float32))
        reported += info["violations"]
        recovering.append(info["recovering"])
    assert recovering[0] and not recovering[-1]  # it did recover, and is out of recovery
    assert rec.violations() == 0 and reported == 0
    assert np.abs(np.array(rec.dq)).max() <= 0.5 - 0.33 + 1e-9  # inside the narrowed velocity limit too
    wrapped.close()
