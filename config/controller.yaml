# Parameters of the controller node (ros2 run uosc_ros controller --ros-args --params-file ...).
# The same file configures the offline core (uosc_ros.config.load_controller_config).
# Groups become dotted ROS parameter names: osc.kp, dynamics_qp.slack_weight, ...
uosc_controller:
  ros__parameters:
    urdf: ''                 # empty: the packaged urdf/coman_plus_right_arm.urdf
    joints: [RShSag, RShLat, RShYaw, RElbj, RForearmPlate, RWrj1, RWrj2]
    ee_frame: RBall
    mode: dynamics_qp        # gravity | osc (eq. 16) | qp (eq. 28-31) | dynamics_qp (docs/recovery.md)
    fault_source: both       # topic (fault_mask) | observer (detected) | both (the union)
    # torque_lower: [...]    # unset: -effort limits of the URDF [N m]
    # torque_upper: [...]    # unset: +effort limits of the URDF [N m]
    task:                    # the hand task (docs/pose-task.md)
      space: position        # position (3 rows, the paper) | pose (6 rows: and orientation)
      kp_orientation: 400.0  # [1/s^2] eq. 11 on log3(R_d R^T) (pose)
      kv_orientation: 40.0   # [1/s]
      # rows: [x, y, z, rx, ry]  # unset: all six rows of pose; a subset masks the others (docs/pose-task.md)
    osc:                     # eq. 11 and the null-space task
      kp: 400.0              # [1/s^2] (paper: 400)
      kv: 40.0               # [1/s]   (paper: 40)
      kvj: 40.0              # [1/s]   null-space joint damping, acceleration level (paper: 40)
      kpj: 0.0               # [1/s^2] null-space posture stiffness (paper: none)
      # posture: [...]       # unset: the posture at start (ROS cannot type an empty list)
      rcond: 1.0e-6          # damping threshold of the n x n inverses
    task_qp:                 # the paper's QP, eq. 28-31
      solver: proxsuite      # proxsuite, daqp, or any qpsolvers name (osqp, quadprog, clarabel, ...)
      h_a: [1.0, 100.0, 100.0]  # eq. 28 weights diag(w_x, w_y, w_z) (paper Fig. 5)
      h_u: [1.0, 100.0, 100.0]
      x_dd_lower: [-100.0, -100.0, -100.0]  # [m/s^2] eq. 31
      x_dd_upper: [100.0, 100.0, 100.0]
      h_orientation: [1.0, 1.0, 1.0]  # eq. 28 weights of the orientation rows (pose)
      angular_bound: 100.0   # [rad/s^2] eq. 31 on the orientation rows (pose)
    dynamics_qp:             # one QP over joint accelerations, beyond the paper
      solver: daqp           # the same choice of solvers
      task_weight: [100.0, 100.0, 100.0]  # diag(H) of the hand task
      orientation_weight: [10.0, 10.0, 10.0]  # diag(H) of the orientation rows (pose)
      limit_horizon: 0.05    # [s] joint-limit look-ahead
      velocity_horizon: 0.01 # [s] look-ahead of the velocity limits
      braking_acceleration: 30.0  # [rad/s^2] deceleration assumed near a joint limit
      slack_weight: 1.0e+6    # weight of the limit slack
      passive_limit_weight: 1.0   # slack weight on a failed joint's position rows
      passive_speed_weight: 1000.0  # slack weight of a failed joint's speed cap
      passive_speed_fraction: 0.8   # cap = 0.8 x the speed the others can compensate
      regularisation: 1.0e-6 # weight on q_dd
      posture_weight: 1.0e-4 # weight of the null-space posture/damping task
    # dynamics_qp's reaction to a failure (uosc_ros.reactions). recovery (the default): a
    # plan to a reachable static equilibrium (Crocoddyl box-FDDP over recovery_horizon),
    # tracked through its feedback gains and re-planned every replan_period; plan: one
    # plan over horizon tracked as the QP's posture task. Either is kept only if rollouts
    # on the model predict it beats the QP alone by fault_plan.gain. The node computes
    # them in a worker process, ahead of time while the arm rests.
    fault_plan:
      enabled: true
      # precompute: [...]    # unset: every joint's failure is planned ahead at rest
      kind: recovery         # recovery (a plan to a reachable equilibrium, re-planned) | plan
      recovery_horizon: 2.0  # [s] the recovery plan's horizon
      replan_period: 0.1     # [s] between two re-plans of a recovery
      replan_iterations: 3   # box-FDDP iterations of a re-plan
      unreachable_error: 0.05  # [m] e* above which a recovery holds the nearest equilibrium
      select: true
      gain: 0.8              # keep the plan if predicted RMS(plan) < 0.8 x RMS(QP alone)
      horizon: 1.5           # [s]
      dt: 0.01               # [s] step of the plan
      integrator: rk4        # rk4 | rk3 | rk2 | euler
      iterations: 200
      kp: 100.0              # [1/s^2] tracking of the plan's posture
      kd: 20.0               # [1/s]
      weight: 1.0e-2         # posture weight of the QP while the plan is tracked
      task_weight: 1.0e+4     # [1/m^2] the plan's hand-error weight
      limit_weight: 1.0e+5    # the plan's joint-limit barrier weight
      damping_weight: 1.0e-4 # [s^2/rad^2] the plan's joint-velocity weight
      torque_weight: 1.0e-7  # [1/(N m)^2] the plan's torque weight
      position_margin: 0.02  # [rad] the barrier's margin on actuated joints
      speed_fraction: 0.95   # the barrier's speed bound on actuated joints [x q_dot_max]
      passive_speed: 1000.0  # the barrier's speed bound on failed joints [x q_dot_max]
      passive_margin: 0.0    # [rad] the barrier's margin on failed joints (0: their stops)
    supervisor:              # input checks, staleness, latching, ramps
      stale_ticks: 20        # expected ticks without a good joint state before safe mode
      tick_period: 0.001     # [s] expected joint-state period
      torque_rate_limit: 1000.0  # [N m/s] slope of every transition ramp
      qp_fail_ticks: 20      # consecutive QP fallbacks that latch safe mode
      stats_window: 2000     # ticks of the loop statistics
    reference:
      triangle_side: 0.1     # [m] Fig. 5 triangle (~/start_triangle)
      triangle_duration: 3.0 # [s]
    detection:               # momentum observer and fault isolation (docs/fault-detection.md)
      observer_gain: 100.0   # [1/s] K of the momentum residual (K x tick_period <= 1)
      smoothing_gain: 100.0  # [1/s] the stage the isolation decides on
      threshold_floor: [0.4] # [N m] friction and unmodelled load, one or one per joint
      relative_threshold: 0.05  # x |smoothed command|: model error
      viscous_threshold: 0.1 # [N m s/rad] unmodelled viscous friction
      velocity_noise: 0.01   # [rad/s] expected velocity noise (std)
      noise_sigmas: 6.0      # noise standard deviations a residual must exceed
      persistence: 3         # ticks naming the same joint before it latches
      confirmation_excess: 2.0  # sum of (|residual|/threshold - 1) over those ticks before it latches
      min_evidence_rows: 5   # fewer evidence rows declare nothing (a hand force has 3 components)
      max_hand_force: 36.0   # [N] largest push at the hand explained as a push
      isolation_margin: 0.1  # a failure must fit better than a hand force by this
      isolation_lead: 0.5    # ...summed over ticks (minus the margin), before it is preferred
      combined_margin: 0.5   # 'force and failure' must fit better than the force alone by this
      min_separation: 0.2    # residual direction's distance from span(J^T) for 'force and failure'
      overload: 0.2          # a lost torque may exceed the command by this fraction
      limit_margin: 0.02     # [rad] joints this close to a limit are not evidence
      impact_hold: 0.08      # [s] no evidence at all after any joint arrives at a stop
      speed_limit_scale: 2.0 # no evidence while a joint is faster than this x its limit
      fraction_window: 64    # ticks of the delivered-fraction fit
      max_fraction: 0.5      # largest delivered fraction that still latches
      use_reported_effort: true  # pair a state with its message's effort (the torque in force)
      hand_load_time: 5.0    # [s] time constant of the steady hand load (payload) estimate; 0: none
      max_hand_load: 20.0    # [N] largest steady hand load the estimate may reach
    node:                    # the ROS node itself
      executor: events       # events (rclpy's EventsExecutor) | single
      staleness_period: 0.01 # [s] staleness poll (and safe-command) period
      diagnostics_period: 0.5  # [s] /diagnostics
      publish_terms_every: 1 # publish the eq. 25 terms every n-th tick
      residual_every: 10     # publish ~/momentum_residual every n-th tick (while subscribed)
      detected_mask_period: 0.1  # [s] ~/detected_fault_mask on change and at this period
      marker_period: 0.0333333333333  # [s] ~/markers (>= 1/30 s; built only while subscribed)
      hardware_id: ''        # hardware_id of /diagnostics; empty: the URDF's robot name
