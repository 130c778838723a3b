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
    expected = r"Got: none found on MuJoCo .* \(an unknown struct layout\); every step runs the Python path"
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


def test_the_mjdata_offsets_come_from_mujocos_field_list_and_equal_the_probes():
    """MuJoCo ships its structs' field lists (``mujoco.introspect``): the offsets computed from them are
    the ones in use, and the independent search of probe data finds the same four."""
    from safe_joints.engine.layout import mjdata_offsets

    computed = mjdata_offsets()
    assert computed is not None and _mjlib.OFFSETS_SOURCE == "introspect"
    assert tuple(computed) == _mjlib.OFFSETS == _mjlib._find_offsets()


def test_the_computed_layout_matches_field_addresses_mujoco_exposes():
    """Every mjData / mjModel array field the bindings expose sits at the pointer the computed offset reads
    (dozens of fields of mixed types, so a wrong size or alignment rule anywhere before them would show)."""
    from mujoco.introspect import structs

    from safe_joints.engine.layout import struct_offsets

    model = mujoco.MjModel.from_xml_string(_CONTACT_XML)
    data = mujoco.MjData(model)
    data.qpos[2] = 0.05  # the sphere in the floor: contacts, islands (arena arrays exist after a forward)
    mujoco.mj_forward(model, data)
    checked = {"PointerType": 0, "ArrayType": 0}
    for struct, obj in (("mjData", data), ("mjModel", model)):
        offsets = struct_offsets(struct)
        assert offsets is not None, struct
        kinds = {f.name: type(f.type).__name__ for f in structs.STRUCTS[struct].fields if hasattr(f, "type")}
        for name, offset in offsets.items():
            value = getattr(obj, name, None)
            if not (isinstance(value, np.ndarray) and value.size) or kinds.get(name) not in checked:
                continue
            if kinds[name] == "PointerType":  # the struct holds the array's address
                pointer = _read(obj, offset, "<u8")
                if pointer == 0:  # not allocated in C (the bindings show a placeholder array)
                    continue
                assert pointer == value.ctypes.data, (struct, name)
            else:  # an array inside the struct: it starts at the offset
                assert obj._address + offset == value.ctypes.data, (struct, name)
            checked[kinds[name]] += 1
    assert checked["PointerType"] > 100 and checked["ArrayType"] >= 3, checked


def test_an_unknown_field_type_gives_no_offsets_instead_of_wrong_ones(monkeypatch):
    from safe_joints.engine import layout

    class Odd:
        name = "mysterious_t"

    class Field:
        name, type = "x", Odd()

    monkeypatch.setattr(layout, "_structs", lambda: {"mjData": type("D", (), {"fields": [Field()]})()})
    layout._layout.cache_clear()
    try:
        assert layout.struct_offsets("mjData") is None and layout.mjdata_offsets() is None
    finally:
        layout._layout.cache_clear()
