"""Live 3-D view of the arm without TF: marker geometry from forward kinematics (ROS-free).

The nodes turn :class:`uosc_ros.visualization.markers.ArmScene` into
``visualization_msgs/MarkerArray`` (``uosc_ros.nodes.markers_msg``).
"""
