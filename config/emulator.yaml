# Parameters of the hardware emulator node (ros2 run uosc_ros emulator --ros-args --params-file ...).
# The node takes its defaults from this file; uosc_ros.emulator.load_emulator_config reads the
# backend keys of the same file outside ROS. Lists must not be empty (ROS cannot type []).
arm_emulator:
  ros__parameters:
    clock_mode: realtime        # realtime: 1 kHz on the wall clock | lockstep: one step per command
    announce_faults: true       # false: failures happen but fault_mask stays all zero (a silent drive)
    node:                       # the ROS node itself
      executor: events          # events (rclpy's EventsExecutor) | single
      idle_publish_period: 0.1  # [s] lockstep: republish /joint_states while no command arrives
      fault_mask_period: 0.1    # [s] /fault_mask is also published on every change
      diagnostics_period: 0.5   # [s] /diagnostics
      realtime_priority: 80     # realtime mode: SCHED_FIFO of the physics thread (0: normal)
      realtime_cpu: -1          # CPU of the physics, executor and DDS receive threads (-1: any)
    urdf: ''                    # empty: the packaged urdf/coman_plus_right_arm.urdf
    joints: [RShSag, RShLat, RShYaw, RElbj, RForearmPlate, RWrj1, RWrj2]
    ee_link: RBall
    dt: 0.001                   # [s] physics step (the paper's robot runs at 1 kHz)
    gravity: 9.81               # [m/s^2] along -z of the world frame
    # [rad] start posture: the paper-notes posture near the passive-shoulder equilibrium.
    initial_q: [0.56, -0.2, 0.0, -1.0, 0.0, 0.0, 0.0]
    watchdog_steps: 20          # stale steps before the brakes engage (0: no watchdog)
    failed_torque_fraction: 0.0 # torque a failed joint still applies, x its command (0: free swing)
    # Model mismatch, all off by default.
    mass_scale_spread: 0.0      # link mass and inertia x U(1-s, 1+s)
    joint_damping: 0.0          # [N m s/rad] viscous, every joint
    joint_friction: 0.0         # [N m] Coulomb, every joint
    encoder_noise: 0.0          # [rad] position noise std
    velocity_noise: -1.0        # [rad/s] velocity noise std; negative: sqrt(2) encoder_noise / dt
    mismatch_seed: 0
