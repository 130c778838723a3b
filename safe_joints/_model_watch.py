"""What of an env's MuJoCo model the wrapper's joint selection, limits and controller were built from.

Domain randomisation changes a model between episodes; a user may change it at any time. The
wrapper builds its selection (:func:`~safe_joints.select_joints`: actuator types, gains, control and
force ranges), limits (joint ranges, ``dt = frame_skip * timestep``, an estimated ``ddq_max``) and
controller (the damping the integrator treats implicitly) from these fields:

* scalars: ``opt.timestep``, ``frame_skip``, ``opt.integrator``, ``opt.disableflags``,
  ``opt.disableactuator``, ``opt.enableflags``, ``opt.density``, ``opt.viscosity``, and the
  identity of ``env.unwrapped.model`` / ``data`` and ``env.unwrapped.joint_limits``;
* arrays: :data:`BUILD_FIELDS`, compared byte by byte with their snapshot in one compiled call
  (about a microsecond for a 7-joint arm; the arrays are views of the MjModel's memory, whose
  addresses stay fixed while the same MjModel object is in use).

Both are checked at every step (a change mid-episode raises ``ModelChangedError``) and at
``reset`` (the wrapper then rebuilds from the new model).

Masses, inertias and armature are not among them: the inverse dynamics reads the mass matrix at
every substep. (An estimated ``ddq_max`` is not re-estimated when only they change.)
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
from numba import njit

from ._mjlib import i64_pointer, u8_pointer

__all__ = ["BUILD_FIELDS", "ModelWatch"]

BUILD_FIELDS = (
    "actuator_trntype", "actuator_trnid", "actuator_dyntype", "actuator_gaintype", "actuator_biastype",
    "actuator_gear", "actuator_gainprm", "actuator_biasprm", "actuator_ctrllimited", "actuator_ctrlrange",
    "actuator_forcelimited", "actuator_forcerange", "jnt_type", "jnt_limited", "jnt_range", "jnt_qposadr",
    "jnt_dofadr", "dof_parentid", "dof_damping",
    # read by safe_joints.actuators / selection too (servo force law, implicit term, tree dofs)
    "jnt_actfrclimited", "jnt_actfrcrange", "jnt_actgravcomp", "actuator_damping", "actuator_group",
    "dof_treeid", "tendon_damping",
    # refused or special-cased when the wrapper is built (check_controllable, the forward snapshot)
    "actuator_delay", "actuator_ctrlnum", "actuator_plugin", "actuator_dampingpoly", "dof_dampingpoly", "sensor_type",
)
_SCALARS = ("opt.timestep", "frame_skip", "opt.integrator", "opt.disableflags", "opt.disableactuator",
            "opt.enableflags", "opt.density", "opt.viscosity")


def _scalars(opt: Any, frame_skip: int) -> tuple:
    """The values of :data:`_SCALARS` from ``model.opt`` and the env's ``frame_skip``."""
    return (opt.timestep, frame_skip, opt.integrator, opt.disableflags, opt.disableactuator,
            opt.enableflags, opt.density, opt.viscosity)


@njit(cache=True, nogil=True)
def _first_changed(fields: np.ndarray, snapshot: np.ndarray) -> int:
    """Index of the first field whose bytes differ from ``snapshot``, or -1.

    ``fields``: int64 ``(k, 3)``, each field's address, byte size and offset in ``snapshot`` (a
    multiple of 8, so both sides are read 8 bytes at a time from aligned addresses; the tail byte
    by byte); ``snapshot``: uint8, the saved bytes.
    """
    saved = snapshot.ctypes.data
    for k in range(fields.shape[0]):
        address, size, at = fields[k, 0], fields[k, 1], fields[k, 2]
        words = size // 8
        now, then = i64_pointer(address), i64_pointer(saved + at)
        for w in range(words):
            if now[w] != then[w]:
                return k
        tail_now, tail_then = u8_pointer(address), u8_pointer(saved + at)
        for b in range(8 * words, size):
            if tail_now[b] != tail_then[b]:
                return k
    return -1


def _field_table(model: Any) -> tuple[np.ndarray, np.ndarray]:
    """``(fields, snapshot)`` of :func:`_first_changed` for ``model``'s :data:`BUILD_FIELDS` now."""
    views = [np.asarray(getattr(model, name)) for name in BUILD_FIELDS]
    if not all(v.flags.c_contiguous for v in views):  # MuJoCo's bindings give contiguous views of mjModel
        raise RuntimeError(f"mjModel fields must be contiguous views. Got: {[v.flags.c_contiguous for v in views]}")
    offsets = np.cumsum([0] + [-(-v.nbytes // 8) * 8 for v in views])  # each field padded to 8 bytes
    fields = np.array([(v.ctypes.data if v.nbytes else 0, v.nbytes, at) for v, at in zip(views, offsets)],
                      dtype=np.int64).reshape(-1, 3)
    snapshot = np.zeros(max(int(offsets[-1]) // 8, 1), dtype=np.int64).view(np.uint8)  # 8-byte aligned
    for v, at in zip(views, offsets):
        snapshot[at:at + v.nbytes] = np.frombuffer(v.tobytes(), dtype=np.uint8)
    return fields, snapshot


class _Snapshot(NamedTuple):
    """What one :meth:`ModelWatch.snapshot` saw; replaced as a whole, so a check never mixes two."""

    model: Any
    data: Any
    limits: Any
    opt: Any  # model.opt: the bindings return this same object, a view of the live mjOption, every time
    scalars: tuple
    fields: np.ndarray
    saved: np.ndarray


class ModelWatch:
    """The model fields of one env (``env.unwrapped``) as they were at the last :meth:`snapshot`."""

    def __init__(self, unwrapped: Any) -> None:
        self.env = unwrapped
        self.snapshot()

    def snapshot(self) -> None:
        """Remember the current model, data, joint limits, scalars and arrays."""
        u = self.env
        fields, saved = _field_table(u.model)
        opt = u.model.opt
        self._state = _Snapshot(u.model, u.data, getattr(u, "joint_limits", None), opt,
                                _scalars(opt, u.frame_skip), fields, saved)

    def change(self) -> str | None:
        """What changed since the last :meth:`snapshot`, or None; cheap enough for every step (the
        wrapper calls it at every ``step``, and at ``reset`` to decide whether to rebuild)."""
        u, st = self.env, self._state
        if (u.model is st.model and u.data is st.data and self._same_limits(st)
                and _scalars(st.opt, u.frame_skip) == st.scalars and _first_changed(st.fields, st.saved) < 0):
            return None
        return self._describe(st)

    def _same_limits(self, st: _Snapshot) -> bool:
        limits = getattr(self.env, "joint_limits", None)
        return limits is st.limits or limits == st.limits

    def _describe(self, st: _Snapshot) -> str:
        u = self.env
        if u.model is not st.model:
            return "env.unwrapped.model replaced by another MjModel"
        if u.data is not st.data:
            return "env.unwrapped.data replaced by another MjData"
        now = _scalars(u.model.opt, u.frame_skip)
        changes = [f"{name} {old!r} -> {new!r}" for name, old, new in zip(_SCALARS, st.scalars, now) if old != new]
        if not self._same_limits(st):
            changes.append("env.unwrapped.joint_limits changed")
        for name, (_, size, at) in zip(BUILD_FIELDS, st.fields):
            if np.asarray(getattr(u.model, name)).tobytes() != st.saved[at:at + size].tobytes():
                changes.append(f"{name} changed")
        return ", ".join(changes)
