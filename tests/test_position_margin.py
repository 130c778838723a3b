"""ImpactMargin.position_margin: the braking room a joint needs after the largest impact, against a brute-force
braking simulation, and its refusals."""

from __future__ import annotations

import numpy as np
import pytest


def _braking_distance(v: float, brake: float, dt: float) -> float:
    """Distance covered braking from ``v`` at ``brake`` in steps of ``dt`` (position first, then velocity)."""
    distance = 0.0
    while v > 0:
        distance += v * dt
        v -= brake * dt
    return distance


def test_the_position_margin_is_the_extra_braking_distance_after_the_largest_impact():
    from safe_joints import ImpactMargin

    rng = np.random.default_rng(7)
    for _ in range(200):
        n = 3
        amplification = rng.uniform(1.0, 3.0, n)
        amplification[0] = 1.0  # a joint no contact amplifies
        scale = 1.0 / amplification.max()
        dq_max = rng.uniform(0.5, 2.0, n)
        im = ImpactMargin(joints=("a", "b", "c"), dq_max=dq_max, amplification=amplification, scale=scale,
                          velocity_margin=(1 - scale) * dq_max, substeps=1, contact_substeps=1, worst_qpos=None)
        ddq_max = rng.uniform(1.0, 20.0, n)
        wbar = rng.uniform(0.0, 0.9) * ddq_max
        dt = float(rng.uniform(0.002, 0.05))
        margin = im.position_margin(ddq_max, wbar, dt)
        assert margin[0] == 0.0 and np.all(margin >= 0)
        for j in range(n):
            v0, v = scale * dq_max[j], min(amplification[j] * scale, 1.0) * dq_max[j]
            brake = ddq_max[j] - wbar[j]
            extra = _braking_distance(v, brake, dt) - _braking_distance(v0, brake, dt)
            assert abs(margin[j] - extra) <= 2 * brake * dt**2 + 1e-12, (j, margin[j], extra)


def test_the_position_margin_refuses_wbar_at_ddq_max():
    from safe_joints import ImpactMargin, ParameterError

    im = ImpactMargin(joints=("a",), dq_max=np.ones(1), amplification=np.full(1, 2.0), scale=0.5,
                      velocity_margin=np.full(1, 0.5), substeps=1, contact_substeps=1, worst_qpos=None)
    with pytest.raises(ParameterError, match=r"wbar must be below ddq_max to leave braking room. Got: wbar 2 >= "
                                             r"ddq_max 2 at joint 'a'"):
        im.position_margin(2.0, 2.0, 0.01)
    with pytest.raises(ParameterError, match=r"dt must be a positive number of seconds. Got: -1"):
        im.position_margin(2.0, 1.0, -1.0)


def test_the_position_margin_refuses_bad_limits_and_periods():
    from safe_joints import ImpactMargin, ParameterError

    im = ImpactMargin(joints=("a",), dq_max=np.ones(1), amplification=np.full(1, 2.0), scale=0.5,
                      velocity_margin=np.full(1, 0.5), substeps=1, contact_substeps=1, worst_qpos=None)
    with pytest.raises(ParameterError, match=r"ddq_max must be positive and finite, rad/s². Got: \[nan\]"):
        im.position_margin(np.nan, 0.0, 0.01)
    with pytest.raises(ParameterError, match=r"wbar must be non-negative and finite, rad/s². Got: \[-5.\]"):
        im.position_margin(2.0, -5.0, 0.01)
    with pytest.raises(ParameterError, match=r"dt must be a positive number of seconds. Got: True"):
        im.position_margin(2.0, 1.0, True)
    assert im.position_margin(2.0, 1.0, np.float32(0.05))[0] > 0  # numpy scalars are numbers


def test_a_throw_from_rest_by_the_other_joints_is_not_covered():
    """The documented gap: with one frictionless contact coupling two joints (identity metric, J = [1, 0.655]),
    joint 0's row of I - P sums to 0.758 < 1, so F_0 = 1 and its margin is 0, yet at rest it is thrown at
    0.458 s dq_max by joint 1's momentum alone."""
    from safe_joints import ImpactMargin

    jac = np.array([[1.0, 0.655]])
    post = np.eye(2) - jac.T @ np.linalg.pinv(jac @ jac.T) @ jac
    row = np.abs(post[0])
    assert row.sum() < 1.0 and row[1] > 0.45
    im = ImpactMargin(joints=("a", "b"), dq_max=np.ones(2), amplification=np.maximum(np.abs(post).sum(1), 1.0),
                      scale=1.0 / max(np.abs(post).sum(1).max(), 1.0), velocity_margin=np.zeros(2), substeps=1,
                      contact_substeps=1, worst_qpos=None)
    margin = im.position_margin(2.0, 0.0, 0.01)
    thrown = row[1] * im.scale  # joint 0 at rest, joint 1 at s dq_max
    assert margin[0] == 0.0 < thrown  # what the heuristic leaves to the wrapper's h dq_max / 2 narrowing


def test_the_room_over_the_rows_is_the_largest_extra_braking_distance_at_any_entry_velocity():
    """braking_room against the brute-force braking simulation on a grid of entry velocities v0 in [0, s dq_max]
    for every row (the joint leaving at a v0 + D): never below the grid's largest extra distance (to the
    simulation's discretisation), and reached by it; a row that slows the joint (a < 1) while the others'
    momentum pushes it (a throw from rest) needs room where the single-scale heuristic gives none."""
    from safe_joints.core.impact_scales import braking_room

    rng = np.random.default_rng(3)
    for _ in range(40):
        n = 3
        rows = rng.uniform(0.0, 0.8, (6, n))
        joint = rng.integers(0, n, 6)
        rows[np.arange(6), joint] = rng.uniform(0.3, 1.05, 6)  # the joint's own term: slowed or not
        scales = rng.uniform(0.2, 0.6, n)
        dq_max = rng.uniform(0.5, 2.0, n)
        brake = rng.uniform(1.0, 10.0, n)
        dt = float(rng.uniform(0.002, 0.05))
        room = braking_room(rows, joint, scales, dq_max, brake, dt)
        for i in range(n):
            best = 0.0
            for r in rows[joint == i]:
                push = (r @ scales - r[i] * scales[i]) * dq_max[i]
                for v0 in np.linspace(0.0, scales[i] * dq_max[i], 41):
                    best = max(best, _braking_distance(r[i] * v0 + push, brake[i], dt)
                               - _braking_distance(v0, brake[i], dt))
            assert room[i] >= best - 2 * brake[i] * dt**2 - 1e-12, (i, room[i], best)
            assert room[i] <= best + 2 * brake[i] * dt**2 + 0.02 * room[i] + 1e-12, (i, room[i], best)


def test_a_throw_from_rest_is_covered_with_the_rows():
    """The documented gap of the heuristic (below): with the row itself, joint 0 thrown from rest at 0.458 s
    dq_max by joint 1's momentum gets the room that throw needs."""
    from safe_joints.core.impact_scales import braking_room

    jac = np.array([[1.0, 0.655]])
    post = np.eye(2) - jac.T @ np.linalg.pinv(jac @ jac.T) @ jac
    rows, joint = np.abs(post), np.array([0, 1])
    scales = np.full(2, 1.0 / max(np.abs(post).sum(1).max(), 1.0))
    room = braking_room(rows, joint, scales, np.ones(2), np.full(2, 2.0), 0.01)
    thrown = rows[0, 1] * scales[1]  # joint 0 at rest, joint 1 at s dq_max
    assert room[0] >= thrown**2 / 4.0 + thrown * 0.01 / 2 - 1e-12 > 0.0
