# The comparison of issue 8 (uosc-experiments compare --out docs/compare): eq. 16, the
# paper's QP, the dynamics QP and TSID on the same emulated arm (perfect model, 1 kHz).
# Not a runner scenario file: `rows` x `cases`, read by uosc_ros.experiments.compare.
name: compare
title: eq. 16, the paper's QP, the dynamics QP and TSID after a joint failure
description: >
  Every row drives the same pybullet COMAN+ arm (perfect model, no noise) through every
  case. Regulation cases hold the start point; a joint fails at t = 0.3 s and the run goes
  on 1.5 s. The tracking case draws the 3 s triangle of Fig. 5 with ShP failed at t = 0.
dt: 0.001                      # [s]
controller:                    # ControllerConfig overrides shared by the core rows (and the
  osc:                         # gains given to TSID)
    kp: 400.0                  # [1/s^2] eq. 11
    kv: 40.0                   # [1/s]
    kvj: 40.0                  # [1/s] acceleration-level null-space damping
    kpj: 0.0                   # [1/s^2]
start_margin: 0.1              # [rad] every start posture keeps this far from each joint limit
reference: qp                  # the paper's QP row the targets compare with
candidate: dynamics_qp         # the row the targets are about
peer: tsid
targets:
  rms_ratio: 2.0               # mean RMS of the reference / mean RMS of the candidate >= this
  p99_us: 150.0                # [us] candidate's compute time p99 in every case
rows:
  - label: osc
    mode: osc
    note: eq. 16 with the reference of eq. 11
  - label: qp
    mode: qp
    controller: {task_qp: {h_a: [100.0, 100.0, 100.0], h_u: [100.0, 100.0, 100.0]}}
    note: eq. 28-31 with H_a = H_u = diag(100, 100, 100), the paper's best regulation weighting (Fig. 7)
  - label: qp-fig5
    mode: qp
    controller: {task_qp: {h_a: [1.0, 100.0, 100.0], h_u: [1.0, 100.0, 100.0]}}
    note: eq. 28-31 with H_a = H_u = diag(1, 100, 100), the weighting of Fig. 5 (config default)
  - label: dynamics_qp
    mode: dynamics_qp
    controller: {dynamics_qp: {task_weight: [100.0, 100.0, 100.0]}, fault_plan: {enabled: true, kind: plan}}
    note: one QP over joint accelerations, H = diag(100, 100, 100) as the reference QP, tracking the fault plan (Crocoddyl, 1.5 s, solved at the failure)
  - label: dynamics_qp-1step
    mode: dynamics_qp
    controller: {dynamics_qp: {task_weight: [100.0, 100.0, 100.0]}, fault_plan: {enabled: false}}
    note: the same QP alone (no fault plan), posture weight 1e-4
  - label: tsid
    mode: tsid
    tsid: {posture_weight: 1.0e-5, bounds: posvelacc}
    note: TSID 1.7.1 (peer process), failed joint as actuation bounds [0, 0], joint bounds on actuated joints
# Start postures in the order RShSag RShLat RShYaw RElbj RForearmPlate RWrj1 RWrj2 [rad].
# RShSag is set about 0.15 rad from the angle at which its gravity torque vanishes for the
# other joints' angles (the documented q0 is 0.155 rad from it), except where noted.
cases:
  - name: reg-q0
    group: regulation
    note: the documented start posture (paper-notes); hand at (0.14, -0.31, 0.73) m
    start_q: [0.56, -0.2, 0.0, -1.0, 0.0, 0.0, 0.0]
    failure: {joint: ShP, time: 0.3}
    after: 1.5
  - name: reg-abducted
    group: regulation
    note: shoulder abducted (RShLat -0.5); equilibrium RShSag 0.427
    start_q: [0.58, -0.5, 0.0, -1.0, 0.0, 0.0, 0.0]
    failure: {joint: ShP, time: 0.3}
    after: 1.5
  - name: reg-raised
    group: regulation
    note: hand raised to z = 1.07 m, yaw -0.5, elbow -1.5; equilibrium RShSag 0.733
    start_q: [0.88, -0.8, -0.5, -1.5, 0.0, 0.0, 0.0]
    failure: {joint: ShP, time: 0.3}
    after: 1.5
  - name: reg-wrist
    group: regulation
    note: forearm and wrist turned (-0.8, 0.5), hand out at y = -0.51 m; equilibrium RShSag 0.399
    start_q: [0.55, -0.6, -0.4, -1.0, -0.8, 0.5, 0.0]
    failure: {joint: ShP, time: 0.3}
    after: 1.5
  - name: reg-wide
    group: regulation
    note: shoulder far abducted (RShLat -1.2), wrist turned; equilibrium RShSag 0.799
    start_q: [0.95, -1.2, 0.0, -1.2, 0.5, 0.0, -0.5]
    failure: {joint: ShP, time: 0.3}
    after: 1.5
  - name: reg-yawed
    group: regulation
    note: harder, shoulder yawed +0.6 with the wrist turned, RShSag 0.145 below its equilibrium 0.395
    start_q: [0.25, -0.5, 0.6, -1.2, 0.6, -0.4, 0.5]
    failure: {joint: ShP, time: 0.3}
    after: 1.5
  - name: reg-bent
    group: regulation
    note: harder, elbow -1.4, wrist pitched 0.6, RShSag 0.148 below its equilibrium 0.468
    start_q: [0.32, -0.4, 0.3, -1.4, 0.0, 0.6, 0.0]
    failure: {joint: ShP, time: 0.3}
    after: 1.5
  - name: fail-ShR
    group: failure
    note: shoulder roll (RShLat) fails; its stop at 0 rad is 0.2 rad away
    start_q: [0.56, -0.2, 0.0, -1.0, 0.0, 0.0, 0.0]
    failure: {joint: ShR, time: 0.3}
    after: 1.5
  - name: fail-ShY
    group: failure
    note: shoulder yaw (RShYaw) fails
    start_q: [0.56, -0.2, 0.0, -1.0, 0.0, 0.0, 0.0]
    failure: {joint: ShY, time: 0.3}
    after: 1.5
  - name: triangle
    group: tracking
    note: the 3 s triangle of Fig. 5 (side 0.1 m, y-z plane), ShP failed at t = 0
    start_q: [0.56, -0.2, 0.0, -1.0, 0.0, 0.0, 0.0]
    failure: {joint: ShP, time: 0.0}
    after: 3.0
    trajectory: {kind: triangle, side: 0.1, duration: 3.0, t_start: 0.0}
