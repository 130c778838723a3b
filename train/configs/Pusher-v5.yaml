# Pusher-v5 has no velocity or acceleration limits of its own: dq_max (rad/s) is set here, and
# ddq_max is estimated from the motors (safe_joints.estimate_ddq_max). dt = 0.05 s, 100-step
# episodes. Native-action mode: --action native.
# The arm can press on the table with forces far beyond the ±2 N·m motors. Measured without
# margins (benchmarks/wrapper_safety.py --no-margins), those contacts pushed only the four distal
# joints (elbow flex, forearm roll, wrist flex, wrist roll) past their limits; the margins keep the
# wrapper's bounds that far inside the nominal limits on those joints, so the contacts have room.
# Violations are still counted against the nominal limits (jnt_range and dq_max). This file is the
# one source of Pusher-v5's wrapper settings: train.safety_sweep and the benchmarks read it too.
timesteps: 1000000
wrapper:
  dq_max: 1.0
  position_margin: [0.0, 0.0, 0.0, 0.1, 0.1, 0.1, 0.1]   # rad, per joint in actuator order
  velocity_margin: [0.0, 0.0, 0.0, 0.5, 0.5, 0.5, 0.5]   # rad/s
ppo:
  n_steps: 500
  batch_size: 100
