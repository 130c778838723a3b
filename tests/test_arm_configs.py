"""The training configs for real arms (train/configs/arms/): the UR5e asset, the configs' limits, and the
``--config`` / ``--env-kwargs`` flags of ``safe-joints compare`` that take them."""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import envs  # noqa: F401  (registers SafeJoints/JointReach-v0)
from envs.joint_target_env import asset_path
from safe_joints import SafeJointsError
from train.compare import build_parser
from train.config import load_config

ARMS = Path(__file__).resolve().parents[1] / "train" / "configs" / "arms"


def test_the_ur5e_asset_has_urs_torque_limits_and_menageries_gains():
    model = mujoco.MjModel.from_xml_path(str(asset_path("ur5e.xml")))
    assert (model.njnt, model.nu) == (6, 6)
    np.testing.assert_array_equal(model.actuator_forcerange[:, 1], [150, 150, 150, 28, 28, 28])
    np.testing.assert_array_equal(model.actuator_gainprm[:, 0], [3500] * 3 + [3000] * 3)
    np.testing.assert_array_equal(model.dof_damping, [200] * 3 + [15] * 3)
    # rendering only: no geom takes part in contacts
    assert not model.geom_contype.any() and not model.geom_conaffinity.any()
    # UR5e's reach: a2 + a3 = 0.425 + 0.392 m from shoulder to wrist along the stretched arm
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    upper, wrist = (data.xpos[model.body(name).id] for name in ("upper_arm", "wrist_1"))
    assert np.linalg.norm(wrist - upper) == pytest.approx(np.hypot(0.425 + 0.392, 0.131), abs=1e-9)


def test_ur5e_at_the_datasheet_velocity_is_refused_naming_what_it_can_hold():
    with pytest.raises(SafeJointsError, match=r"shoulder_pan can hold at most dq_max = 0\.5 rad/s .*"
                                              r"\(bound by damping\); pass dq_max <= 0\.5"):
        gym.make("SafeJoints/JointReach-v0", xml_file="ur5e.xml", dq_max=3.14)


@pytest.mark.parametrize("arm", ["ur5e", "panda"])
def test_each_arm_config_builds_its_env_at_its_limits(arm):
    cfg = load_config("SafeJoints/JointReach-v0", config_file=ARMS / f"{arm}.yaml")
    env = gym.make(cfg.env_id, **cfg.env_kwargs)
    limits = env.unwrapped.joint_limits
    np.testing.assert_allclose(limits.dq_max, cfg.env_kwargs["dq_max"])
    assert np.all(limits.ddq_max > 0) and np.all(np.isfinite(limits.ddq_max))
    env.close()


def test_compare_takes_a_config_file_and_env_kwargs():
    args = build_parser().parse_args(["--env", "SafeJoints/JointReach-v0", "--config", str(ARMS / "ur5e.yaml"),
                                      "--env-kwargs", "frame_skip=10"])
    assert args.config.endswith("ur5e.yaml") and args.env_kwargs == ["frame_skip=10"]
