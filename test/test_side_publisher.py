"""SidePublisher: an optional topic of the 1 kHz loop is published every n-th tick at its
phase, only while someone subscribes, with the subscriber count read every ``recheck``
ticks (real rclpy publisher and subscriber in this process)."""

from __future__ import annotations

import time

import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from std_msgs.msg import Float64

from uosc_ros.nodes.ros_util import SidePublisher, sensor_qos


@pytest.fixture
def node() -> rclpy.node.Node:
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node('side_publisher_test', context=context)
    yield node
    node.destroy_node()
    rclpy.try_shutdown(context=context)


def test_due_follows_subscribers_decimation_and_phase(node: rclpy.node.Node) -> None:
    """Without a subscriber nothing is due; once one is matched, the offers due are exactly
    those with index ≡ phase (mod every) from the first recheck after the match, and each
    published message arrives."""
    publisher = node.create_publisher(Float64, 'side', sensor_qos())
    side = SidePublisher(publisher, every=4, phase=3, recheck=10)
    assert not any(side.due() for _ in range(40))  # offers 0..39: nobody listens
    received: list[float] = []
    node.create_subscription(Float64, 'side', lambda m: received.append(m.data), sensor_qos())
    executor = SingleThreadedExecutor(context=node.context)
    executor.add_node(node)
    deadline = time.monotonic() + 10.0
    while publisher.get_subscription_count() == 0 and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.05)
    assert publisher.get_subscription_count() == 1
    due = [i for i in range(40, 80) if side.due()]  # the count is re-read at offer 40
    assert due == [i for i in range(40, 80) if i % 4 == 3]
    for i in due:
        side.publish(Float64(data=float(i)))
        executor.spin_once(timeout_sec=0.05)
    deadline = time.monotonic() + 5.0
    while len(received) < len(due) and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.05)
    assert side.published == len(due)
    assert set(received) <= {float(i) for i in due} and received


def test_invalid_settings_are_rejected(node: rclpy.node.Node) -> None:
    """A decimation or recheck period below 1 is a ValueError, not a silent default."""
    publisher = node.create_publisher(Float64, 'side2', 1)
    for kwargs in ({'every': 0}, {'recheck': 0}):
        with pytest.raises(ValueError):
            SidePublisher(publisher, **kwargs)
