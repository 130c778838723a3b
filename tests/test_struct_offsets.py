"""The struct offsets the compiled paths read from MuJoCo's structs are found, and are the right fields.

Without them every step runs the Python reference path (correct, so no guarantee test would notice):
these tests fail instead of letting the wrapper slow down silently.
"""

from __future__ import annotations

import ctypes
import warnings

import gymnasium as gym
import mujoco
import numpy as np
import pytest

from safe_joints import SafeJointsWrapper, SlowPathWarning
from safe_joints.engine import mjlib as _mjlib
from safe_joints.engine import plans as _plans
from safe_joints.engine.model_watch import _OPTION_OFFSETS, _OPTION_SCALARS, _option_offsets

_CONTACT_XML = """<mujoco><worldbody><geom type="plane" size="2 2 .1"/>
  <body pos="0 0 .2"><freejoint/><geom type="sphere" size=".1"/></body>
  <body pos=".5 0 .09"><freejoint/><geom type="box" size=".1 .1 .1"/></body></worldbody></mujoco>"""


def _read(data: mujoco.MjData, offset: int, code: str) -> int | float:
    size = np.dtype(code).itemsize
    return np.frombuffer(ctypes.string_at(data._address + offset, size), dtype=code)[0]


def test_the_mjdata_offsets_are_found_at_import():
    assert _mjlib.OFFSETS is not None, "no compiled substep loop in this process: every step would run from Python"


def test_the_mjdata_offsets_read_nefc_nisland_dof_island_and_time_of_other_models():
    nefc_off, nisland_off, island_off, time_off = _mjlib.OFFSETS
    model = mujoco.MjModel.from_xml_string(_CONTACT_XML)  # not the probe's model: two bodies
    datas = [mujoco.MjData(model) for _ in range(5)]
    for k, data in enumerate(datas):
        data.time = 0.25 + k
        data.qpos[2] = 0.5 if k == 0 else 0.1 - 0.01 * k  # the sphere in the air, then sinking into the floor
        mujoco.mj_forward(model, data)
        assert _read(data, nefc_off, "<i4") == data.nefc
        assert _read(data, nisland_off, "<i4") == data.nisland
        assert _read(data, island_off, "<u8") == data.dof_island.ctypes.data
        assert _read(data, time_off, "<f8") == data.time
    assert len({d.nefc for d in datas}) > 1 and {d.nisland for d in datas} == {1, 2}  # the reads are not constants


def test_the_mjdata_probe_gives_the_same_offsets_every_time():
    assert {_mjlib._find_offsets() for _ in range(30)} == {_mjlib.OFFSETS}


def test_the_mjoption_offsets_are_found_stable_and_read_the_scalars():
    assert _OPTION_OFFSETS is not None
    assert {_option_offsets() for _ in range(10)} == {_OPTION_OFFSETS}
    model = mujoco.MjModel.from_xml_string("<mujoco/>")
    for k, ((offset, size), (name, _, _)) in enumerate(zip(_OPTION_OFFSETS, _OPTION_SCALARS)):
        value = getattr(model.opt, name) + 3 + k  # a value of the scalar's type, different for each
        setattr(model.opt, name, value)
        code = "<f8" if size == 8 else "<i4"
        assert np.frombuffer(ctypes.string_at(model._address + offset, size), dtype=code)[0] == value, name


def test_a_wrapped_rk4_env_steps_compiled_and_without_a_slow_path_warning(monkeypatch):
    monkeypatch.setattr(_plans, "_SLOW_PATH_WARNED", [False])  # an earlier warning must not hide this one
    with warnings.catch_warnings():
        warnings.simplefilter("error", SlowPathWarning)  # raised at construction, if at all
        env = SafeJointsWrapper(gym.make("Reacher-v5"), dq_max=5.0)
        env.reset(seed=0)
        for _ in range(3):
            env.step(np.zeros(env.action_space.shape, np.float32))
    assert env.loop.compiled_steps == 3


def test_missing_offsets_run_the_python_path_with_one_slow_path_warning_at_construction(monkeypatch):
    monkeypatch.setattr(_mjlib, "OFFSETS", None)
    monkeypatch.setattr(_plans, "_SLOW_PATH_WARNED", [False])
    expected = r"Got: none found on MuJoCo .*; every step runs the Python path"
    with pytest.warns(SlowPathWarning, match=expected) as caught:
        env = SafeJointsWrapper(gym.make("Reacher-v5"), dq_max=5.0)
    assert caught[0].filename == __file__  # points at the caller's line
    with warnings.catch_warnings():
        warnings.simplefilter("error", SlowPathWarning)  # once per process
        env2 = SafeJointsWrapper(gym.make("Reacher-v5"), dq_max=5.0)
        env.reset(seed=0)
        _, _, _, _, info = env.step(np.ones(env.action_space.shape, np.float32))
    assert env.loop.compiled_steps == 0 and env2.loop.compiled_steps == 0
    assert info["violations"] == 0
