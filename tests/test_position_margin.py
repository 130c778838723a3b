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
