"""What of an env's MuJoCo model the wrapper's joint selection, limits and controller were built from.

Domain randomisation changes a model between episodes; a user may change it at any time. The
wrapper builds its selection (:func:`~safe_joints.select_joints`: actuator types, gains, control and
force ranges), limits (joint ranges, ``dt = frame_skip * timestep``, an estimated ``ddq_max``) and
controller (the damping the integrator treats implicitly) from these fields:

* scalars: ``opt.timestep``, ``frame_skip``, ``opt.integrator``, ``opt.disableflags``,
  ``opt.disableactuator``, and the identity of ``env.unwrapped.model`` / ``data`` and
  ``env.unwrapped.joint_limits``;
* arrays: :data:`BUILD_FIELDS`, compared byte by byte with their snapshot in one compiled call
  (about a microsecond for a 7-joint arm; the arrays are views of the MjModel's memory, whose
  addresses stay fixed while the same MjModel object is in use).

Both are checked at every step (a change mid-episode raises ``ModelChangedError``) and at
``reset`` (the wrapper then rebuilds from the new model).

Masses, inertias and armature are not among them: the inverse dynamics reads the mass matrix at
every substep. (An estimated ``ddq_max`` is not re-estimated when only they change.)
"""

from __future__ import annotations

from typing import Any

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
)
_SCALARS = ("opt.timestep", "frame_skip", "opt.integrator", "opt.disableflags", "opt.disableactuator")


def _scalars(unwrapped: Any) -> tuple:
    opt = unwrapped.model.opt
    return (opt.timestep, unwrapped.frame_skip, opt.integrator, opt.disableflags, opt.disableactuator)


@njit(cache=True, nogil=True)
def _first_changed(fields: np.ndarray, snapshot: np.ndarray) -> int:
    """Index of the first field whose bytes differ from ``snapshot``, or -1.

    ``fields``: int64 ``(k, 2)``, the address and byte size of each field; ``snapshot``: uint8, the
    fields' bytes one after another. Compared 8 bytes at a time, then the tail byte by byte.
    """
    at = 0
    saved = snapshot.ctypes.data
    for k in range(fields.shape[0]):
        address, size = fields[k, 0], fields[k, 1]
        words = size // 8
        now, then = i64_pointer(address), i64_pointer(saved + at)
        for w in range(words):
            if now[w] != then[w]:
                return k
        tail_now, tail_then = u8_pointer(address), u8_pointer(saved + at)
        for b in range(8 * words, size):
            if tail_now[b] != tail_then[b]:
                return k
        at += size
    return -1


def _field_table(model: Any) -> tuple[np.ndarray, np.ndarray]:
    """``(fields, snapshot)`` of :func:`_first_changed` for ``model``'s :data:`BUILD_FIELDS` now."""
    views = [np.asarray(getattr(model, name)) for name in BUILD_FIELDS]
    fields = np.array([(v.ctypes.data if v.nbytes else 0, v.nbytes) for v in views], dtype=np.int64).reshape(-1, 2)
    snapshot = np.frombuffer(b"".join(v.tobytes() for v in views), dtype=np.uint8).copy()
    return fields, snapshot


class ModelWatch:
    """The model fields of one env (``env.unwrapped``) as they were at the last :meth:`snapshot`."""

    def __init__(self, unwrapped: Any) -> None:
        self.env = unwrapped
        self.snapshot()

    def snapshot(self) -> None:
        """Remember the current model, data, joint limits, scalars and arrays."""
        u = self.env
        self.model, self.data = u.model, u.data
        self.limits = getattr(u, "joint_limits", None)
        self._opt = u.model.opt  # the bindings return this same object, a view of the live mjOption, every time
        self.scalars = _scalars(u)
        self._fields, self._snapshot = _field_table(u.model)

    def step_change(self) -> str | None:
        """What changed since the last :meth:`snapshot` (cheap enough for every step), or None."""
        u = self.env
        opt = self._opt  # _scalars inline: this runs at every step
        if (u.model is self.model and u.data is self.data and self._same_limits()
                and (opt.timestep, u.frame_skip, opt.integrator, opt.disableflags, opt.disableactuator) == self.scalars
                and _first_changed(self._fields, self._snapshot) < 0):
            return None
        return self._describe()

    def _same_limits(self) -> bool:
        limits = getattr(self.env, "joint_limits", None)
        return limits is self.limits or limits == self.limits

    def reset_change(self) -> str | None:
        """The same check, at ``reset`` (the wrapper then rebuilds), or None."""
        return self.step_change()

    def _describe(self) -> str:
        u = self.env
        if u.model is not self.model:
            return "env.unwrapped.model replaced by another MjModel"
        if u.data is not self.data:
            return "env.unwrapped.data replaced by another MjData"
        changes = [f"{name} {old!r} -> {new!r}" for name, old, new in zip(_SCALARS, self.scalars, _scalars(u))
                   if old != new]
        if not self._same_limits():
            changes.append("env.unwrapped.joint_limits changed")
        views = [np.asarray(getattr(u.model, name)).tobytes() for name in BUILD_FIELDS]
        at = 0
        for name, view in zip(BUILD_FIELDS, views):
            if view != self._snapshot[at:at + len(view)].tobytes():
                changes.append(f"{name} changed")
            at += len(view)
        return ", ".join(changes)
