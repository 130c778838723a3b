# Fallback training settings for an env without its own file; every key is documented in
# train/config.py (TrainConfig). Per-env files (<env name>.yaml) override these key by key,
# command-line flags override both.
n_envs: 4
timesteps: 300000
checkpoint_every: 50000
ppo:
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
