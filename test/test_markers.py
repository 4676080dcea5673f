"""The live view: marker geometry against Pinocchio's forward kinematics computed here, the
MarkerArray built from it, and the latched robot_description.

The reference kinematics use a Pinocchio model built in the test from the full URDF (no
joint locked), so neither RobotModel's reduction nor the marker code is reused.
"""

from __future__ import annotations

import importlib.metadata
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.serialization import deserialize_message, serialize_message
from std_msgs.msg import String
from visualization_msgs.msg import Marker, MarkerArray

from uosc_ros.errors import MalformedInputError
from uosc_ros.model import RobotModel
from uosc_ros.nodes.markers_msg import scene_to_marker_array
from uosc_ros.nodes.robot_description import publish_robot_description, robot_description_qos
from uosc_ros.resources import urdf_path
from uosc_ros.visualization.markers import (
    TERM_NAMES,
    ArmMarkers,
    JointCondition,
    MarkerInput,
    MarkerStyle,
)

COMAN_JOINTS = ['RShSag', 'RShLat', 'RShYaw', 'RElbj', 'RForearmPlate', 'RWrj1', 'RWrj2']
PANDA_JOINTS = [f'panda_joint{i}' for i in range(1, 8)]


def panda_urdf() -> Path:
    path = importlib.metadata.distribution('example-robot-data').locate_file(
        'cmeel.prefix/share/example-robot-data/robots/panda_description/urdf/panda.urdf'
    )
    return Path(str(path))


ARMS = {
    'coman': (urdf_path, 'RBall', COMAN_JOINTS),
    'panda': (panda_urdf, 'panda_hand', PANDA_JOINTS),
}


class Reference:
    """Forward kinematics of the full URDF model, joints addressed by name."""

    def __init__(self, urdf: Path, ee_frame: str, joints: list[str]) -> None:
        self.model = pin.buildModelFromUrdf(str(urdf))
        self.data = self.model.createData()
        self.joints = joints
        self.ee = self.model.getFrameId(ee_frame)

    def placements(self, q_arm: np.ndarray) -> tuple[dict[str, np.ndarray], np.ndarray]:
        q = pin.neutral(self.model)
        for name, value in zip(self.joints, q_arm, strict=True):
            q[self.model.idx_qs[self.model.getJointId(name)]] = value
        pin.forwardKinematics(self.model, self.data, q)
        pin.updateFramePlacements(self.model, self.data)
        origins = {
            name: np.array(self.data.oMi[self.model.getJointId(name)].translation)
            for name in self.joints
        }
        return origins, np.array(self.data.oMf[self.ee].translation)


@pytest.mark.parametrize('arm', sorted(ARMS))
def test_marker_poses_are_the_forward_kinematics(arm: str) -> None:
    """At 10 random configurations: every joint sphere at its joint origin, the links from
    joint to next joint and from the last joint to the hand, the hand at the end-effector
    frame, each eq. 25 arrow from the hand to hand + scale·a (to 1e-12 m); failed joints
    red, joints within the margin of a limit orange, the others grey."""
    urdf, ee, joints = ARMS[arm]
    model = RobotModel(urdf(), ee, joints)
    reference = Reference(urdf(), ee, joints)
    style = MarkerStyle()
    markers = ArmMarkers(model, style)
    rng = np.random.default_rng(7)
    lo, hi = model.limits.lower, model.limits.upper
    for _ in range(10):
        q = rng.uniform(lo, hi)
        q[1] = hi[1] - 0.5 * style.limit_margin  # one joint near its upper limit
        failed = np.zeros(model.nv, dtype=bool)
        failed[rng.choice([i for i in range(model.nv) if i != 1])] = True
        terms = {name: rng.normal(0.0, 3.0, 3) for name in TERM_NAMES}
        scene = markers.scene(MarkerInput(q, failed, target=np.ones(3), accelerations=terms))
        origins, hand = reference.placements(q)
        assert [j.name for j in scene.joints] == joints
        for i, joint in enumerate(scene.joints):
            np.testing.assert_allclose(joint.center, origins[joint.name], rtol=0, atol=1e-12)
            expected = (
                JointCondition.FAILED
                if failed[i]
                else JointCondition.NEAR_LIMIT
                if i == 1 or min(q[i] - lo[i], hi[i] - q[i]) < style.limit_margin
                else JointCondition.ACTUATED
            )
            assert joint.condition is expected
            assert joint.color == style.joint_colors[expected]
        chain = [origins[name] for name in joints] + [hand]
        expected_links = np.array([[chain[i], chain[i + 1]] for i in range(len(joints))])
        np.testing.assert_allclose(scene.links, expected_links, rtol=0, atol=1e-12)
        np.testing.assert_allclose(scene.hand, hand, rtol=0, atol=1e-12)
        assert [a.name for a in scene.arrows] == list(TERM_NAMES)
        for arrow in scene.arrows:
            np.testing.assert_allclose(arrow.start, hand, rtol=0, atol=1e-12)
            np.testing.assert_allclose(
                arrow.end, hand + style.arrow_scale * terms[arrow.name], rtol=0, atol=1e-12
            )
        assert JointCondition.FAILED in {j.condition for j in scene.joints}
        assert style.joint_colors[JointCondition.FAILED].r > 0.8


def test_path_scene_and_input_checks() -> None:
    """The path keeps the last N hand positions in order; a scene leaves the controller's
    Pinocchio data untouched; bad q, mask or target raise, a non-finite term is dropped."""
    model = RobotModel(urdf_path(), 'RBall', COMAN_JOINTS)
    markers = ArmMarkers(model, path_length=5)
    state = model.new_state()
    q0 = np.array([0.56, -0.2, 0.0, -1.0, 0.0, 0.0, 0.0])
    model.update(state, q0, np.zeros(7))
    before = [np.array(m.translation) for m in model.data.oMi]
    hands = []
    none = np.zeros(7, dtype=bool)
    for i in range(8):
        scene = markers.scene(MarkerInput(q0 + 0.05 * i, none))
        hands.append(scene.hand)
    np.testing.assert_array_equal(scene.path, np.array(hands[-5:]))
    after = [np.array(m.translation) for m in model.data.oMi]
    assert all(np.array_equal(a, b) for a, b in zip(before, after, strict=True))
    bad_q = q0.copy()
    bad_q[2] = np.nan
    with pytest.raises(MalformedInputError):
        markers.scene(MarkerInput(bad_q, none))
    with pytest.raises(MalformedInputError):
        markers.scene(MarkerInput(q0[:6], none[:6]))
    with pytest.raises(MalformedInputError):
        markers.scene(MarkerInput(q0, none, target=np.array([0.0, np.inf, 0.0])))
    scene = markers.scene(
        MarkerInput(q0, none, accelerations={'x_a': np.ones(3), 'x_u2': np.full(3, np.nan)})
    )
    assert [a.name for a in scene.arrows] == ['x_a']


def test_marker_array_carries_the_scene() -> None:
    """The MarkerArray: every marker in frame 'world' with the stamp; the link list holds the
    scene's segment end points, the sphere list the joints with their colours, a label on
    the failed joint only, arrows for the given terms and DELETE for the others and for a
    missing target; rclpy's serialization keeps all of it (colours to float32)."""
    model = RobotModel(urdf_path(), 'RBall', COMAN_JOINTS)
    markers = ArmMarkers(model)
    q = np.array([0.5, -0.3, 0.1, -1.2, 0.2, 0.1, 0.0])
    failed = np.zeros(7, dtype=bool)
    failed[0] = True
    scene = markers.scene(
        MarkerInput(q, failed, accelerations={'x_u2': np.array([0.0, 0.0, -9.0])})
    )
    stamp = rclpy.time.Time(seconds=12, nanoseconds=5).to_msg()
    array = scene_to_marker_array(scene, stamp)
    assert all(m.header.frame_id == 'world' and m.header.stamp == stamp for m in array.markers)
    keys = [(m.ns, m.id) for m in array.markers]
    assert len(keys) == len(set(keys))
    by_key = {(m.ns, m.id): m for m in array.markers}
    links = by_key[('links', 0)]
    assert links.type == Marker.LINE_LIST
    points = np.array([[p.x, p.y, p.z] for p in links.points])
    np.testing.assert_array_equal(points, scene.links.reshape(-1, 3))
    joints = by_key[('joints', 0)]
    assert len(joints.points) == len(joints.colors) == 7
    assert joints.colors[0].r > 0.8 and joints.colors[0].g < 0.1
    assert by_key[('failed', 0)].action == Marker.ADD and 'RShSag' in by_key[('failed', 0)].text
    assert all(by_key[('failed', i)].action == Marker.DELETE for i in range(1, 7))
    assert by_key[('target', 0)].action == Marker.DELETE
    x_u2 = by_key[('eq25', TERM_NAMES.index('x_u2'))]
    assert x_u2.type == Marker.ARROW and x_u2.action == Marker.ADD
    end = np.array([x_u2.points[1].x, x_u2.points[1].y, x_u2.points[1].z])
    np.testing.assert_allclose(end - scene.hand, [0.0, 0.0, -9.0 * scene.style.arrow_scale])
    deleted = [m.id for m in array.markers if m.ns == 'eq25' and m.action == Marker.DELETE]
    assert len(deleted) == len(TERM_NAMES) - 1
    wire = deserialize_message(serialize_message(array), MarkerArray)
    assert [(m.ns, m.id, m.type, m.action, m.text) for m in wire.markers] == [
        (m.ns, m.id, m.type, m.action, m.text) for m in array.markers
    ]
    assert [m.points for m in wire.markers] == [m.points for m in array.markers]  # float64
    for sent, got in zip(array.markers, wire.markers, strict=True):  # colours are float32
        assert got.color.r == pytest.approx(sent.color.r, abs=1e-7)


@pytest.fixture(scope='module')
def ros() -> Iterator[None]:
    rclpy.init()
    yield
    rclpy.try_shutdown()


def test_robot_description_reaches_a_late_subscriber(ros: None) -> None:
    """The URDF published once, latched, reaches a node that subscribes afterwards (with the
    same transient-local QoS RViz and Foxglove use), unchanged; a non-URDF is refused."""
    text = urdf_path().read_text()
    publisher_node = Node('description_publisher')
    publisher = publish_robot_description(publisher_node, urdf_path())
    with pytest.raises(ValueError):
        publish_robot_description(publisher_node, 'not a urdf')
    late = Node('description_listener')
    executor = SingleThreadedExecutor()
    executor.add_node(publisher_node)
    executor.add_node(late)
    received: list[str] = []
    time.sleep(0.2)  # (the sample is already in the publisher's history)
    late.create_subscription(
        String, '/robot_description', lambda m: received.append(m.data), robot_description_qos()
    )
    deadline = time.monotonic() + 20.0
    while not received and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.05)
    assert received == [text]
    assert publisher.topic_name == '/robot_description'
    executor.shutdown()
    late.destroy_node()
    publisher_node.destroy_node()
