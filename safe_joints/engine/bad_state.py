"""MuJoCo's silent reset of a bad state: :class:`BadStateCounter`.

A MuJoCo quirk: at every ``mj_step`` (and in ``mj_forward``), ``mj_checkPos``, ``mj_checkVel`` and
``mj_checkAcc`` look for an entry of ``qpos``, ``qvel`` or ``qacc`` that is NaN, infinite or larger
in magnitude than ``mjMAXVAL`` (:data:`MAX_VALUE`, 1e10); on the first they print a warning, reset
``mjData`` to ``qpos0`` (``mj_resetData``, unless ``mjDSBL_AUTORESET``) and count the event in
``data.warning[mjWARN_BADQPOS / BADQVEL / BADQACC].number``, and the simulation goes on from
``qpos0``, which may lie outside a joint's range (Panda's joint 4): nothing raises. The counters are
zeroed by every reset of the data (``mj_resetData``, so by an env's ``reset``), so a non-zero one
after a wrapped step means the step's state went bad; :class:`BadStateCounter` reads them.
"""

from __future__ import annotations

import ctypes
from typing import Any

import mujoco

from .layout import struct_offsets

__all__ = ["BAD_STATE_WARNINGS", "MAX_VALUE", "BadStateCounter"]

MAX_VALUE = 1e10  # mjMAXVAL: mju_isBad(x) is x != x or |x| > mjMAXVAL
BAD_STATE_WARNINGS = (("qpos", int(mujoco.mjtWarning.mjWARN_BADQPOS)), ("qvel", int(mujoco.mjtWarning.mjWARN_BADQVEL)),
                      ("qacc", int(mujoco.mjtWarning.mjWARN_BADQACC)))
_NUMBER = 1  # mjWarningStat is {int lastinfo; int number;}: number is the second int


class BadStateCounter:
    """The counts of MuJoCo's bad-state warnings of one ``MjData`` (see the module docstring).

    Calling it returns whether any is non-zero; it reads them through a ctypes view of
    ``mjData.warning`` (about 0.4 µs a call, against 2 µs through the bindings' objects), found with
    :func:`~safe_joints.engine.layout.struct_offsets` and checked against the bindings when built,
    else through the bindings.
    """

    def __init__(self, data: Any) -> None:
        self.data = data
        self._ints = self._view(data)
        self._at = tuple(2 * k + _NUMBER for _, k in BAD_STATE_WARNINGS)  # their counts' places in the view

    @staticmethod
    def _view(data: Any) -> Any:
        offsets = struct_offsets("mjData")
        if offsets is None or "warning" not in offsets:
            return None
        count = 2 * len(data.warning)
        ints = (ctypes.c_int32 * count).from_address(data._address + offsets["warning"])
        stat = data.warning[BAD_STATE_WARNINGS[0][1]]
        saved = stat.number
        try:  # the view must read what the bindings write
            for probe in (0x1234567, 0x7654321):
                stat.number = probe
                if ints[2 * BAD_STATE_WARNINGS[0][1] + _NUMBER] != probe:
                    return None
        finally:
            stat.number = saved
        return ints

    def __call__(self) -> bool:
        ints = self._ints
        if ints is not None:
            pos, vel, acc = self._at
            return bool(ints[pos] or ints[vel] or ints[acc])
        warning = self.data.warning
        return any(warning[k].number for _, k in BAD_STATE_WARNINGS)

    def describe(self) -> str:
        """What MuJoCo counted, e.g. ``"qvel bad 1 time(s), last at index 3"``."""
        warning = self.data.warning
        return ", ".join(f"{name} bad {warning[k].number} time(s), last at index {warning[k].lastinfo}"
                         for name, k in BAD_STATE_WARNINGS if warning[k].number) or "none"
