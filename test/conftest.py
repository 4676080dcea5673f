"""Test isolation: every test process gets its own ROS domain and localhost-only discovery."""

from __future__ import annotations

import os

from uosc_ros.nodes.processes import claim_domain_id

# Set before anything imports rclpy. The ID is claimed with a lock file held for the life of
# this process (uosc_ros.nodes.processes.claim_domain_id), so parallel pytest processes,
# benchmarks and a developer's demo never share a domain.
os.environ['ROS_DOMAIN_ID'] = os.environ.get('UOSC_TEST_DOMAIN_ID') or str(claim_domain_id())
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp')
