"""ROS-free hardware emulator of the arm on pybullet: torque in, encoders out, faults on demand.

The emulator stands in for the real COMAN+ arm of the paper's experiments (section 3.2):
it applies joint torques, one physics step of ``dt`` at a time, the way the robot's drives
would, with the things a real arm adds and a controller has to live with:

* torque saturation at the URDF effort limits, reported in the measured effort;
* joint failures (section 2: an un-actuated joint), which apply exactly zero torque and
  swing freely (the fault mask uses the convention of ``Actuation``: 1.0 = un-actuated);
* hard joint stops at the URDF position limits (pybullet's joint-limit constraints);
* a command watchdog that engages brakes when the controller stops sending;
* optional model mismatch (masses, viscous and Coulomb joint friction, encoder noise).

Physics: pybullet in DIRECT mode, one client per instance, fixed base, inertia from the
file, all default damping removed and default velocity motors disabled, so that with no
limit active one step is exactly semi-implicit Euler on the rigid-body dynamics of eq. 1:
``v⁺ = v + dt·q̈(q, v, τ)``, ``q⁺ = q + dt·v⁺`` (the tests check q̈ against Pinocchio's ABA).

Nothing in here imports rclpy; ``uosc_ros.nodes.emulator_node`` wraps it for ROS. Modules:
:mod:`~uosc_ros.emulator.config` (settings, model mismatch, parameter files),
:mod:`~uosc_ros.emulator.measurement` (what the sensors report) and
:mod:`~uosc_ros.emulator.arm` (the arm).
"""
