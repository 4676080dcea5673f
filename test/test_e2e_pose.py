"""Live, the pose task: the emulator and the controller (``task.space:=pose``, every other
parameter its default) as separate processes in real time; this process is the operator.

A ``geometry_msgs/PoseStamped`` goal with an orientation, sent on ``~/target_pose``, is
reached: the hand's pose computed here from the emulator's ``/joint_states`` with
Pinocchio on the full URDF (not the controller's model) ends within 5 mm and 2° of it; the
6-row eq. 25 terms arrive as ``geometry_msgs/AccelStamped`` on ``~/disturbance_pose/*``,
their linear part the very ``~/disturbance/*`` Vector3Stamped of the same stamp.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import AccelStamped, PoseStamped, Vector3Stamped
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosproc import spin_until, start_node, stop_node
from scipy.spatial.transform import Rotation
from sensor_msgs.msg import JointState

from uosc_ros.config import COMAN_JOINTS
from uosc_ros.resources import urdf_path

Q0 = np.array([0.56, -0.2, 0.0, -1.0, 0.0, 0.0, 0.0])  # the emulator's start posture
GOAL_DELTA = np.array([-0.05, -0.05, 0.12, -0.12, 0.15, 0.1, 0.12])  # goal: the hand at Q0 + this
pytestmark = [pytest.mark.timeout(600), pytest.mark.ros, pytest.mark.slow]


def _ns(stamp: Any) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


class HandPose:
    """The hand frame's pose by Pinocchio's forward kinematics of the full URDF."""

    def __init__(self) -> None:
        self.model = pin.buildModelFromUrdf(str(urdf_path()))
        self.data = self.model.createData()
        self.frame = self.model.getFrameId('RBall')
        self.index = [self.model.idx_qs[self.model.getJointId(n)] for n in COMAN_JOINTS]

    def __call__(self, q_arm: np.ndarray) -> Any:
        q = pin.neutral(self.model)
        q[self.index] = q_arm
        pin.framesForwardKinematics(self.model, self.data, q)
        return pin.SE3(self.data.oMf[self.frame])


class Operator(Node):
    def __init__(self) -> None:
        super().__init__('pose_operator')
        deep = QoSProfile(depth=1000, reliability=ReliabilityPolicy.BEST_EFFORT)
        self.q: np.ndarray | None = None
        self.states = 0
        self.linear: dict[int, np.ndarray] = {}
        self.accel: dict[int, np.ndarray] = {}
        self.create_subscription(JointState, '/joint_states', self._on_js, deep)
        self.create_subscription(
            Vector3Stamped, '/uosc_controller/disturbance/x_a', self._on_linear, deep
        )
        self.create_subscription(
            AccelStamped, '/uosc_controller/disturbance_pose/x_a', self._on_accel, deep
        )
        self.goal_pub = self.create_publisher(PoseStamped, '/uosc_controller/target_pose', 10)
        self.ready = ''  # the controller's fault_reactions_ready
        self.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag, 10)

    def _on_diag(self, m: DiagnosticArray) -> None:
        for status in m.status:
            if status.name.startswith('uosc_controller'):
                values = {kv.key: kv.value for kv in status.values}
                self.ready = values.get('fault_reactions_ready', self.ready)

    def _on_js(self, m: JointState) -> None:
        self.q = np.array(m.position)
        self.states += 1

    def _on_linear(self, m: Vector3Stamped) -> None:
        self.linear[_ns(m.header.stamp)] = np.array([m.vector.x, m.vector.y, m.vector.z])

    def _on_accel(self, m: AccelStamped) -> None:
        assert m.header.frame_id == 'world'
        a = m.accel
        self.accel[_ns(m.header.stamp)] = np.array(
            [a.linear.x, a.linear.y, a.linear.z, a.angular.x, a.angular.y, a.angular.z]
        )


@pytest.fixture
def ros() -> Iterator[tuple[Operator, SingleThreadedExecutor]]:
    rclpy.init()
    node = Operator()
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        yield node, executor
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()


UPRIGHT = ('x', 'y', 'z', 'rx', 'ry')  # task.rows: the rotation about the vertical free


@pytest.mark.parametrize('rows', [(), UPRIGHT], ids=['pose', 'upright'])
def test_realtime_pose_goal_is_reached(
    ros: tuple[Operator, SingleThreadedExecutor], tmp_path: Path, rows: tuple[str, ...]
) -> None:
    """A PoseStamped goal 6.6 cm and 22° from the start pose (the hand's pose at another
    posture inside the limits: reachable) is reached within 5 mm and 2°, measured from the
    emulator's joint states with an independent kinematic model, and held: every sample of
    the second after 1.5 s of settling within the bars; the AccelStamped eq. 25 terms carry the
    linear terms of the Vector3Stamped topic, bit for bit, and a finite angular part; the
    fault-reaction worker reports a reaction ready for every joint. With ``task.rows`` x y z
    rx ry (a string-array parameter): the goal's position and tilt (the angle between the
    vertical seen from the hand and from the goal) within the same bars, the goal turned
    30° more about the vertical and that turn not made (≥ 20° left), and the free row's
    eq. 25 terms exactly 0."""
    node, executor = ros
    hand = HandPose()
    goal = hand(Q0 + GOAL_DELTA)
    args = ['-p', 'task.space:=pose']
    if rows:
        args += ['-p', f'task.rows:={list(rows)}']
    procs = [
        start_node('uosc_ros.nodes.controller_node', *args, log=tmp_path / 'ctl.log'),
        start_node('uosc_ros.nodes.emulator_node', log=tmp_path / 'emulator.log'),
    ]

    def errors() -> tuple[float, float]:
        assert node.q is not None
        pose = hand(node.q)
        if rows:  # the tilt: the vertical seen from the hand and from the goal
            a, b = pose.rotation[2], goal.rotation[2]
            angle = math.atan2(float(np.linalg.norm(np.cross(a, b))), float(a @ b))
        else:
            angle = Rotation.from_matrix(goal.rotation @ pose.rotation.T).magnitude()
        return float(np.linalg.norm(pose.translation - goal.translation)), math.degrees(angle)

    try:
        assert spin_until(executor, lambda: node.states > 500 and len(node.accel) > 50, 120.0), (
            tmp_path / 'ctl.log'
        ).read_text(errors='replace')[-3000:]
        start = errors()
        assert start[0] > 0.05 and start[1] > (5.0 if rows else 20.0)  # away from the start
        msg = PoseStamped()
        msg.header.frame_id = 'world'
        p, o = msg.pose.position, msg.pose.orientation
        p.x, p.y, p.z = goal.translation.tolist()
        sent = goal.rotation
        if rows:  # turned 30° more about the vertical: the same tilt, a turn left free
            sent = Rotation.from_rotvec([0.0, 0.0, math.radians(30.0)]).as_matrix() @ sent
        o.x, o.y, o.z, o.w = Rotation.from_matrix(sent).as_quat().tolist()
        assert spin_until(executor, lambda: node.goal_pub.get_subscription_count() > 0, 30.0)
        node.goal_pub.publish(msg)

        def reached() -> bool:
            distance, angle = errors()
            return distance <= 5e-3 and angle <= 2.0

        assert spin_until(executor, reached, 30.0), errors()
        spin_until(executor, lambda: False, 1.5)  # settling: the bars hold from here on
        held: list[tuple[float, float]] = []
        spin_until(executor, lambda: bool(held.append(errors())) and False, 1.0)
        worst = (max(d for d, _ in held), max(a for _, a in held))
        print(f'pose goal: start {start[0] * 1e3:.1f} mm / {start[1]:.1f}°, held '
              f'{len(held)} samples, worst {worst[0] * 1e3:.2f} mm / {worst[1]:.3f}°')  # fmt: skip
        assert len(held) > 10 and worst[0] <= 5e-3 and worst[1] <= 2.0
        common = sorted(set(node.linear) & set(node.accel))
        assert len(common) > 10, (len(node.linear), len(node.accel))
        for stamp in common:
            np.testing.assert_array_equal(node.accel[stamp][:3], node.linear[stamp])
            assert np.all(np.isfinite(node.accel[stamp]))
        assert any(np.abs(node.accel[s][3:5]).max() > 1e-3 for s in common)  # it was turning
        if rows:
            assert node.q is not None
            turn = Rotation.from_matrix(sent @ hand(node.q).rotation.T).magnitude()
            assert math.degrees(turn) >= 20.0  # the free turn about the vertical not made
            assert all(node.accel[s][5] == 0.0 for s in common)  # no eq. 25 on a free row
            return
        # The fault-reaction worker (its rollouts run the position task) works in pose:
        # every joint's reaction gets ready at the new goal.
        # (240-300 s for 1/1 in test_e2e.py: on a loaded 2-core machine seven plans from
        # scratch can take minutes; 150 s was missed once in CI at 4/7.)
        t_goal = time.monotonic()
        assert spin_until(executor, lambda: node.ready == '7/7', 420.0), (
            node.ready,
            (tmp_path / 'ctl.log').read_text(errors='replace')[-2000:],
        )
        print(f'7/7 reactions ready {time.monotonic() - t_goal:.0f} s after the held second')
    finally:
        for proc in procs:
            stop_node(proc)
