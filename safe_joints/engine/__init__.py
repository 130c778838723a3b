"""The MuJoCo side: which joints are controlled, what their actuators can do, and the substep loop.

Depends on :mod:`safe_joints.core`, never on :mod:`safe_joints.gym`. Modules, each one concept:

* :mod:`.mjlib`, :mod:`.flat`: MuJoCo's C functions and struct offsets for numba; NamedTuples of
  arrays passed to compiled code as one int64 array of addresses;
* :mod:`.selection`, :mod:`.actuators`, :mod:`.dynamics`: the controlled joints, MuJoCo's actuator
  force law (the one place that knows actuator types), ``estimate_ddq_max``;
* :mod:`.arrays`, :mod:`.hooks`: the step arrays shared by wrapper, controller and compiled loops;
  the :class:`~.hooks.SubstepHook` protocol and :class:`~.hooks.CompiledWork` (public extension API);
* :mod:`.substeps`, :mod:`.plans`, :mod:`.stages`, :mod:`.dispatch`, :mod:`.python_step`: the
  :class:`~.substeps.SubstepLoop` that replaces an env's substeps, the choice of its path, the
  compiled step and RK4 stage work, MuJoCo's process-wide control callback, the Python reference path;
* :mod:`.controller`, :mod:`.inverse_dynamics`, :mod:`.trees`, :mod:`.impact_controls`: the hook that
  realises commanded accelerations and its compiled inverse dynamics;
* :mod:`.model_watch`: what of the model a build read, compared at every step;
* :mod:`.impact_margin`: the velocity margin sampled inelastic impacts need.

This package's ``__init__`` imports nothing (its modules import MuJoCo).
"""
