# Triangle tracking in the y-z plane with and without the QP (paper §4.2.2, Fig. 5 and 6).
name: tracking
title: Triangle tracking without (eq. 16) and with the QP (eq. 28-31), ShP failed at t = 0
figure: Fig. 5, 6
plot: tracking
description: >
  The shoulder pitch fails at t = 0 as the 3 s triangle (side 0.1 m, y-z plane, cubic
  spline) starts; eq. 16 alone ('osc') against the QP-amended reference ('qp') with
  H_a = H_u = diag(1, 100, 100).
start_q: [0.56, -0.2, 0.0, -1.0, 0.0, 0.0, 0.0]
failure:
  joint: ShP
  time: 0.0
duration: 3.5
dt: 0.001
controller:
  osc: {kp: 400.0, kv: 40.0, kvj: 40.0}
  task_qp: {h_a: [1.0, 100.0, 100.0], h_u: [1.0, 100.0, 100.0]}
trajectory:
  kind: triangle
  side: 0.1
  duration: 3.0
  t_start: 0.0
runs:
  - label: osc
    mode: osc
  - label: qp
    mode: qp
mismatch_default: both        # §4.2 ran on the real robot: also with a wrong model
mismatch:
  mass_scale_spread: 0.1
  joint_friction: 0.2
  joint_damping: 0.05
  encoder_noise: 1.0e-4       # [rad]
  velocity_noise: 0.01        # [rad/s]
  seed: 0
metrics_window: 1.3
