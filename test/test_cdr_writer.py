"""uosc_ros.recording.cdr writes the bytes rclpy's own serialiser would: each message built
with the writer is read back by ``rclpy.serialization.deserialize_message`` into a message
equal to one built with the message classes (padding bytes are not compared: rclpy leaves
them uninitialised)."""

from __future__ import annotations

import numpy as np
from geometry_msgs.msg import PoseStamped
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import ColorRGBA, Float64MultiArray, String

from uosc_ros.recording.cdr import HEADER, CdrWriter


def test_joint_state() -> None:
    """Header (odd-length frame: alignment after a string), a string sequence (one of 4
    bytes, whose NUL alignment would not supply), float64 arrays of different lengths (one
    empty)."""
    w = CdrWriter()
    w.header(7 * 10**9 + 123, 'abc')
    names = ['RShSag', 'RElbj', 'x', 'RWrj']  # 'RWrj': 4 bytes, its NUL is no padding
    w.sequence(len(names))
    for n in names:
        w.string(n)
    q = np.array([0.1, -0.2, 0.3])
    for values in (q, np.array([1.5]), np.zeros(0)):
        w.sequence(len(values))
        if len(values):
            w.float64s(values)
    msg = deserialize_message(w.bytes(), JointState)
    ref = JointState(name=names, position=q.tolist(), velocity=[1.5], effort=[])
    ref.header.stamp.sec, ref.header.stamp.nanosec = 7, 123
    ref.header.frame_id = 'abc'
    assert msg == ref


def test_pose_string_array_and_colour() -> None:
    """PoseStamped (float64 after a string), String, Float64MultiArray (an empty layout),
    ColorRGBA (float32); the writer's output starts with the CDR_LE header, and each of
    its messages is as long as rclpy's (same alignment)."""
    w = CdrWriter()
    w.header(5, 'world')
    w.float64s((1.0, 2.0, 3.0, 0.0, 0.0, 0.6, 0.8))
    pose = deserialize_message(w.bytes(), PoseStamped)
    ref = PoseStamped()
    ref.header.stamp.nanosec, ref.header.frame_id = 5, 'world'
    ref.pose.position.x, ref.pose.position.y, ref.pose.position.z = 1.0, 2.0, 3.0
    ref.pose.orientation.x = ref.pose.orientation.y = 0.0
    ref.pose.orientation.z, ref.pose.orientation.w = 0.6, 0.8
    assert pose == ref and w.bytes().startswith(HEADER)
    assert len(w.bytes()) == len(serialize_message(ref))
    s = CdrWriter()
    s.string('päth ✓')
    assert deserialize_message(s.bytes(), String) == String(data='päth ✓')
    a = CdrWriter()
    a.sequence(0)  # layout.dim
    a.uint32(0)  # layout.data_offset
    a.sequence(2)
    a.float64s(np.array([-1.0, 2.5]))
    ref_a = Float64MultiArray(data=[-1.0, 2.5])
    assert deserialize_message(a.bytes(), Float64MultiArray) == ref_a
    assert len(a.bytes()) == len(serialize_message(ref_a))
    c = CdrWriter()
    c.float32s((0.25, 0.5, 0.75, 1.0))
    assert deserialize_message(c.bytes(), ColorRGBA) == ColorRGBA(r=0.25, g=0.5, b=0.75, a=1.0)
