# SafeJoints/JointReach-v0 on a Franka Emika Panda (envs/assets/panda.xml, the model of
# SafeJoints/PandaReach-v0: Gaz et al. 2019's identified dynamics, position servos with Franka's torque
# limits) at Franka's datasheet velocity limits; ddq_max: the env's estimate of what the servos always
# deliver (env.unwrapped.joint_limits), not PandaReach-v0's fixed 0.14 x published.
# Use: safe-joints train --env SafeJoints/JointReach-v0 --config train/configs/arms/panda.yaml
env_kwargs:
  xml_file: panda.xml
  dq_max: [2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61]
timesteps: 300000
ppo:
  n_steps: 500            # 5 episodes per env and update (100-step episodes)
  batch_size: 100
  gamma: 0.98
  policy_kwargs:
    net_arch: [128, 128]
sac:
  n_envs: 2
  buffer_size: 100000
  learning_starts: 2000
  gamma: 0.98
