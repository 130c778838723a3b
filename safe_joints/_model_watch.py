"""What of an env's MuJoCo model the wrapper's joint selection, limits and controller were built from.

Domain randomisation changes a model between episodes; a user may change it at any time. The
wrapper builds its selection (:func:`~safe_joints.select_joints`: actuator types, gains, control and
force ranges), limits (joint ranges, ``dt = frame_skip * timestep``, an estimated ``ddq_max``) and
controller (the damping the integrator treats implicitly) from these fields:

* scalars, watched at every step (a few attribute reads): ``opt.timestep``, ``frame_skip``,
  ``opt.integrator``, ``opt.disableflags``, and the identity of ``env.unwrapped.model`` / ``data``;
* arrays, compared at ``reset`` only: :data:`BUILD_FIELDS` and ``env.unwrapped.joint_limits``.

Masses, inertias and armature are not among them: the inverse dynamics reads the mass matrix at
every substep. (An estimated ``ddq_max`` is not re-estimated when only they change.)
"""

from __future__ import annotations

from typing import Any

import numpy as np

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
_SCALARS = ("opt.timestep", "frame_skip", "opt.integrator", "opt.disableflags")


def _scalars(unwrapped: Any) -> tuple:
    opt = unwrapped.model.opt
    return (opt.timestep, unwrapped.frame_skip, opt.integrator, opt.disableflags)


def _arrays(unwrapped: Any) -> tuple:
    m = unwrapped.model
    limits = getattr(unwrapped, "joint_limits", None)
    return (*(np.asarray(getattr(m, name)).tobytes() for name in BUILD_FIELDS), limits)


class ModelWatch:
    """The model fields of one env (``env.unwrapped``) as they were at the last :meth:`snapshot`."""

    def __init__(self, unwrapped: Any) -> None:
        self.env = unwrapped
        self.snapshot()

    def snapshot(self) -> None:
        """Remember the current model, data, scalars and arrays."""
        u = self.env
        self.model, self.data = u.model, u.data
        self._opt = u.model.opt  # the bindings return this same object, a view of the live mjOption, every time
        self.scalars = _scalars(u)
        self.arrays = _arrays(u)

    def step_change(self) -> str | None:
        """What changed among the model/data objects and the scalars (cheap, for every step), or None."""
        u = self.env
        if u.model is self.model and u.data is self.data:
            opt = self._opt  # _scalars inline: this runs at every step
            if (opt.timestep, u.frame_skip, opt.integrator, opt.disableflags) == self.scalars:
                return None
        return self._describe(arrays=False)

    def reset_change(self) -> str | None:
        """What changed among everything the wrapper was built from (for ``reset``), or None."""
        return self.step_change() or (None if _arrays(self.env) == self.arrays else self._describe(arrays=True))

    def _describe(self, arrays: bool) -> str:
        u = self.env
        if u.model is not self.model:
            return "env.unwrapped.model replaced by another MjModel"
        if u.data is not self.data:
            return "env.unwrapped.data replaced by another MjData"
        changes = [f"{name} {old!r} -> {new!r}" for name, old, new in zip(_SCALARS, self.scalars, _scalars(u))
                   if old != new]
        if arrays:
            names = (*BUILD_FIELDS, "env.unwrapped.joint_limits")
            changes += [f"{name} changed" for name, old, new in zip(names, self.arrays, _arrays(u)) if old != new]
        return ", ".join(changes)
