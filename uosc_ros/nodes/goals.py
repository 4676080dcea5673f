"""The operator's goals: ``~/target`` (PointStamped) and ``~/target_pose`` (PoseStamped).

Both are regulation goals in frame ``world`` (an empty frame counts as world; any other is
rejected: no TF transform is done here). With ``task.space: pose`` a PoseStamped sets the
orientation too (:func:`uosc_ros.nodes.pose_topics.rotation_of`), otherwise its
orientation is ignored with a warning given once. A rejected goal changes nothing; it is
logged as an error and counted (``/diagnostics``: ``rejected_targets``,
``last_target_rejection``).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from geometry_msgs.msg import PointStamped, PoseStamped

from uosc_ros.nodes.pose_topics import rotation_of
from uosc_ros.references import ReferenceGenerator

WORLD = 'world'


def frame_error(frame_id: str, what: str) -> str:
    """'' for frame ``world`` (or an empty frame, taken as world), else why ``what`` is
    rejected: without TF nothing here can transform it."""
    if frame_id in ('', WORLD):
        return ''
    return (
        f'{what} in frame {frame_id!r} rejected: it must be in {WORLD!r}, the base frame of '
        'the arm (no TF transform is done here)'
    )


class GoalInput:
    """Subscribes the two goal topics on ``node`` and sets ``reference`` from them.

    :param pose: the task is the pose (PoseStamped orientations are used).
    """

    def __init__(self, node: Any, reference: ReferenceGenerator, pose: bool) -> None:
        self._log = node.get_logger()
        self._reference = reference
        self._pose = pose
        self._warned_orientation = False
        self.rejections = 0
        self.last_rejection = ''
        node.create_subscription(PointStamped, '~/target', self.on_point, 10)
        node.create_subscription(PoseStamped, '~/target_pose', self.on_pose, 10)

    def on_point(self, msg: PointStamped) -> None:
        p = msg.point
        self._set(msg.header.frame_id, (p.x, p.y, p.z), '~/target')

    def on_pose(self, msg: PoseStamped) -> None:
        p = msg.pose.position
        if self._pose:
            rotation = rotation_of(msg.pose.orientation)
            self._set(msg.header.frame_id, (p.x, p.y, p.z), '~/target_pose', rotation)
        elif self._set(msg.header.frame_id, (p.x, p.y, p.z), '~/target_pose'):
            if not self._warned_orientation:
                self._warned_orientation = True
                self._log.warn(
                    '~/target_pose: the task is the 3-D hand position; the orientation is '
                    'ignored (task.space: pose uses it; this warning is given once)'
                )

    def _set(
        self,
        frame_id: str,
        position: tuple[float, float, float],
        what: str,
        rotation: np.ndarray | str | None = None,
    ) -> bool:
        """A goal [m] (and orientation R_d, or why the message's was refused); a rejection
        is logged and counted."""
        reason = frame_error(frame_id, what)
        if isinstance(rotation, str):
            reason = reason or f'{what} rejected: {rotation}'
            rotation = None
        if not reason and not self._reference.set_target(list(position), rotation):
            reason = f'{what} rejected: the position is not finite'
        if reason:
            self.rejections += 1
            self.last_rejection = reason
            self._log.error(reason, throttle_duration_sec=1.0)
            return False
        return True
