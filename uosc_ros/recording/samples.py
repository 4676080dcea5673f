"""Samples of the messages a run publishes, built from arrays without ROS (offline runner).

Each function returns a :class:`~uosc_ros.recording.mcap_writer.Sample` whose data is a
mapping of the message's fields, encoded by :class:`~uosc_ros.recording.mcap_writer.McapRecording`
with the installed message definitions, stamped (log time and header) with ``stamp_ns``: in
the offline runner the simulated time [ns], so a recording of a simulated run reads like a
live one (the same topics and types as the nodes publish).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

from uosc_ros.recording.mcap_writer import Sample

NS = 1_000_000_000


def header(stamp_ns: int, frame_id: str = '') -> dict[str, object]:
    """std_msgs/Header fields for a time [ns] and frame."""
    sec, nanosec = divmod(int(stamp_ns), NS)
    return {'stamp': {'sec': sec, 'nanosec': nanosec}, 'frame_id': frame_id}


def _floats(values: ArrayLike) -> list[float]:
    return np.asarray(values, dtype=np.float64).ravel().tolist()


def joint_state(
    topic: str,
    stamp_ns: int,
    names: Sequence[str],
    position: ArrayLike,
    velocity: ArrayLike | None = None,
    effort: ArrayLike | None = None,
) -> Sample:
    """sensor_msgs/JointState (q [rad], q̇ [rad/s], τ [N·m])."""
    fields = {
        'header': header(stamp_ns),
        'name': list(names),
        'position': _floats(position),
        'velocity': [] if velocity is None else _floats(velocity),
        'effort': [] if effort is None else _floats(effort),
    }
    return Sample(topic, 'sensor_msgs/msg/JointState', stamp_ns, fields)


def float64_array(topic: str, stamp_ns: int, values: ArrayLike) -> Sample:
    """std_msgs/Float64MultiArray, flat (commands [N·m], the fault mask)."""
    fields = {'layout': {'dim': [], 'data_offset': 0}, 'data': _floats(values)}
    return Sample(topic, 'std_msgs/msg/Float64MultiArray', stamp_ns, fields)


def float64(topic: str, stamp_ns: int, value: float) -> Sample:
    """std_msgs/Float64 (e.g. the QP's cost)."""
    return Sample(topic, 'std_msgs/msg/Float64', stamp_ns, {'data': float(value)})


def vector3_stamped(topic: str, stamp_ns: int, xyz: ArrayLike, frame_id: str = 'world') -> Sample:
    """geometry_msgs/Vector3Stamped (the eq. 25 terms [m/s²])."""
    x, y, z = _floats(xyz)
    fields = {'header': header(stamp_ns, frame_id), 'vector': {'x': x, 'y': y, 'z': z}}
    return Sample(topic, 'geometry_msgs/msg/Vector3Stamped', stamp_ns, fields)


def point_stamped(topic: str, stamp_ns: int, xyz: ArrayLike, frame_id: str = 'world') -> Sample:
    """geometry_msgs/PointStamped (hand position and reference [m])."""
    x, y, z = _floats(xyz)
    fields = {'header': header(stamp_ns, frame_id), 'point': {'x': x, 'y': y, 'z': z}}
    return Sample(topic, 'geometry_msgs/msg/PointStamped', stamp_ns, fields)


def pose_stamped(
    topic: str,
    stamp_ns: int,
    xyz: ArrayLike,
    quaternion_xyzw: ArrayLike = (0.0, 0.0, 0.0, 1.0),
    frame_id: str = 'world',
) -> Sample:
    """geometry_msgs/PoseStamped (position [m], orientation as a unit quaternion x, y, z, w)."""
    x, y, z = _floats(xyz)
    qx, qy, qz, qw = _floats(quaternion_xyzw)
    fields = {
        'header': header(stamp_ns, frame_id),
        'pose': {
            'position': {'x': x, 'y': y, 'z': z},
            'orientation': {'x': qx, 'y': qy, 'z': qz, 'w': qw},
        },
    }
    return Sample(topic, 'geometry_msgs/msg/PoseStamped', stamp_ns, fields)
