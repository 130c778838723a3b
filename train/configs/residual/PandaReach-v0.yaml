# A residual policy on SafeJoints/PandaReach-v0 (pass with --config): the policy's acceleration action is
# added to the PD law on the clipped target (envs.ReachPD), kp = 16 1/s², kd = 2 sqrt(kp): the best gain of
# benchmarks.safety.reach_reference on this env (docs/results.md, PPO on PandaReach-v0). At a zero action the
# agent is that controller; training learns the correction.
residual:
  kp: 16
