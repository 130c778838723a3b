# Pusher-v5 has no velocity or acceleration limits of its own: dq_max (rad/s) is set here, and
# ddq_max is estimated from the motors (safe_joints.estimate_ddq_max). dt = 0.05 s, 100-step
# episodes. Native-action mode: --action native.
# When a finger hits the table, the contact stops it within one 10 ms substep with forces far
# beyond the ±2 N·m motors, and the impact can leave a light joint (the rolls, the wrist) faster
# than it went: up to 2.9 times the bound on the joints' velocities, over the contact states of
# `python -m benchmarks.safety.impact_margin` (3 seeds x 20k steps of random controls; the largest factor
# is the wrist roll's; docs/theory.md, "How large a velocity margin an impact needs").
# velocity_margin = (1 - 1/2.9) dq_max, rounded up, keeps every joint within dq_max after any of
# those impacts: the bounds hold |dq| <= 0.34. With 0.5 a 1M-step sweep cell had 115 violating
# substeps, with 0.66 none (docs/results.md).
# position_margin: per joint, the extra braking room after any of those impacts, at any velocity the
# joint entered with (a throw from rest included), with ddq_max - wbar left to brake (wbar = 0.33
# ddq_max; ImpactMargin.position_margin over the sampled impact rows, the three seeds of
# benchmarks/safety/impact_margin.py, rounded up to the mrad; docs/theory.md, "How large a position
# margin an impact needs"). The one-seed heuristic before gave [0.39, 0.113, 0.205, 0.292, 0.203,
# 0.168, 0.303]; a uniform 0.1 rad before that: a 1M-step sweep cell (full acceleration, adversarial
# disturbance) had 170 violating substeps with 0.1, 28 with the heuristic's; PPO: 0 violations with
# both (docs/results.md). Per-joint velocity scales would let the shoulder pan move at 0.93 dq_max
# (margin 0.07) for a 0.99 rad position margin; its ddq_max of 0.1 rad/s² keeps it slow anyway, so
# the config keeps the one scale.
# Violations are still counted against the nominal limits (jnt_range and dq_max). With 0.5 rad/s
# (measured, not derived) the callback recorder had 3 / 15 violating substeps in 20k steps and
# PPO 0 (docs/results.md).
timesteps: 1000000
wrapper:
  dq_max: 1.0
  # rad, actuator order: shoulder pan, lift, upper-arm roll, elbow, forearm roll, wrist flex, wrist roll
  position_margin: [0.391, 0.134, 0.212, 0.295, 0.218, 0.185, 0.303]
  velocity_margin: 0.66  # rad/s: benchmarks/safety/impact_margin.py's 0.656, rounded up
ppo:
  n_steps: 500
  batch_size: 100
