# The recovery grid of config/scenarios/recovery.yaml with one more row, 'unlimited': the
# default recovery with 10x its iterations (fault_plan.iterations 2000, replan_iterations 30),
# run with --timing fixed --latency 0 --announce-delay 0 (every plan on the tick it is asked
# for, the failure told on its tick): what the recovery gives without compute or delays.
# docs/recovery.md section 15.
name: recovery
title: recovery after a single-joint failure (issue 14)
description: 'The arm rests at its start posture and holds the hand at its start point;
  a joint fails at t = 0.3 s and the run goes on 3 s (pybullet COMAN+ arm, perfect
  model, 1 kHz). The triangle cases draw the 3 s triangle of Fig. 5 from q0 with a
  joint failing at 1.5 s.

  '
dt: 0.001
after: 3.0
fail_time: 0.3
controller:
  osc:
    kp: 400.0
    kv: 40.0
    kvj: 40.0
    kpj: 0.0
start_margin: 0.1
reference: qp
candidate: recovery
peer: tsid
rows:
- label: osc
  mode: osc
  note: eq. 16 with the reference of eq. 11
- label: qp
  mode: qp
  controller:
    task_qp:
      h_a:
      - 100.0
      - 100.0
      - 100.0
      h_u:
      - 100.0
      - 100.0
      - 100.0
  note: the paper's QP (eq. 28-31), H_a = H_u = diag(100, 100, 100)
- label: dynamics_qp
  mode: dynamics_qp
  controller:
    dynamics_qp:
      task_weight:
      - 100.0
      - 100.0
      - 100.0
    fault_plan:
      enabled: true
      kind: plan
  note: the dynamics QP tracking today's fault plan (1.5 s, solved at the failure,
    kept if rollouts predict it helps)
- label: dynamics_qp-1step
  mode: dynamics_qp
  controller:
    dynamics_qp:
      task_weight:
      - 100.0
      - 100.0
      - 100.0
    fault_plan:
      enabled: false
  note: the same QP alone
- label: recovery
  mode: dynamics_qp
  controller:
    dynamics_qp:
      task_weight:
      - 100.0
      - 100.0
      - 100.0
    fault_plan:
      enabled: true
      kind: recovery
  note: the recovery (plan to a reachable equilibrium, re-planned every 0.1 s, tracked
    through its gains)
- label: tsid
  mode: tsid
  tsid:
    posture_weight: 1.0e-05
    bounds: posvelacc
  note: TSID (peer process), failed joint as actuation bounds [0, 0]
- label: unlimited
  mode: dynamics_qp
  controller:
    dynamics_qp:
      task_weight:
      - 100.0
      - 100.0
      - 100.0
    fault_plan:
      enabled: true
      kind: recovery
      iterations: 2000
      replan_iterations: 30
  note: the recovery, 10x the iterations, plans arriving on the tick they are asked
    for
postures:
  q0:
  - 0.56
  - -0.2
  - 0.0
  - -1.0
  - 0.0
  - 0.0
  - 0.0
  abducted:
  - 0.58
  - -0.5
  - 0.0
  - -1.0
  - 0.0
  - 0.0
  - 0.0
  raised:
  - 0.88
  - -0.8
  - -0.5
  - -1.5
  - 0.0
  - 0.0
  - 0.0
  wrist:
  - 0.55
  - -0.6
  - -0.4
  - -1.0
  - -0.8
  - 0.5
  - 0.0
  wide:
  - 0.95
  - -1.2
  - 0.0
  - -1.2
  - 0.5
  - 0.0
  - -0.5
  yawed:
  - 0.25
  - -0.5
  - 0.6
  - -1.2
  - 0.6
  - -0.4
  - 0.5
joints:
- RShSag
- RShLat
- RShYaw
- RElbj
- RForearmPlate
- RWrj1
- RWrj2
cases:
- name: triangle-RShSag
  group: tracking
  note: the triangle of Fig. 5 from q0, RShSag failing mid-way
  start_q:
  - 0.56
  - -0.2
  - 0.0
  - -1.0
  - 0.0
  - 0.0
  - 0.0
  failure:
    joint: RShSag
    time: 1.5
  trajectory:
    kind: triangle
    side: 0.1
    duration: 3.0
    t_start: 0.0
- name: triangle-RElbj
  group: tracking
  note: the triangle of Fig. 5 from q0, RElbj failing mid-way
  start_q:
  - 0.56
  - -0.2
  - 0.0
  - -1.0
  - 0.0
  - 0.0
  - 0.0
  failure:
    joint: RElbj
    time: 1.5
  trajectory:
    kind: triangle
    side: 0.1
    duration: 3.0
    t_start: 0.0
- name: q0-RElbj+RWrj1
  group: failure
  note: elbow and wrist pitch failing together at q0
  start_q:
  - 0.56
  - -0.2
  - 0.0
  - -1.0
  - 0.0
  - 0.0
  - 0.0
  failure:
    joints:
    - RElbj
    - RWrj1
    time: 0.3
- name: q0-RShYaw+RWrj1
  group: failure
  note: shoulder yaw and wrist pitch failing together at q0
  start_q:
  - 0.56
  - -0.2
  - 0.0
  - -1.0
  - 0.0
  - 0.0
  - 0.0
  failure:
    joints:
    - RShYaw
    - RWrj1
    time: 0.3
- name: abducted-RForearmPlate+RWrj2
  group: failure
  note: forearm yaw and wrist yaw failing together at the abducted posture
  start_q:
  - 0.58
  - -0.5
  - 0.0
  - -1.0
  - 0.0
  - 0.0
  - 0.0
  failure:
    joints:
    - RForearmPlate
    - RWrj2
    time: 0.3
robots:
  panda:
    postures:
      panda:
      - 0.0
      - -0.3
      - 0.0
      - -2.2
      - 0.0
      - 2.0
      - 0.8
    joints:
    - panda_joint1
    - panda_joint2
    - panda_joint3
    - panda_joint4
    - panda_joint5
    - panda_joint6
    - panda_joint7
