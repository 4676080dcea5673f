"""The pose task's topics (``task.space: pose``, :mod:`uosc_ros.task_space`).

* ``~/target_pose`` (geometry_msgs/PoseStamped) sets the orientation too:
  :func:`rotation_of` turns its quaternion into R_d, refusing a non-finite one or one whose
  norm is off 1 by more than :data:`QUATERNION_NORM_TOL` (a slightly unnormalised one, as
  typed on a command line, is normalised).
* The terms of eq. 25 for the 6-row task on ``~/disturbance_pose/{x_a, x_u1, x_u2,
  jdot_qdot, x_dd_predicted}`` as geometry_msgs/AccelStamped (linear [m/s²], angular
  [rad/s²], frame ``world``), beside the Vector3Stamped ``~/disturbance/*`` topics, which
  keep carrying the linear rows in both task spaces: a topic never changes its type with a
  parameter, and a tool that echoes the position terms works in either. They are published
  on ticks that run the pose task (every joint actuated); after a failure the task is the
  position rows and only ``~/disturbance/*`` is published.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import AccelStamped, Quaternion

from uosc_ros.nodes.ros_util import SidePublisher
from uosc_ros.supervision.supervisor import Command

POSE_TERMS = ('x_a', 'x_u1', 'x_u2', 'jdot_qdot', 'x_dd_predicted')
QUATERNION_NORM_TOL = 0.01  # |‖q‖ − 1| accepted (and normalised)


def rotation_of(o: Quaternion) -> np.ndarray | str:
    """The rotation matrix of quaternion ``o`` (x, y, z, w), or why it is refused."""
    quat = np.array([o.x, o.y, o.z, o.w], dtype=float)
    if not np.all(np.isfinite(quat)):
        return 'the orientation is not finite'
    norm = float(np.linalg.norm(quat))
    if abs(norm - 1.0) > QUATERNION_NORM_TOL:
        return f'the orientation quaternion has norm {norm:.4g}, not 1'
    x, y, z, w = quat / norm
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


class PoseTerms:
    """The AccelStamped eq. 25 topics of the pose task (module docstring).

    :param node: the controller node (publishers are created on it).
    :param qos: the side topics' QoS.
    :param every: publish every n-th tick (``node.publish_terms_every``).
    """

    def __init__(self, node: Any, qos: Any, every: int) -> None:
        self._msgs = {name: AccelStamped() for name in POSE_TERMS}
        for msg in self._msgs.values():
            msg.header.frame_id = 'world'
        self._side = {
            name: SidePublisher(
                node.create_publisher(AccelStamped, f'~/disturbance_pose/{name}', qos),
                every=every,
                phase=i,
            )
            for i, name in enumerate(POSE_TERMS)
        }

    def publish(self, command: Command, stamp: Time) -> None:
        """The terms of a tick that ran the pose task (others publish nothing here)."""
        out = command.output
        if out is None or out.decomposition.x_a.shape[0] != 6:
            return
        d = out.decomposition
        predicted = (
            None
            if command.x_dd_predicted is None or command.angular_predicted is None
            else np.concatenate([command.x_dd_predicted, command.angular_predicted])
        )
        values = {'x_a': d.x_a, 'x_u1': d.x_u1, 'x_u2': d.x_u2, 'jdot_qdot': d.jdot_qdot,
                  'x_dd_predicted': predicted}  # fmt: skip
        for name, value in values.items():
            side = self._side[name]
            if value is None or not side.due() or not np.isfinite(value).all():
                continue
            msg = self._msgs[name]
            msg.header.stamp = stamp
            lin, ang = msg.accel.linear, msg.accel.angular
            lin.x, lin.y, lin.z = float(value[0]), float(value[1]), float(value[2])
            ang.x, ang.y, ang.z = float(value[3]), float(value[4]), float(value[5])
            side.publish(msg)
