# SafeJoints/SingleJoint-v0: one hinge with the paper's limits, dt = 0.1 s, 50-step episodes.
timesteps: 100000
ppo:
  n_steps: 250            # 5 episodes per env and update
  batch_size: 50
  gamma: 0.95
