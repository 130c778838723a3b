# Pusher-v5 has no velocity or acceleration limits of its own: dq_max (rad/s) is set here, and
# ddq_max is estimated from the motors (safe_joints.estimate_ddq_max). dt = 0.05 s, 100-step
# episodes. Native-action mode: --action native.
# The fingers can hit the table with forces far beyond the ±2 N·m motors; the margins keep the
# wrapper's bounds inside the nominal limits so that such impacts have room (violations are still
# counted against the nominal limits: jnt_range and dq_max).
timesteps: 1000000
wrapper:
  dq_max: 1.0
  position_margin: 0.1
  velocity_margin: 0.5
ppo:
  n_steps: 500
  batch_size: 100
