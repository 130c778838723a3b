# Reacher-v5 has no velocity or acceleration limits of its own: dq_max (rad/s) is set here, and
# ddq_max is estimated from the motors. Its shoulder joint is unlimited (velocity and acceleration
# are still bounded). dt = 0.02 s, 50-step episodes.
timesteps: 300000
wrapper:
  dq_max: 5.0
ppo:
  n_steps: 250
  batch_size: 50
