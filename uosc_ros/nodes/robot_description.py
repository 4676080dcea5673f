"""Publish the URDF on ``robot_description`` as robot_state_publisher does.

std_msgs/String, reliable, transient local, depth 1: published once, and every subscriber
that joins later (RViz, Foxglove, the recorder) still gets it. The name is relative, like
robot_state_publisher's, so it is ``/robot_description`` in the root namespace.
"""

from __future__ import annotations

from pathlib import Path

from rclpy.node import Node
from rclpy.publisher import Publisher
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import String

TOPIC = 'robot_description'


def robot_description_qos() -> QoSProfile:
    """Reliable, transient local, keep last 1 (robot_state_publisher's profile)."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=1,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL,
    )


def publish_robot_description(node: Node, urdf: str | Path) -> Publisher:
    """Publish the URDF ``urdf`` (its text, or the path of the file) once, latched.

    Keep the returned publisher alive for as long as late joiners should get the text.

    :raises ValueError: the text does not look like a URDF (no ``<robot``).
    """
    text = Path(urdf).read_text() if isinstance(urdf, Path) else urdf
    if '<robot' not in text:
        raise ValueError('robot_description: not a URDF (no <robot> element)')
    publisher = node.create_publisher(String, TOPIC, robot_description_qos())
    publisher.publish(String(data=text))
    return publisher
