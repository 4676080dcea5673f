# Parameters of the controller node (ros2 run uosc_ros controller --ros-args --params-file ...).
# The same file configures the offline core (uosc_ros.config.load_controller_config).
uosc_controller:
  ros__parameters:
    urdf: ''                 # empty: the packaged urdf/coman_plus_right_arm.urdf
    joints: [RShSag, RShLat, RShYaw, RElbj, RForearmPlate, RWrj1, RWrj2]
    ee_frame: RBall
    mode: osc                # gravity | osc | qp | dynamics_qp
    kp: 400.0                # [1/s^2] eq. 11 (paper: 400)
    kv: 40.0                 # [1/s]   eq. 11 (paper: 40)
    kvj: 40.0                # [1/s]   null-space joint damping, acceleration level (paper: 40)
    kpj: 0.0                 # [1/s^2] null-space posture stiffness (paper: none)
    # posture: [...]         # unset: the posture at start (ROS cannot type an empty list)
    rcond: 1.0e-6            # damping threshold of the n x n inverses
    qp_solver: proxsuite     # eq. 28-31: proxsuite, daqp, or any qpsolvers name (osqp, quadprog, clarabel, ...)
    h_a: [1.0, 100.0, 100.0] # eq. 28 weights diag(w_x, w_y, w_z) (paper Fig. 5)
    h_u: [1.0, 100.0, 100.0]
    x_dd_lower: [-100.0, -100.0, -100.0]  # [m/s^2] eq. 31
    x_dd_upper: [100.0, 100.0, 100.0]
    # torque_lower: [...]    # unset: -effort limits of the URDF [N m]
    # torque_upper: [...]    # unset: +effort limits of the URDF [N m]
    dynamics_qp_solver: daqp # dynamics_qp: the same choice of solvers
    limit_horizon: 0.05      # [s] dynamics_qp: joint-limit look-ahead
    velocity_horizon: 0.01   # [s] dynamics_qp: look-ahead of the velocity limits
    braking_acceleration: 30.0  # [rad/s^2] dynamics_qp: deceleration assumed near a joint limit
    slack_weight: 1.0e6      # dynamics_qp: weight of the limit slack
    passive_limit_weight: 1.0   # dynamics_qp: slack weight on a failed joint's position rows
    passive_speed_weight: 1000.0  # dynamics_qp: slack weight of a failed joint's speed cap
    passive_speed_fraction: 0.8   # dynamics_qp: cap = 0.8 x the speed the others can compensate
    regularisation: 1.0e-6   # dynamics_qp: weight on q_dd
    posture_weight: 1.0e-4   # dynamics_qp: weight of the null-space posture/damping task
    # dynamics_qp's reaction to a failure (uosc_ros.fault_plan): an optimal-control plan
    # (Crocoddyl box-FDDP over the horizon) tracked as the QP's posture task, kept only if
    # rollouts on the model predict it beats the QP alone by fault_plan_gain. The node
    # computes it in a worker process, ahead of time while the arm rests.
    fault_plan: true
    fault_plan_select: true
    fault_plan_gain: 0.8     # keep the plan if predicted RMS(plan) < 0.8 x RMS(QP alone)
    fault_plan_horizon: 1.5  # [s]
    fault_plan_dt: 0.01      # [s] step of the plan
    fault_plan_integrator: rk4  # rk4 | rk3 | rk2 | euler
    fault_plan_iterations: 200
    fault_plan_kp: 100.0     # [1/s^2] tracking of the plan's posture
    fault_plan_kd: 20.0      # [1/s]
    fault_plan_weight: 1.0e-2  # posture weight of the QP while the plan is tracked
