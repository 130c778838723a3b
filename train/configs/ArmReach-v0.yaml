# SafeJoints/ArmReach-v0: 7-DoF arm with Baxter's limits (env.unwrapped.joint_limits), dt = 0.05 s,
# 100-step episodes. The limits come from the env, so the wrapper needs no kwargs.
timesteps: 300000
ppo:
  n_steps: 500            # 5 episodes per env and update
  batch_size: 100
  gamma: 0.98
  policy_kwargs:
    net_arch: [128, 128]
