"""A short version of the env × disturbance × policy safety sweep (``python -m train.safety_sweep``)."""

import pytest

from train.safety_sweep import BOUNDED, format_table, run_cell

ENVS = ("SafeJoints/SingleJoint-v0", "SafeJoints/ArmReach-v0")


@pytest.mark.parametrize("env_id", ENVS)
@pytest.mark.parametrize("disturbance", BOUNDED)
def test_robust_never_violates_under_bounded_disturbances(env_id, disturbance):
    for policy in ("random", "adversarial"):
        row = run_cell(env_id, disturbance, policy, "robust", 150, 0.33, seed=1)
        assert row["violating_substeps"] == 0, format_table([row])
        assert row["steps"] == 150


@pytest.mark.parametrize("env_id", ENVS)
def test_viability_violates_under_the_worst_case_disturbance(env_id):
    row = run_cell(env_id, "worst_case", "adversarial", "viability", 150, 0.33, seed=1)
    assert row["violating_substeps"] > 0, format_table([row])
    assert row["max_position_overshoot"] > 0 or row["max_velocity_overshoot"] > 0


@pytest.mark.slow
@pytest.mark.parametrize("env_id", ENVS)
@pytest.mark.parametrize("disturbance", BOUNDED)
def test_robust_sweep_long(env_id, disturbance):
    for policy in ("random", "adversarial"):
        assert run_cell(env_id, disturbance, policy, "robust", 20_000, 0.33, seed=2)["violating_substeps"] == 0
