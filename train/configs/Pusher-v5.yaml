# Pusher-v5 has no velocity or acceleration limits of its own: dq_max (rad/s) is set here, and
# ddq_max is estimated from the motors (safe_joints.estimate_ddq_max). dt = 0.05 s, 100-step
# episodes. Native-action mode: --action native.
timesteps: 1000000
wrapper:
  dq_max: 1.0
ppo:
  n_steps: 500
  batch_size: 100
