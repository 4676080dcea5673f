# Failures while moving (issue 21): the Fig. 5 triangle (3 s, 10 cm) from two start postures,
# one joint failing at several times along it, 3 s after the failure; the rows of
# recovery.yaml. Not a runner scenario file: read by `uosc-experiments recovery --spec
# config/scenarios/recovery-moving.yaml` (docs/recovery.md § 10).
name: recovery-moving
title: recovery after a single-joint failure while moving (issue 21)
description: The arm draws the 3 s triangle of Fig. 5 from rest at its start posture; one joint fails
  part-way through it and the run goes on 3 s after the failure (pybullet COMAN+ arm, perfect model, 1
  kHz).
dt: 0.001
after: 3.0
fail_time: 0.3
controller:
  osc: {kp: 400.0, kv: 40.0, kvj: 40.0, kpj: 0.0}
start_margin: 0.1
reference: qp
candidate: recovery
peer: tsid
rows:
- {label: osc, mode: osc, note: eq. 16 with the reference of eq. 11}
- label: qp
  mode: qp
  controller:
    task_qp:
      h_a: [100.0, 100.0, 100.0]
      h_u: [100.0, 100.0, 100.0]
  note: the paper's QP (eq. 28-31), H_a = H_u = diag(100, 100, 100)
- label: dynamics_qp
  mode: dynamics_qp
  controller:
    dynamics_qp:
      task_weight: [100.0, 100.0, 100.0]
    fault_plan: {enabled: true, kind: plan}
  note: the dynamics QP tracking today's fault plan (1.5 s, solved at the failure, kept if rollouts predict
    it helps)
- label: dynamics_qp-1step
  mode: dynamics_qp
  controller:
    dynamics_qp:
      task_weight: [100.0, 100.0, 100.0]
    fault_plan: {enabled: false}
  note: the same QP alone
- label: recovery
  mode: dynamics_qp
  controller:
    dynamics_qp:
      task_weight: [100.0, 100.0, 100.0]
    fault_plan: {enabled: true, kind: recovery}
  note: the recovery (plan to a reachable equilibrium, re-planned every 0.1 s, tracked through its gains)
- label: tsid
  mode: tsid
  tsid: {posture_weight: 1.0e-05, bounds: posvelacc}
  note: TSID (peer process), failed joint as actuation bounds [0, 0]
postures: {}
joints: []
cases:
- name: tri-q0-RShSag-0.6
  group: tracking
  note: triangle from q0, RShSag failing at 0.6 s
  start_q: &id001 [0.56, -0.2, 0.0, -1.0, 0.0, 0.0, 0.0]
  failure: {joint: RShSag, time: 0.6}
  trajectory: {kind: triangle, side: 0.1, duration: 3.0, t_start: 0.0}
- name: tri-q0-RShSag-1.2
  group: tracking
  note: triangle from q0, RShSag failing at 1.2 s
  start_q: *id001
  failure: {joint: RShSag, time: 1.2}
  trajectory: {kind: triangle, side: 0.1, duration: 3.0, t_start: 0.0}
- name: tri-q0-RShSag-1.8
  group: tracking
  note: triangle from q0, RShSag failing at 1.8 s
  start_q: *id001
  failure: {joint: RShSag, time: 1.8}
  trajectory: {kind: triangle, side: 0.1, duration: 3.0, t_start: 0.0}
- name: tri-q0-RShSag-2.4
  group: tracking
  note: triangle from q0, RShSag failing at 2.4 s
  start_q: *id001
  failure: {joint: RShSag, time: 2.4}
  trajectory: {kind: triangle, side: 0.1, duration: 3.0, t_start: 0.0}
- name: tri-q0-RShLat-0.6
  group: tracking
  note: triangle from q0, RShLat failing at 0.6 s
  start_q: *id001
  failure: {joint: RShLat, time: 0.6}
  trajectory: {kind: triangle, side: 0.1, duration: 3.0, t_start: 0.0}
- name: tri-q0-RShLat-1.2
  group: tracking
  note: triangle from q0, RShLat failing at 1.2 s
  start_q: *id001
  failure: {joint: RShLat, time: 1.2}
  trajectory: {kind: triangle, side: 0.1, duration: 3.0, t_start: 0.0}
- name: tri-q0-RShLat-1.8
  group: tracking
  note: triangle from q0, RShLat failing at 1.8 s
  start_q: *id001
  failure: {joint: RShLat, time: 1.8}
  trajectory: {kind: triangle, side: 0.1, duration: 3.0, t_start: 0.0}
- name: tri-q0-RShLat-2.4
  group: tracking
  note: triangle from q0, RShLat failing at 2.4 s
  start_q: *id001
  failure: {joint: RShLat, time: 2.4}
  trajectory: {kind: triangle, side: 0.1, duration: 3.0, t_start: 0.0}
- name: tri-q0-RShYaw-0.6
  group: tracking
  note: triangle from q0, RShYaw failing at 0.6 s
  start_q: *id001
  failure: {joint: RShYaw, time: 0.6}
  trajectory: {kind: triangle, side: 0.1, duration: 3.0, t_start: 0.0}
- name: tri-q0-RShYaw-1.2
  group: tracking
  note: triangle from q0, RShYaw failing at 1.2 s
  start_q: *id001
  failure: {joint: RShYaw, time: 1.2}
  trajectory: {kind: triangle, side: 0.1, duration: 3.0, t_start: 0.0}
- name: tri-q0-RShYaw-1.8
  group: tracking
  note: triangle from q0, RShYaw failing at 1.8 s
  start_q: *id001
  failure: {joint: RShYaw, time: 1.8}
  trajectory: {kind: triangle, side: 0.1, duration: 3.0, t_start: 0.0}
- name: tri-q0-RShYaw-2.4
  group: tracking
  note: triangle from q0, RShYaw failing at 2.4 s
  start_q: *id001
  failure: {joint: RShYaw, time: 2.4}
  trajectory: {kind: triangle, side: 0.1, duration: 3.0, t_start: 0.0}
- name: tri-q0-RElbj-0.6
  group: tracking
  note: triangle from q0, RElbj failing at 0.6 s
  start_q: *id001
  failure: {joint: RElbj, time: 0.6}
  trajectory: {kind: triangle, side: 0.1, duration: 3.0, t_start: 0.0}
- name: tri-q0-RElbj-1.2
  group: tracking
  note: triangle from q0, RElbj failing at 1.2 s
  start_q: *id001
  failure: {joint: RElbj, time: 1.2}
  trajectory: {kind: triangle, side: 0.1, duration: 3.0, t_start: 0.0}
- name: tri-q0-RElbj-1.8
  group: tracking
  note: triangle from q0, RElbj failing at 1.8 s
  start_q: *id001
  failure: {joint: RElbj, time: 1.8}
  trajectory: {kind: triangle, side: 0.1, duration: 3.0, t_start: 0.0}
- name: tri-q0-RElbj-2.4
  group: tracking
  note: triangle from q0, RElbj failing at 2.4 s
  start_q: *id001
  failure: {joint: RElbj, time: 2.4}
  trajectory: {kind: triangle, side: 0.1, duration: 3.0, t_start: 0.0}
- name: tri-q0-RForearmPlate-0.6
  group: tracking
  note: triangle from q0, RForearmPlate failing at 0.6 s
  start_q: *id001
  failure: {joint: RForearmPlate, time: 0.6}
  trajectory: {kind: triangle, side: 0.1, duration: 3.0, t_start: 0.0}
- name: tri-q0-RForearmPlate-1.2
  group: tracking
  note: triangle from q0, RForearmPlate failing at 1.2 s
  start_q: *id001
  failure: {joint: RForearmPlate, time: 1.2}
  trajectory: {kind: triangle, side: 0.1, duration: 3.0, t_start: 0.0}
- name: tri-q0-RForearmPlate-1.8
  group: tracking
  note: triangle from q0, RForearmPlate failing at 1.8 s
  start_q: *id001
  failure: {joint: RForearmPlate, time: 1.8}
  trajectory: {kind: triangle, side: 0.1, duration: 3.0, t_start: 0.0}
- name: tri-q0-RForearmPlate-2.4
  group: tracking
  note: triangle from q0, RForearmPlate failing at 2.4 s
  start_q: *id001
  failure: {joint: RForearmPlate, time: 2.4}
  trajectory: {kind: triangle, side: 0.1, duration: 3.0, t_start: 0.0}
- name: tri-q0-RWrj1-0.6
  group: tracking
  note: triangle from q0, RWrj1 failing at 0.6 s
  start_q: *id001
  failure: {joint: RWrj1, time: 0.6}
  trajectory: {kind: triangle, side: 0.1, duration: 3.0, t_start: 0.0}
- name: tri-q0-RWrj1-1.2
  group: tracking
  note: triangle from q0, RWrj1 failing at 1.2 s
  start_q: *id001
  failure: {joint: RWrj1, time: 1.2}
  trajectory: {kind: triangle, side: 0.1, duration: 3.0, t_start: 0.0}
- name: tri-q0-RWrj1-1.8
  group: tracking
  note: triangle from q0, RWrj1 failing at 1.8 s
  start_q: *id001
  failure: {joint: RWrj1, time: 1.8}
  trajectory: {kind: triangle, side: 0.1, duration: 3.0, t_start: 0.0}
- name: tri-q0-RWrj1-2.4
  group: tracking
  note: triangle from q0, RWrj1 failing at 2.4 s
  start_q: *id001
  failure: {joint: RWrj1, time: 2.4}
  trajectory: {kind: triangle, side: 0.1, duration: 3.0, t_start: 0.0}
- name: tri-q0-RWrj2-0.6
  group: tracking
  note: triangle from q0, RWrj2 failing at 0.6 s
  start_q: *id001
  failure: {joint: RWrj2, time: 0.6}
  trajectory: {kind: triangle, side: 0.1, duration: 3.0, t_start: 0.0}
- name: tri-q0-RWrj2-1.2
  group: tracking
  note: triangle from q0, RWrj2 failing at 1.2 s
  start_q: *id001
  failure: {joint: RWrj2, time: 1.2}
  trajectory: {kind: triangle, side: 0.1, duration: 3.0, t_start: 0.0}
- name: tri-q0-RWrj2-1.8
  group: tracking
  note: triangle from q0, RWrj2 failing at 1.8 s
  start_q: *id001
  failure: {joint: RWrj2, time: 1.8}
  trajectory: {kind: triangle, side: 0.1, duration: 3.0, t_start: 0.0}
- name: tri-q0-RWrj2-2.4
  group: tracking
  note: triangle from q0, RWrj2 failing at 2.4 s
  start_q: *id001
  failure: {joint: RWrj2, time: 2.4}
  trajectory: {kind: triangle, side: 0.1, duration: 3.0, t_start: 0.0}
- name: tri-raised-RShSag-0.9
  group: tracking
  note: triangle from raised, RShSag failing at 0.9 s
  start_q: &id002 [0.88, -0.8, -0.5, -1.5, 0.0, 0.0, 0.0]
  failure: {joint: RShSag, time: 0.9}
  trajectory: {kind: triangle, side: 0.1, duration: 3.0, t_start: 0.0}
- name: tri-raised-RShSag-2.1
  group: tracking
  note: triangle from raised, RShSag failing at 2.1 s
  start_q: *id002
  failure: {joint: RShSag, time: 2.1}
  trajectory: {kind: triangle, side: 0.1, duration: 3.0, t_start: 0.0}
- name: tri-raised-RElbj-0.9
  group: tracking
  note: triangle from raised, RElbj failing at 0.9 s
  start_q: *id002
  failure: {joint: RElbj, time: 0.9}
  trajectory: {kind: triangle, side: 0.1, duration: 3.0, t_start: 0.0}
- name: tri-raised-RElbj-2.1
  group: tracking
  note: triangle from raised, RElbj failing at 2.1 s
  start_q: *id002
  failure: {joint: RElbj, time: 2.1}
  trajectory: {kind: triangle, side: 0.1, duration: 3.0, t_start: 0.0}
- name: tri-raised-RWrj1-0.9
  group: tracking
  note: triangle from raised, RWrj1 failing at 0.9 s
  start_q: *id002
  failure: {joint: RWrj1, time: 0.9}
  trajectory: {kind: triangle, side: 0.1, duration: 3.0, t_start: 0.0}
- name: tri-raised-RWrj1-2.1
  group: tracking
  note: triangle from raised, RWrj1 failing at 2.1 s
  start_q: *id002
  failure: {joint: RWrj1, time: 2.1}
  trajectory: {kind: triangle, side: 0.1, duration: 3.0, t_start: 0.0}
