"""What of an env's MuJoCo model the wrapper's joint selection, limits and controller were built from.

Domain randomisation changes a model between episodes; a user may change it at any time. The
wrapper builds its selection (:func:`~safe_joints.select_joints`: actuator types, gains, control and
force ranges), limits (joint ranges, ``dt = frame_skip * timestep``, ``ddq_max`` estimated from the
dynamics or checked against them) and controller (the damping the integrator treats implicitly)
from these fields:

* scalars: ``opt.timestep``, ``frame_skip``, ``opt.integrator``, ``opt.disableflags``,
  ``opt.disableactuator``, ``opt.enableflags``, ``opt.density``, ``opt.viscosity``, and the
  identity of ``env.unwrapped.model`` / ``data`` and ``env.unwrapped.joint_limits``;
* arrays: :data:`BUILD_FIELDS` (actuators, joints, damping) and :data:`DYNAMICS_FIELDS` (what
  :func:`~safe_joints.estimate_ddq_max` and the wrapper's check of a given ``ddq_max`` read through
  ``mj_forward``: masses, inertias, body and joint frames, armature, stiffness, springs,
  frictionloss, gravity, ``qpos0``), compared byte by byte with their snapshot in one compiled call
  (about a microsecond for a 7-joint arm; the arrays are views of the MjModel's memory, whose
  addresses stay fixed while the same MjModel object is in use).

Both are checked at every step (a change mid-episode raises ``ModelChangedError``) and at
``reset`` (the wrapper then rebuilds from the new model: an estimated ``ddq_max`` is estimated
again, a given one checked again).

The inverse dynamics reads the mass matrix and the passive forces at every substep, so a change of
the dynamics would be realised; what it can break is the torque that ``ddq_max`` was sized for
(``dof_armature`` x5 + 0.5 on ArmReach-v0 saturated 300 of 300 steps, with 230 violating substeps).
"""

from __future__ import annotations

import ctypes
from typing import Any, NamedTuple

import numpy as np

from ..core.jit import kernel
from .mjlib import control_callback_suspended, i64_pointer, u8_pointer

__all__ = ["BUILD_FIELDS", "DYNAMICS_FIELDS", "ModelWatch", "WatchTable", "field_view", "first_changed"]

BUILD_FIELDS = (
    "actuator_trntype", "actuator_trnid", "actuator_dyntype", "actuator_gaintype", "actuator_biastype",
    "actuator_gear", "actuator_gainprm", "actuator_biasprm", "actuator_ctrllimited", "actuator_ctrlrange",
    "actuator_forcelimited", "actuator_forcerange", "jnt_type", "jnt_limited", "jnt_range", "jnt_qposadr",
    "jnt_dofadr", "dof_parentid", "dof_damping",
    # read by safe_joints.engine.actuators / selection too (servo force law, implicit term, tree dofs)
    "jnt_actfrclimited", "jnt_actfrcrange", "jnt_actgravcomp", "actuator_damping", "actuator_group",
    "dof_treeid", "tendon_damping",
    # refused or special-cased when the wrapper is built (check_controllable, the forward snapshot)
    "actuator_delay", "actuator_ctrlnum", "actuator_plugin", "actuator_dampingpoly", "dof_dampingpoly", "sensor_type",
)
# read by safe_joints.engine.dynamics (the ddq_max estimate, the check of a given ddq_max) through mj_forward's
# mass matrix, bias and passive forces, and its sampled states (qpos0, dof friction); "opt.x" is an mjOption array
DYNAMICS_FIELDS = (
    "body_pos", "body_quat", "body_ipos", "body_iquat", "body_mass", "body_inertia", "body_gravcomp", "jnt_pos",
    "jnt_axis", "jnt_stiffness", "jnt_stiffnesspoly", "jnt_springyield", "qpos_spring", "qpos0", "dof_armature",
    "dof_frictionloss", "tendon_stiffness", "tendon_stiffnesspoly", "tendon_lengthspring", "tendon_armature",
    "geom_fluid", "opt.gravity", "opt.wind",
)
_ARRAYS = BUILD_FIELDS + DYNAMICS_FIELDS
# the mjOption scalars the build reads: (name, probe value, bytes); the compiled comparison reads them from mjModel
_OPTION_SCALARS = (("timestep", 0.0123456789012345, 8), ("integrator", 0x2468ACE, 4), ("disableflags", 0x1357246, 4),
                   ("disableactuator", 0x7531642, 4), ("enableflags", 0x0FEDCBA, 4), ("density", 98765.4321012345, 8),
                   ("viscosity", 0.000123456789012345, 8))
_SCALARS = ("frame_skip", *(f"opt.{name}" for name, _, _ in _OPTION_SCALARS))


def _scalars(opt: Any, frame_skip: int) -> tuple:
    """The values of :data:`_SCALARS` from ``model.opt`` and the env's ``frame_skip``."""
    return (frame_skip, *(getattr(opt, name) for name, _, _ in _OPTION_SCALARS))


def _option_offsets() -> tuple[tuple[int, int], ...] | None:
    """``(byte offset in mjModel, size)`` of each of :data:`_OPTION_SCALARS` (``mjModel.opt`` is a struct
    inside ``mjModel``), found on a probe model by writing a distinct value into each and searching the
    struct's first bytes for it, then verified with a second value; None (compare them from Python) if
    anything does not match."""
    try:
        import mujoco

        model = mujoco.MjModel.from_xml_string("<mujoco/>")
        window = model.opt.gravity.ctypes.data - model._address + 1024  # the scalars are near opt.gravity
        if not 1024 < window < 16384:  # mjOption must lie inside mjModel, near its start
            return None
        found = []
        for name, probe, size in _OPTION_SCALARS:
            code = "<d" if size == 8 else "<i"
            setattr(model.opt, name, probe)
            memory = ctypes.string_at(model._address, window)
            at = memory.find(np.array(probe, dtype=code).tobytes())
            if at < 0 or at % size or memory.find(np.array(probe, dtype=code).tobytes(), at + 1) >= 0:
                return None
            setattr(model.opt, name, probe + 1)
            now = np.frombuffer(ctypes.string_at(model._address + at, size), dtype=code)[0]
            if now != probe + 1:
                return None
            found.append((at, size))
        return tuple(found)
    except Exception:  # pragma: no cover - any surprise means: compare the scalars from Python
        return None


with control_callback_suspended():  # the probe compiles a model
    _OPTION_OFFSETS = _option_offsets()


@kernel
def first_changed(fields: np.ndarray, saved: np.ndarray) -> int:
    """Index of the first field whose bytes differ from ``saved``, or -1.

    ``fields``: int64 ``(k, 3)``, each field's address, byte size and byte offset in ``saved`` (a
    multiple of 8, so both sides are read 8 bytes at a time from aligned addresses; the tail byte
    by byte); ``saved``: int64, the saved bytes.
    """
    base = saved.ctypes.data
    for k in range(fields.shape[0]):
        address, size, at = fields[k, 0], fields[k, 1], fields[k, 2]
        words = size // 8
        now, then = i64_pointer(address), i64_pointer(base + at)
        diff = 0  # accumulated without a branch per word, which lets LLVM vectorise the loop (half the time)
        for w in range(words):
            diff |= now[w] ^ then[w]
        tail_now, tail_then = u8_pointer(address), u8_pointer(base + at)
        for b in range(8 * words, size):
            diff |= tail_now[b] ^ tail_then[b]
        if diff != 0:
            return k
    return -1


class WatchTable(NamedTuple):
    """What :func:`first_changed` compares: the watched fields' memory and the bytes saved from it."""

    fields: np.ndarray  # (k, 3) int64: address, byte size, byte offset in saved
    saved: np.ndarray  # int64: the saved bytes, each field padded to 8


def field_view(model: Any, name: str) -> np.ndarray:
    """The array ``name`` of :data:`BUILD_FIELDS` or :data:`DYNAMICS_FIELDS` of ``model``: a view of its memory
    (``"opt.gravity"``: ``model.opt.gravity``, which the bindings also give as a view into ``mjModel``)."""
    owner, _, attr = name.rpartition(".")
    return np.asarray(getattr(model.opt if owner == "opt" else model, attr))


def _field_table(model: Any) -> tuple[tuple[str, ...], WatchTable]:
    """``(names, table)`` for ``model``'s :data:`BUILD_FIELDS` and :data:`DYNAMICS_FIELDS` now, and its
    mjOption scalars (when :func:`_option_offsets` found them)."""
    views = [field_view(model, name) for name in _ARRAYS]
    if not all(v.flags.c_contiguous for v in views):  # MuJoCo's bindings give contiguous views of mjModel
        raise RuntimeError(f"mjModel fields must be contiguous views. Got: {[v.flags.c_contiguous for v in views]}")
    memory = [(v.ctypes.data if v.nbytes else 0, v.nbytes) for v in views]
    names = _ARRAYS
    if _OPTION_OFFSETS is not None:
        memory += [(model._address + at, size) for at, size in _OPTION_OFFSETS]
        names += tuple(f"opt.{name}" for name, _, _ in _OPTION_SCALARS)
    offsets = np.cumsum([0] + [-(-size // 8) * 8 for _, size in memory])  # each field padded to 8 bytes
    fields = np.array([(address, size, at) for (address, size), at in zip(memory, offsets)],
                      dtype=np.int64).reshape(-1, 3)
    saved = np.zeros(max(int(offsets[-1]) // 8, 1), dtype=np.int64)  # 8-byte aligned
    as_bytes = saved.view(np.uint8)
    for (address, size), at in zip(memory, offsets):
        as_bytes[at:at + size] = np.frombuffer(ctypes.string_at(address, size), dtype=np.uint8) if size else 0
    return names, WatchTable(fields, saved)


class _Snapshot(NamedTuple):
    """What one :meth:`ModelWatch.snapshot` saw; replaced as a whole, so a check never mixes two."""

    model: Any
    data: Any
    limits: Any
    opt: Any  # model.opt: the bindings return this same object, a view of the live mjOption, every time
    scalars: tuple
    frame_skip: Any
    names: tuple  # of the table's fields
    table: WatchTable


class ModelWatch:
    """The model fields of one env (``env.unwrapped``) as they were at the last :meth:`snapshot`."""

    def __init__(self, unwrapped: Any) -> None:
        self.env = unwrapped
        self.snapshot()

    def snapshot(self) -> None:
        """Remember the current model, data, joint limits, scalars and arrays."""
        u = self.env
        names, table = _field_table(u.model)
        opt = u.model.opt
        self._state = _Snapshot(u.model, u.data, getattr(u, "joint_limits", None), opt, _scalars(opt, u.frame_skip),
                                u.frame_skip, names, table)

    @property
    def table(self) -> WatchTable:
        """The arrays :func:`first_changed` compares (the wrapper's compiled step calls it first)."""
        return self._state.table

    def same_objects(self) -> bool:
        """Whether the model, data, joint limits and ``frame_skip`` are those of the last :meth:`snapshot`
        (and the mjOption scalars, when the table does not hold them); the arrays are :func:`first_changed`'s."""
        u, st = self.env, self._state
        return (u.model is st.model and u.data is st.data and u.frame_skip == st.frame_skip and self._same_limits(st)
                and (_OPTION_OFFSETS is not None or _scalars(st.opt, st.frame_skip) == st.scalars))

    def change(self) -> str | None:
        """What changed since the last :meth:`snapshot`, or None (the wrapper calls it at ``reset`` to
        decide whether to rebuild; its ``step`` checks :meth:`same_objects` and the table)."""
        st = self._state
        if self.same_objects() and first_changed(st.table.fields, st.table.saved) < 0:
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
        saved = st.table.saved.view(np.uint8)
        for name, (_, size, at) in zip(st.names, st.table.fields):
            if name in _ARRAYS and field_view(u.model, name).tobytes() != saved[at:at + size].tobytes():
                changes.append(f"{name} changed")
        # the byte comparison also sees what != does not: 0.0 -> -0.0, another NaN in an mjOption scalar
        return ", ".join(changes) or "the bytes of an mjOption scalar changed (0.0 -> -0.0, or another NaN)"
