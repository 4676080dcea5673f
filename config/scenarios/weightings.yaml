# QP regulation with four weightings H_a = H_u (paper §4.2.3, Fig. 7).
name: weightings
title: QP regulation after the ShP failure with four weightings
figure: Fig. 7
plot: weightings
description: >
  The shoulder pitch fails at t = 0 while the QP controller (eq. 28-31) holds the start
  point; H_a = H_u = diag(100, 100, 100), diag(1, 100, 100), diag(100, 1, 100) and
  diag(100, 100, 1).
start_q: [0.56, -0.2, 0.0, -1.0, 0.0, 0.0, 0.0]
failure:
  joint: ShP
  time: 0.0
duration: 2.0
dt: 0.001
controller:
  osc: {kp: 400.0, kv: 40.0, kvj: 40.0}
runs:
  - label: w100-100-100
    mode: qp
    controller: {task_qp: {h_a: [100.0, 100.0, 100.0], h_u: [100.0, 100.0, 100.0]}}
  - label: w1-100-100
    mode: qp
    controller: {task_qp: {h_a: [1.0, 100.0, 100.0], h_u: [1.0, 100.0, 100.0]}}
  - label: w100-1-100
    mode: qp
    controller: {task_qp: {h_a: [100.0, 1.0, 100.0], h_u: [100.0, 1.0, 100.0]}}
  - label: w100-100-1
    mode: qp
    controller: {task_qp: {h_a: [100.0, 100.0, 1.0], h_u: [100.0, 100.0, 1.0]}}
mismatch_default: both
mismatch:
  mass_scale_spread: 0.1
  joint_friction: 0.2
  joint_damping: 0.05
  encoder_noise: 1.0e-4       # [rad]
  velocity_noise: 0.01        # [rad/s]
  seed: 0
metrics_window: 1.3
