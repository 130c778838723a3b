# SafeJoints/JointReach-v0 on a UR5e (envs/assets/ur5e.xml: MuJoCo Menagerie's published UR5e dynamics,
# position servos kp 3500 / 3000, torque limits 150 / 28 N m, joint damping 200 / 15 N m s/rad).
# dq_max: what the servos can hold against that damping with 25 % of their torque left to accelerate,
# as safe_joints.suggest_limits returns it for UR's datasheet 3.14 rad/s (the datasheet value itself
# is refused: at 3.14 rad/s the damping alone would take 628 of shoulder_pan's 150 N m);
# ddq_max: the env's estimate of what the servos always deliver (env.unwrapped.joint_limits).
# Use: safe-joints train --env SafeJoints/JointReach-v0 --config train/configs/arms/ur5e.yaml
env_kwargs:
  xml_file: ur5e.xml
  dq_max: [0.5, 0.27, 0.43, 1.1, 1.2, 1.2]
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
