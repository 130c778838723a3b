# SafeJoints/DoubleImpact-v0: the arm of BoxWall-v0 among elastic posts, dt = 0.05 s, 100-step episodes;
# the limits come from the env (env.unwrapped.joint_limits).
# The margins are derived as BoxWall-v0's: `python -m benchmarks.safety.impact_margin --envs
# SafeJoints/DoubleImpact-v0` (3 seeds x 20k steps, 12,241 contact substeps): amplification 1.26, 1.56,
# 2.28 (shoulder, elbow, wrist), velocity_margin (1 - 1/2.28) dq_max rounded up; position_margin from
# ImpactMargin.position_margin with wbar = 0.33 ddq_max. Both assume one inelastic impact at a time: the
# posts' contacts are elastic (damping ratio 0.05) and a bounce can bring a second impact before the
# bounds have braked the joints back (docs/results.md, "Contacts beyond Pusher's table").
timesteps: 300000
wrapper:
  velocity_margin: [1.13, 1.41, 2.25]     # rad/s: shoulder, elbow, wrist (dq_max 2, 2.5, 4)
  position_margin: [0.048, 0.142, 0.538]  # rad
ppo:
  n_steps: 500
  batch_size: 100
