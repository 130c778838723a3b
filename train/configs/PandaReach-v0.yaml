# SafeJoints/PandaReach-v0: Franka Emika Panda with position servos, Franka's published limits
# (ddq_max reduced to what the torque limits always deliver, env.unwrapped.joint_limits), dt = 0.05 s,
# 100-step episodes: the same horizon and task as ArmReach-v0, so the same PPO settings. The limits
# come from the env, so the wrapper needs no kwargs (it must support position servos).
# 600k steps: robust PPO in acceleration mode was still improving at 300k (docs/results.md, PPO on
# PandaReach-v0: -271.8 at 300k, -225.1 at 600k against the PD reference's -232.8).
timesteps: 600000
ppo:
  n_steps: 500            # 5 episodes per env and update
  batch_size: 100
  gamma: 0.98
  policy_kwargs:
    net_arch: [128, 128]
