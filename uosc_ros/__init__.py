"""uosc_ros: fault-tolerant operational space control of torque-controlled arms.

The ROS-free core (``model``, ``osc``, ``qp``, ``trajectory``, ``emulator``...) never imports
rclpy; the nodes under ``uosc_ros.nodes`` are thin adapters around it.
"""

__version__ = '0.1.0'
