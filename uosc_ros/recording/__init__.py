"""MCAP recordings with ROS 2 message schemas, ROS-free (no rclpy).

- :mod:`uosc_ros.recording.msgdefs`: ``ros2msg`` schema text from the installed ``.msg`` files;
- :mod:`uosc_ros.recording.mcap_writer`: :class:`McapRecording` (CDR bytes or messages,
  flushed chunks, size splits), used by the recorder node and the offline runner;
- :mod:`uosc_ros.recording.mcap_read`: read any recording back (also a cut one), repair it;
- :mod:`uosc_ros.recording.samples`: the nodes' messages built from arrays (offline runner);
- :mod:`uosc_ros.recording.topics`: the default topics and topic patterns.
"""
