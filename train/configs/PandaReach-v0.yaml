# SafeJoints/PandaReach-v0: Franka Emika Panda with position servos, Franka's published limits
# (ddq_max reduced to what the torque limits always deliver, env.unwrapped.joint_limits), dt = 0.05 s,
# 100-step episodes: the same horizon and task as ArmReach-v0, so the same PPO settings. The limits
# come from the env, so the wrapper needs no kwargs (it must support position servos).
timesteps: 300000
ppo:
  n_steps: 500            # 5 episodes per env and update
  batch_size: 100
  gamma: 0.98
  policy_kwargs:
    net_arch: [128, 128]
