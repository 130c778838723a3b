# Fallback training settings for an env without its own file; every key is documented in
# train/config.py (TrainConfig). Per-env files (<env name>.yaml) override these key by key,
# command-line flags override both. The section of the chosen algorithm (--algo: ppo, sac, td3) holds
# keyword arguments of its Stable-Baselines3 class plus n_envs (parallel envs; a top-level n_envs or
# --n-envs overrides it) and, for sac/td3, action_noise (train/algos.py).
algo: ppo
timesteps: 300000
checkpoint_every: 50000
ppo:
  n_envs: 4
  n_steps: 512            # per env and update: 2048 samples per update with 4 envs
  batch_size: 64
  n_epochs: 10
  learning_rate: 0.0003
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  policy_kwargs:
    net_arch: [64, 64]
sac:
  n_envs: 1               # off-policy: one gradient step per train_freq steps of all envs together
  buffer_size: 300000     # transitions; saved beside every checkpoint for --resume
  learning_starts: 1000   # env steps of random actions before the first update
  batch_size: 256
  learning_rate: 0.0003
  gamma: 0.99
  tau: 0.005
  train_freq: 1
  gradient_steps: 1
  policy_kwargs:
    net_arch: [256, 256]
td3:
  n_envs: 1
  buffer_size: 300000
  learning_starts: 1000
  batch_size: 256
  learning_rate: 0.001
  gamma: 0.99
  train_freq: 1
  gradient_steps: 1
  action_noise: {type: normal, sigma: 0.1}   # exploration, std in the agent's [-1, 1] action units
  policy_kwargs:
    net_arch: [256, 256]
