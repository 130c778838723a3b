"""The Gymnasium side: :class:`~.wrapper.SafeJointsWrapper` and what is built around it.

Depends on :mod:`safe_joints.engine` and :mod:`safe_joints.core`. Modules, each one concept:

* :mod:`.wrapper`, :mod:`.setup`, :mod:`.begin_step`: the action wrapper; what it derives from its
  options; the compiled start of a step (checks, pass-through controls, bounds and projection);
* :mod:`.hooked`: the life cycle of a wrapper that attaches substep hooks (copies, pickles, ``close``;
  public extension API, used by ``envs``' disturbance and monitor wrappers);
* :mod:`.env_limits`: the nominal limits of an env's joints;
* :mod:`.calibrate`: :func:`~.calibrate.calibrate_wbar`, a measured ``wbar``.

This package's ``__init__`` imports nothing.
"""
