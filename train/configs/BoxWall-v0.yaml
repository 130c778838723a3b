# SafeJoints/BoxWall-v0: a 3-DoF arm, a free box and the walls of its pen, dt = 0.05 s, 100-step
# episodes; the limits come from the env (env.unwrapped.joint_limits).
# The margins are derived from the model's impacts (docs/results.md, "Contacts beyond Pusher's table"):
# `python -m benchmarks.safety.impact_margin --envs SafeJoints/BoxWall-v0` (3 seeds x 20k steps of
# random controls, 15,409 contact substeps) finds an inelastic impact can leave the wrist 2.48 times
# faster than the joints went in (shoulder 1.29, elbow 1.71): velocity_margin (1 - 1/2.48) dq_max,
# rounded up, keeps every joint within dq_max after those impacts (the bounds hold |dq| <= 0.40 dq_max).
# position_margin: per joint, the braking room after the largest of them for a joint moving toward its
# limit, with ddq_max - wbar left to brake (wbar = 0.33 ddq_max; ImpactMargin.position_margin; a
# heuristic, docs/theory.md "How large a position margin an impact needs").
timesteps: 300000
wrapper:
  velocity_margin: [1.2, 1.5, 2.39]      # rad/s: shoulder, elbow, wrist (dq_max 2, 2.5, 4)
  position_margin: [0.046, 0.163, 0.560]  # rad
ppo:
  n_steps: 500
  batch_size: 100
