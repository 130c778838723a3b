# Pusher-v5 has no velocity or acceleration limits of its own: dq_max (rad/s) is set here, and
# ddq_max is estimated from the motors (safe_joints.estimate_ddq_max). dt = 0.05 s, 100-step
# episodes. Native-action mode: --action native.
# The arm can press on the table with forces far beyond the ±2 N·m motors. The margins keep the
# wrapper's bounds 0.1 rad inside the nominal position limits and 0.5 rad/s below dq_max on every
# joint, room for those contacts; violations are still counted against the nominal limits
# (jnt_range and dq_max). With them, PPO (3 seeds x 100k steps, README) had 0 violations. With
# margins on the four distal joints only (enough for a random policy, benchmarks/wrapper_safety.py),
# one seed of three had 101 violating substeps, all on the upper-arm roll: learned policies press
# on the table harder than random ones.
timesteps: 1000000
wrapper:
  dq_max: 1.0
  position_margin: 0.1   # rad (scalar or per joint, actuator order)
  velocity_margin: 0.5   # rad/s
ppo:
  n_steps: 500
  batch_size: 100
