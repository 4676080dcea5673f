"""The live 3-D view's content, without ROS: the arm's marker geometry from forward
kinematics (:mod:`~uosc_ros.visualization.markers`) and its serialised
``visualization_msgs/MarkerArray`` (:mod:`~uosc_ros.visualization.marker_cdr`), which the
controller node publishes and the offline runner records."""
