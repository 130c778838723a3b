"""Training and evaluation of RL agents with and without the joint-limit safety wrapper.

Scripts (each has ``--help``):

* ``python -m train.ppo``: train one PPO run (``safe_joints`` method, disturbance, seed).
* ``python -m train.evaluate runs/<run>``: violation statistics of a trained policy.
* ``python -m train.compare``: methods × seeds in parallel, evaluation, tables and plots.
* ``python -m train.quickstart``: a few-minute version of ``compare`` (robust vs none).
* ``python -m train.plots <compare folder>``: redraw the comparison figures.

``wbar`` is always the disturbance bound as a fraction of each joint's ``ddq_max`` (the paper's
alpha). Layering: ``safe_joints`` <- ``envs`` <- ``train``; nothing imports ``train``.
"""
