# SafeJoints/ArmReach-v0: 7-DoF arm with Baxter's limits (env.unwrapped.joint_limits), dt = 0.05 s,
# 100-step episodes. The limits come from the env, so the wrapper needs no kwargs.
timesteps: 300000
ppo:
  n_steps: 500            # 5 episodes per env and update
  batch_size: 100
  gamma: 0.98
  policy_kwargs:
    net_arch: [128, 128]
# Off-policy, tuned for 100k steps: two envs per gradient step (0.5 updates per env step) keep a
# 100k-step run near 10 minutes on one core; the replay buffer holds the whole run.
sac:
  n_envs: 2
  buffer_size: 100000
  learning_starts: 2000
  gamma: 0.98
td3:
  n_envs: 2
  buffer_size: 100000
  learning_starts: 2000
  gamma: 0.98
