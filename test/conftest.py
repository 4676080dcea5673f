"""Test isolation: every test process gets its own ROS domain and localhost-only discovery."""

from __future__ import annotations

import os

# Set before anything imports rclpy. Domain IDs 0..101 are valid; derive one from the pid so
# parallel pytest processes (and CI next to a developer's session) never hear each other.
os.environ['ROS_DOMAIN_ID'] = os.environ.get('UOSC_TEST_DOMAIN_ID', str(1 + os.getpid() % 100))
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp')
