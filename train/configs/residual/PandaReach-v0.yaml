# A residual policy on SafeJoints/PandaReach-v0 (pass with --config): the policy's acceleration action,
# times 0.25, is added to the PD law on the clipped target (envs.ReachPD; kp = 16 1/s², kd = 2 sqrt(kp): the
# best gain of benchmarks.safety.reach_reference on this env). At a zero action the agent is that
# controller; training learns a correction of at most a quarter of ddq_max (with the full scale, 1, PPO's
# exploration noise moved the learned law further from the PD law: docs/results.md, residual policies).
residual:
  kp: 16
  scale: 0.25
