"""The controller's live view without TF: the URDF on ``/robot_description`` and the arm's
markers on ``~/markers``, off the 1 kHz path.

``/robot_description`` (std_msgs/String, reliable, transient local, depth 1) is published
once at start, as robot_state_publisher does. ``~/markers`` (visualization_msgs/MarkerArray,
frame ``world``; reliable, volatile, depth 1) is built by a timer of the node's executor
every ``node.marker_period`` (≥ 1/30 s), and only while someone subscribes — never in the
joint-state callback. The timer runs between two ticks on the executor's thread, so it reads
the last tick (the core's state, the supervisor's last output) without a lock; it delays at
most the tick that arrives while it runs, by its own duration (docs/performance.md). The
array is serialised by :func:`~uosc_ros.visualization.marker_cdr.marker_array_cdr` and
published as bytes (rclpy's message classes cost ~10× more per point).
"""

from __future__ import annotations

import time

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from visualization_msgs.msg import MarkerArray

from uosc_ros.config import TaskSpace
from uosc_ros.nodes.robot_description import publish_robot_description
from uosc_ros.supervision.supervisor import ControllerSupervisor
from uosc_ros.visualization.marker_cdr import marker_array_cdr
from uosc_ros.visualization.markers import TERM_NAMES, ArmMarkers, MarkerInput

TOPIC = '~/markers'  # /uosc_controller/markers


def markers_qos() -> QoSProfile:
    """Reliable, volatile, depth 1: a display wants the newest scene, every one of them
    (≤ 30 Hz), and no history when it joins."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=1,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.VOLATILE,
    )


class LiveView:
    """Publishes the URDF once and the markers at ``period`` [s] while subscribed."""

    def __init__(self, node: Node, supervisor: ControllerSupervisor, period: float) -> None:
        core = supervisor.core
        self._description = publish_robot_description(node, core.config.resolved_urdf())
        self._pub = node.create_publisher(MarkerArray, TOPIC, markers_qos())
        self._supervisor = supervisor
        self._markers = ArmMarkers(core.model)  # its own Pinocchio data
        self.published = 0  # marker arrays sent
        self.build_seconds = 0.0  # [s] spent building and sending them
        self._timer = node.create_timer(period, self.publish)

    @property
    def subscribed(self) -> bool:
        return self._pub.get_subscription_count() > 0

    def publish(self) -> bool:
        """Build and send the markers of the last tick; False when nobody listens or no
        joint state has come yet."""
        if not self.subscribed:
            return False
        sup = self._supervisor
        out = None if sup.safe_cause is not None else sup.last_output
        if sup.last_output is None:
            return False
        start = time.perf_counter()
        core = sup.core
        accelerations = {}
        target = None
        if out is not None:
            accelerations = {name: getattr(out.decomposition, name) for name in TERM_NAMES}
            target = out.x_des
        pose = core.config.task.space is TaskSpace.POSE  # the frames of hand and goal too
        rotation = sup.reference.hold_rotation if pose and target is not None else None
        view = MarkerInput(core.state.q, core.actuation.unactuated, target, accelerations,
                           frames=pose, target_rotation=rotation)  # fmt: skip
        data = marker_array_cdr(self._markers.scene(view), round(core.state.stamp * 1e9))
        self._pub.publish(data)
        self.published += 1
        self.build_seconds += time.perf_counter() - start
        return True

    def diagnostics(self) -> dict[str, str]:
        """Marker arrays sent and their mean cost (scene, serialisation, publish)."""
        values = {'markers_published': str(self.published)}
        if self.published:
            values['marker_build_us'] = f'{1e6 * self.build_seconds / self.published:.0f}'
        return values
