"""The paper's qualitative results hold in ``python -m train.reproduce_paper``."""

import numpy as np

from train import reproduce_paper as rp


def test_single_joint_naive_and_viability_violate_robust_never():
    runs = rp.single_joint(steps=300, seed=3)
    for dist in ("uniform", "worst_case"):
        assert runs["robust", dist].pos_violation_steps == 0
        assert runs["robust", dist].vel_violation_steps == 0
        assert runs["viability", dist].pos_violation_steps > 0
        assert runs["naive", dist].pos_violation_steps > 0
        # the robust joint still gets close to the limit it is driven toward (within 5 % of the range)
        assert runs["robust", dist].q.max() > rp.SINGLE.q_max[0] - 0.05 * rp.SINGLE.q_range[0]


def test_baxter_pd_naive_violates_position_and_velocity_robust_never():
    runs = rp.baxter()
    assert runs["naive"].pos_violation_steps > 0 and runs["naive"].vel_violation_steps > 0
    assert runs["viability"].pos_violation_steps > 0
    assert runs["viability"].max_pos_overshoot < runs["naive"].max_pos_overshoot
    assert runs["robust"].pos_violation_steps == 0 and runs["robust"].vel_violation_steps == 0
    assert runs["robust"].q[:, 0].max() > rp.BAXTER.q_max[0] - 0.05


def test_region_map_has_every_region_where_the_paper_puts_it():
    q, dq, code = rp.region_map(resolution=121)
    assert set(np.unique(code)) == {0, 1, 2, 3, 4, 5}
    i_rest, j_mid = np.argmin(np.abs(dq)), np.argmin(np.abs(q))
    assert code[i_rest, j_mid] == 4  # at rest mid-range only the acceleration box binds
    assert code[np.argmin(np.abs(dq - 2.3)), j_mid] == 0  # beyond dq_max
    assert code[np.argmin(np.abs(dq - 1.8)), np.argmin(np.abs(q - 0.45))] == 1  # fast near q_max: not viable


def test_main_prints_tables_and_writes_figures(tmp_path, capsys):
    assert rp.main(["--out", str(tmp_path), "--steps", "100", "--plot-steps", "20"]) == 0
    out = capsys.readouterr().out
    assert "Single joint" in out and "Baxter" in out and "robust" in out
    for name in ("single_joint_uniform.png", "single_joint_worst_case.png", "baxter.png", "fig2_regions.png"):
        assert (tmp_path / name).stat().st_size > 1000
