# Position regulation under eq. 16 after a shoulder-pitch failure (paper §3.2.3, Fig. 3).
# Copy this file to add an experiment; every key below is optional except name and runs.
name: regulation-unrecoverable
title: Regulation with eq. 16 from a posture that cannot recover
figure: Fig. 3
plot: regulation              # free_swing | regulation | tracking | weightings | robustness
description: >
  The arm holds its start point fully actuated; at t = 0.3 s the shoulder pitch (ShP =
  RShSag) loses actuation and eq. 16 regulates the hand to the same point with
  k_p = 400, k_v = 40 and acceleration-level null-space damping k_vj = 40.
# Start posture in the order RShSag RShLat RShYaw RElbj RForearmPlate RWrj1 RWrj2 [rad].
# Forearm far forward: no configuration near it has zero gravity torque on RShSag
# (paper-notes, Hazards): not recoverable by any controller tried. The counter-example.
start_q: [-0.5, -0.3, 0.0, -1.3, 0.0, 0.0, 0.0]
failure:
  joint: ShP                  # URDF or paper name (ShP, ShR, ShY); omit for no failure
  time: 0.3                   # [s]
duration: 2.5                 # [s] simulated
dt: 0.001                     # [s] control and physics step (1 kHz)
controller:                   # ControllerConfig overrides shared by the runs
  mode: osc
  osc:
    kp: 400.0                 # [1/s^2]
    kv: 40.0                  # [1/s]
    kvj: 40.0                 # [1/s] acceleration-level null-space damping
trajectory:
  kind: hold                  # hold | triangle (side [m], duration [s], t_start [s])
runs:
  - label: osc
    mode: osc
mismatch_default: 'off'       # off | on | both: a simulation with a perfect model (§3)
mismatch:                     # uosc_ros.emulator.ModelMismatch when mismatch is on
  mass_scale_spread: 0.1      # link masses scaled by U(0.9, 1.1)
  joint_friction: 0.2         # [N m] Coulomb friction
  joint_damping: 0.05         # [N m s/rad] viscous friction
  encoder_noise: 1.0e-4       # [rad] standard deviation
  velocity_noise: 0.01        # [rad/s] standard deviation (a filtered derivative;
                              # the raw 1 kHz difference would be 0.14 rad/s)
  seed: 0
snapshots: [0.0, 0.3, 0.5, 0.7, 1.0, 1.5, 2.5]   # [s] arm pictures
metrics_window: 1.3           # [s] after the failure, as in the paper
