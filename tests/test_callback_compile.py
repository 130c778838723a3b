"""Models compile with a user's Python ``mjcb_control`` installed (MuJoCo calls it while compiling).

Run in a fresh process, so that the callback is already installed when safe_joints first loads its
MuJoCo side (its struct probes compile models too): every SafeJoints env builds, Gymnasium's own
Pusher-v5 builds inside ``control_callback_suspended()``, the wrapper steps them on the compiled-stage
path without a SlowPathWarning, and the user's callback keeps being called at every substep.
"""

from __future__ import annotations

import subprocess
import sys
import textwrap

from helpers import REPO

_SCRIPT = textwrap.dedent("""
    import warnings
    import gymnasium as gym
    import mujoco
    import numpy as np

    calls = [0]

    def user_callback(model, data):
        calls[0] += 1

    mujoco.set_mjcb_control(user_callback)
    warnings.simplefilter("error")  # a SlowPathWarning (probe failed under the callback) fails the run
    import envs  # noqa: F401
    import safe_joints

    for env_id in ["SafeJoints/SingleJoint-v0", "SafeJoints/ArmReach-v0", "SafeJoints/PandaReach-v0"]:
        env = safe_joints.SafeJointsWrapper(gym.make(env_id))
        env.reset(seed=0)
        before = calls[0]
        for _ in range(3):
            *_, info = env.step(env.action_space.sample())
            assert info["violations"] == 0
        assert calls[0] > before, env_id  # the user's callback still runs at every substep
        env.close()
    try:
        gym.make("Pusher-v5")
    except ValueError as exc:
        assert "Python exception raised" in str(exc)
        print("pusher unprotected: fails")
    with safe_joints.control_callback_suspended():
        pusher = gym.make("Pusher-v5")
    assert mujoco.get_mjcb_control() is user_callback
    env = safe_joints.SafeJointsWrapper(pusher, dq_max=1.0)
    env.reset(seed=0)
    before = calls[0]
    *_, info = env.step(np.zeros(env.action_space.shape, np.float32))
    assert calls[0] - before == 5 and info["violations"] == 0  # Pusher-v5: 5 substeps, one call each
    print("ok")
""")


def test_envs_and_the_wrapper_build_under_a_python_control_callback():
    done = subprocess.run([sys.executable, "-c", _SCRIPT], cwd=REPO, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stdout + done.stderr
    assert done.stdout.splitlines()[-2:] == ["pusher unprotected: fails", "ok"]


def test_suspension_restores_the_callback_and_leaves_c_callbacks_alone():
    import ctypes

    import mujoco

    from safe_joints import control_callback_suspended

    def python_callback(model, data):
        pass

    mujoco.set_mjcb_control(python_callback)
    try:
        with control_callback_suspended():
            assert mujoco.get_mjcb_control() is None
            with control_callback_suspended():  # nested: still none, and restored once
                assert mujoco.get_mjcb_control() is None
            mujoco.MjModel.from_xml_string("<mujoco><worldbody><geom size='0.1'/></worldbody></mujoco>")
        assert mujoco.get_mjcb_control() is python_callback
        c_callback = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_void_p)(lambda m, d: None)
        mujoco.set_mjcb_control(c_callback)
        with control_callback_suspended():
            assert mujoco.get_mjcb_control() is not None
    finally:
        mujoco.set_mjcb_control(None)
