# Free swing after the ShP failure with bias compensation only (paper §3.2.2, Fig. 2).
name: free-swing
title: Free swing with Γ = SᵀS̄ᵀ(b̂ + ĝ) after the ShP failure
figure: Fig. 2
plot: free_swing
description: >
  Mode 'gravity': Γ = SᵀS̄ᵀ(b̂ + ĝ), i.e. eq. 16 with ẍ* = 0 and Γ_a,0 = 0, so ẍ_a = ẍ_u1 = 0
  and eq. 25 predicts ẍ = ẍ_u2 + J̇q̇. The shoulder pitch fails at t = 0.3 s and swings.
start_q: [0.56, -0.2, 0.0, -1.0, 0.0, 0.0, 0.0]
failure:
  joint: ShP
  time: 0.3
duration: 3.0
dt: 0.001
controller:
  mode: gravity
runs:
  - label: gravity
    mode: gravity
mismatch_default: 'off'
mismatch:
  mass_scale_spread: 0.1
  joint_friction: 0.2
  joint_damping: 0.05
  encoder_noise: 1.0e-4       # [rad]
  velocity_noise: 0.01        # [rad/s]
  seed: 0
snapshots: [0.0, 0.5, 0.8, 1.1, 1.4, 1.8, 2.4, 3.0]
metrics_window: 1.3
