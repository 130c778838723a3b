"""Training and evaluation of RL agents with and without the joint-limit safety wrapper.

Scripts (each has ``--help``):

* ``python -m train.run --algo ppo|sac|td3``: train one run (``safe_joints`` method, disturbance, seed);
  ``python -m train.ppo`` is the same with ``--algo ppo``. Algorithms: :mod:`train.algos`.
* ``python -m train.evaluate runs/<run>``: violation statistics of a trained policy.
* ``python -m train.compare``: methods × seeds in parallel, evaluation, tables and plots.
* ``python -m train.quickstart``: a few-minute version of ``compare`` (robust vs none).
* ``python -m train.plots <compare folder>``: redraw the comparison figures.

``wbar_fraction`` (``--wbar-fraction``) is the disturbance bound as a fraction of each joint's
``ddq_max`` (the paper's alpha); ``wbar`` is always the absolute bound in rad/s², as in ``safe_joints``.
Layering: ``safe_joints`` <- ``envs`` <- ``train``; nothing imports ``train``.
"""
