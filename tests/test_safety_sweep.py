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


def test_wrapper_settings_override_the_config_and_are_recorded(tmp_path):
    """``--wrapper position_margin=0.4`` reaches the wrapper (Pusher-v5 resets its wrist flex at the nominal
    limit, outside the narrowed range: the recovery runs) and is written with the cell."""
    import json

    from train.safety_sweep import main

    code = main(["--envs", "Pusher-v5", "--disturbances", "adversarial", "--policies", "adversarial", "--methods",
                 "robust", "--steps", "300", "--jobs", "1", "--wrapper", "position_margin=0.4", "--out",
                 str(tmp_path)])
    rows = json.loads((tmp_path / "safety_sweep.json").read_text())
    assert code == 0 and rows[0]["wrapper"] == {"position_margin": 0.4} and rows[0]["violating_substeps"] == 0
