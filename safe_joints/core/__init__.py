"""The math core: joint limits, per-step acceleration bounds, robust viability (numpy and numba only).

Importable without MuJoCo or Gymnasium (``tests/test_import_core.py``), so the same bounds run on a
robot's control computer. Modules, each one concept:

* :mod:`.errors`: the typed errors and warnings of the whole library;
* :mod:`.limits`: :class:`~.limits.JointLimits`, the robot's data, validated once and frozen;
* :mod:`.checks`: input validation shared by every layer ("X must ... Got: ...");
* :mod:`.jit`: numba's options and the entry-point helper every compiled kernel uses;
* :mod:`.joint_kernel`: the compiled per-joint bounds (Zanolli & Del Prete 2022, Algorithms 1-4);
* :mod:`.bounds`: :func:`~.bounds.acc_bounds`, the per-step interval for a whole arm;
* :mod:`.viability`, :mod:`.admissible`: the robust viability kernel, ``max_wbar`` and the limits
  that admit a given ``wbar``;
* :mod:`.linalg`, :mod:`.step_kernels`: small dense solves; the wrapper's compiled projection and
  violation count.

Public names are re-exported by :mod:`safe_joints`; this package's ``__init__`` imports nothing.
"""
