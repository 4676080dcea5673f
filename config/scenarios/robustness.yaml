# QP regulation after the ShP failure under random pushes at the hand (paper §4.2.3, Fig. 4c).
name: robustness
title: QP regulation after the ShP failure under random pushes
figure: Fig. 4c
plot: robustness
description: >
  The shoulder pitch fails at t = 0; the QP controller (H_a = H_u = diag(100, 100, 100))
  holds the start point while seeded random forces of 20-40 N push the hand for 0.2 s
  about once a second.
start_q: [0.56, -0.2, 0.0, -1.0, 0.0, 0.0, 0.0]
failure:
  joint: ShP
  time: 0.0
duration: 6.0
dt: 0.001
controller:
  osc: {kp: 400.0, kv: 40.0, kvj: 40.0}
  task_qp: {h_a: [100.0, 100.0, 100.0], h_u: [100.0, 100.0, 100.0]}
runs:
  - label: qp
    mode: qp
pushes:
  seed: 7
  magnitude: [20.0, 40.0]     # [N]
  duration: 0.2               # [s]
  period: 1.0                 # [s] mean interval
  jitter: 0.2                 # [s] uniform +- on the interval
  start: 1.0                  # [s] after the failure
  horizontal: false           # directions uniform on the sphere
mismatch_default: both
mismatch:
  mass_scale_spread: 0.1
  joint_friction: 0.2
  joint_damping: 0.05
  encoder_noise: 1.0e-4       # [rad]
  velocity_noise: 0.01        # [rad/s]
  seed: 0
metrics_window: 1.3
