"""Per-joint velocity scales for impacts (safe_joints.core.impact_scales, core.linprog), against brute force.

The LP is checked against the enumeration of every vertex of small random polytopes; the undominated rows
against the full set at random scales; the per-joint scales against every row, the uniform scale and a
grid search; and estimate_impact_margin's scales against an independent KKT impact at the vertices of
the velocity box, replayed on the estimate's own rollout.
"""

from __future__ import annotations

import itertools

import gymnasium as gym
import mujoco
import numpy as np
import pytest

from safe_joints import ImpactMargin, ParameterError, estimate_impact_margin
from safe_joints.core.impact_scales import ImpactRows, velocity_scales
from safe_joints.core.linprog import maximize
from tests.test_impacts import _contact_jacobians, _kkt_post, _metrics


def _vertex_optimum(c, A, b, upper):
    """max c.x over A x <= b, 0 <= x <= upper by enumerating every vertex (n active constraints)."""
    n = c.size
    rows = np.vstack([A, np.eye(n), -np.eye(n)])
    rhs = np.concatenate([b, upper, np.zeros(n)])
    best = -np.inf
    for active in itertools.combinations(range(rows.shape[0]), n):
        sub = rows[list(active)]
        if abs(np.linalg.det(sub)) < 1e-12:
            continue
        x = np.linalg.solve(sub, rhs[list(active)])
        if (rows @ x <= rhs + 1e-9).all():
            best = max(best, float(c @ x))
    return best


def test_the_lp_reaches_the_best_vertex():
    rng = np.random.default_rng(0)
    for _ in range(300):
        n, m = int(rng.integers(1, 4)), int(rng.integers(1, 6))
        c = rng.uniform(-1.0, 2.0, n)
        A = rng.uniform(-1.0, 3.0, (m, n))
        b = rng.uniform(0.0, 2.0, m)
        b[rng.random(m) < 0.2] = 0.0  # degenerate vertices at the origin
        upper = rng.uniform(0.0, 2.0, n)
        x = maximize(c, A, b, upper)
        assert (A @ x <= b + 1e-9).all() and (x >= 0).all() and (x <= upper).all()
        assert c @ x == pytest.approx(_vertex_optimum(c, A, b, upper), abs=1e-9)


@pytest.mark.parametrize("args, match", [
    (([1.0], [[1.0]], [-1.0], [1.0]), r"maximize must get b >= 0 and upper >= 0 \(x = 0 feasible\)\. Got: min b -1"),
    (([1.0], [[1.0, 2.0]], [1.0], [1.0]), r"maximize must get c \(n,\), A \(m, n\), b \(m,\) and upper \(n,\)\. "
                                          r"Got: c \(1,\), A \(1, 2\), b \(1,\), upper \(1,\)"),
    (([np.nan], [[1.0]], [1.0], [1.0]), r"maximize must get finite c, A, b and upper\. Got: a NaN or infinite entry"),
])
def test_the_lp_refuses_bad_problems(args, match):
    with pytest.raises(ParameterError, match=match):
        maximize(*args)


def test_undominated_rows_bound_as_much_as_all_rows():
    rng = np.random.default_rng(1)
    n = 4
    kept = ImpactRows(n)
    every = []
    for _ in range(40):
        cases = rng.uniform(0.0, 1.5, (int(rng.integers(1, 9)), n, n))
        cases[rng.random(cases.shape) < 0.3] = 0.0
        kept.add(cases)
        every.append(cases)
    every = np.concatenate(every)
    for i in range(n):
        assert kept.rows(i).shape[0] < every.shape[0]
        for s in rng.uniform(0.0, 1.0, (200, n)):
            assert (kept.rows(i) @ s).max() == pytest.approx((every[:, i, :] @ s).max(), rel=1e-12)
    rows, joint = kept.all_rows()
    assert rows.shape[0] == joint.shape[0] == sum(kept.rows(i).shape[0] for i in range(n))
    # many cases at once are compared in chunks: the same rows as one case at a time
    many = rng.uniform(0.0, 1.0, (700, n, n))
    chunked, single = ImpactRows(n), ImpactRows(n)
    chunked.add(many)
    for case in many:
        single.add(case[None])
    for i in range(n):
        assert sorted(map(tuple, chunked.rows(i))) == sorted(map(tuple, single.rows(i)))


def test_impact_rows_refuse_a_wrong_shape():
    with pytest.raises(ParameterError, match=r"cases must be finite, of shape \(c, 3, 3\)\. Got: shape \(2, 3\)"):
        ImpactRows(3).add(np.zeros((2, 3)))


def test_per_joint_scales_hold_every_row_and_beat_the_uniform_scale():
    rng = np.random.default_rng(2)
    grid = np.linspace(0.0, 1.0, 41)
    for _ in range(60):
        rows = rng.uniform(0.0, 1.5, (int(rng.integers(1, 12)), 2))
        rows[rng.random(rows.shape) < 0.3] = 0.0
        uniform, scales = velocity_scales(rows)
        assert uniform == pytest.approx(min(1.0, 1.0 / rows.sum(1).max()))
        assert (rows @ scales <= 1.0 + 1e-9).all()
        assert (scales >= uniform - 1e-12).all() and (scales <= 1.0).all()
        # the best sum on a grid of [uniform, 1]^2 that holds every row is no better
        best = max((a + b for a in grid for b in grid if a >= uniform and b >= uniform
                    and (rows @ np.array([a, b]) <= 1.0 + 1e-12).all()), default=2 * uniform)
        assert scales.sum() >= best - 1e-9
    assert velocity_scales(np.zeros((0, 3)))[1].tolist() == [1.0, 1.0, 1.0]


def test_velocity_scales_refuse_negative_rows():
    with pytest.raises(ParameterError,
                       match=r"rows must be a finite non-negative \(k, n\) array\. Got: shape \(1, 2\)"):
        velocity_scales(np.array([[1.0, -1.0]]))


def test_estimated_scales_keep_every_impact_of_the_rollout_within_dq_max():
    """Replay the estimate's Pusher-v5 rollout (the documented procedure: reset with the seed, uniform controls
    held for frame_skip substeps) and, at each state with a contact, impact every vertex of the velocity box
    |dq_j| <= s_j dq_max_j, for every subset of the contacts, by an independent KKT solve: no joint leaves
    with more than dq_max."""
    env = gym.make("Pusher-v5")
    steps, seed, dq_max = 700, 0, np.ones(7)
    result = estimate_impact_margin(env, dq_max, steps=steps, seed=seed)
    assert result.scales is not None and (result.scales >= result.scale - 1e-12).all()
    np.testing.assert_allclose(result.velocity_margin, 1.0 - result.scales)
    twice = ImpactMargin.merged([result, result])  # the rows of both, pruned together: the same rows and scales
    assert twice.rows.shape == result.rows.shape and twice.substeps == 2 * result.substeps
    np.testing.assert_allclose(twice.scales, result.scales, rtol=1e-12)
    model, data, dofs = env.unwrapped.model, env.unwrapped.data, np.arange(7)
    arm = np.isin(model.body_treeid, model.dof_treeid[dofs])  # the bodies a contact must touch to count
    rng = np.random.default_rng(seed)
    low, high = model.actuator_ctrlrange[:, 0], model.actuator_ctrlrange[:, 1]
    env.reset(seed=seed)
    checked, worst = 0, 0.0
    vertices = np.array(list(itertools.product((-1.0, 1.0), repeat=7))) * result.scales
    for k in range(steps):
        if k and k % 100 == 0:
            env.reset()
        data.ctrl[:] = rng.uniform(low, high)
        for _ in range(env.unwrapped.frame_skip):
            mujoco.mj_step(model, data)
            mujoco.mj_fwdPosition(model, data)
            jacobians = [j for j, c in zip(_contact_jacobians(model, data), data.contact)
                         if c.efc_address >= 0 and (arm[model.geom_bodyid[c.geom1]] or arm[model.geom_bodyid[c.geom2]])]
            if not jacobians:
                continue
            checked += 1
            for w in _metrics(model, data):
                for size in range(1, len(jacobians) + 1):  # any subset of the contacts may take the impulse
                    for subset in itertools.combinations(jacobians, size):
                        rows = np.array([j[0] for j in subset])  # Pusher's contacts are frictionless
                        # the KKT impact is linear in dq: its map on the arm's dofs, from unit velocities
                        unit = np.zeros((model.nv, dofs.size))
                        unit[dofs, np.arange(dofs.size)] = 1.0
                        post = np.column_stack([_kkt_post(w, rows, unit[:, j]) for j in range(dofs.size)])[dofs]
                        worst = max(worst, float(np.abs(vertices @ post.T).max()))
    assert checked == result.contact_substeps > 5
    assert worst <= 1.0 + 1e-6
