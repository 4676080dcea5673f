"""The live view: marker geometry against Pinocchio's forward kinematics computed here, the
serialised MarkerArray built from it (against rclpy's own message classes), the latched
robot_description, and the controller node's ~/markers.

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
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.serialization import deserialize_message, serialize_message
from rosproc import spin_until
from sensor_msgs.msg import JointState
from std_msgs.msg import ColorRGBA, Float64MultiArray, String
from visualization_msgs.msg import Marker, MarkerArray

from uosc_ros.errors import MalformedInputError
from uosc_ros.model import RobotModel
from uosc_ros.nodes.controller_node import ControllerNode
from uosc_ros.nodes.live_view import markers_qos
from uosc_ros.nodes.robot_description import publish_robot_description, robot_description_qos
from uosc_ros.nodes.ros_util import fault_mask_qos, sensor_qos
from uosc_ros.resources import urdf_path
from uosc_ros.visualization.marker_cdr import marker_array_cdr
from uosc_ros.visualization.markers import (
    TERM_NAMES,
    ArmMarkers,
    ArmScene,
    JointCondition,
    MarkerInput,
    MarkerStyle,
    Rgba,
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


def _color(c: Rgba) -> ColorRGBA:
    return ColorRGBA(r=float(c.r), g=float(c.g), b=float(c.b), a=float(c.a))


def _point(p: np.ndarray) -> Point:
    return Point(x=float(p[0]), y=float(p[1]), z=float(p[2]))


def reference_marker_array(scene: ArmScene, stamp: Time) -> MarkerArray:
    """The same markers built with rclpy's message classes, field by field (the independent
    construction the CDR bytes are compared with)."""
    style = scene.style

    def marker(ns: str, i: int, kind: int, action: int = Marker.ADD) -> Marker:
        m = Marker(ns=ns, id=i, type=kind, action=action)
        m.header.frame_id, m.header.stamp = scene.frame, stamp
        m.pose.orientation.w = 1.0
        if action == Marker.DELETE:
            m.type = Marker.SPHERE
        return m

    out = []
    links = marker('links', 0, Marker.LINE_LIST)
    links.scale.x = style.link_width
    links.color = _color(style.link_color)
    links.points = [_point(p) for segment in scene.links for p in segment]
    joints = marker('joints', 0, Marker.SPHERE_LIST)
    joints.scale.x = joints.scale.y = joints.scale.z = 2.0 * style.joint_radius
    joints.color = _color(style.link_color)
    joints.points = [_point(j.center) for j in scene.joints]
    joints.colors = [_color(j.color) for j in scene.joints]
    out += [links, joints]
    for i, joint in enumerate(scene.joints):
        if joint.condition is JointCondition.FAILED:
            label = marker('failed', i, Marker.TEXT_VIEW_FACING)
            label.pose.position = _point(joint.center)
            label.pose.position.z += 2.5 * style.joint_radius
            label.scale.z = 1.5 * style.joint_radius
            label.color = _color(joint.color)
            label.text = f'{joint.name} failed'
            out.append(label)
        else:
            out.append(marker('failed', i, Marker.SPHERE, Marker.DELETE))
    hand = marker('hand', 0, Marker.SPHERE)
    hand.pose.position = _point(scene.hand)
    hand.scale.x = hand.scale.y = hand.scale.z = 2.0 * style.hand_radius
    hand.color = _color(style.hand_color)
    path = marker('path', 0, Marker.LINE_STRIP)
    path.scale.x = style.path_width
    path.color = _color(style.path_color)
    path.points = [_point(p) for p in scene.path]
    out += [hand, path]
    if scene.target is None:
        out.append(marker('target', 0, Marker.SPHERE, Marker.DELETE))
    else:
        target = marker('target', 0, Marker.SPHERE)
        target.pose.position = _point(scene.target)
        target.scale.x = target.scale.y = target.scale.z = 2.0 * style.target_radius
        target.color = _color(style.target_color)
        out.append(target)
    arrows = {a.name: a for a in scene.arrows}
    for i, name in enumerate(TERM_NAMES):
        if name not in arrows:
            out.append(marker('eq25', i, Marker.SPHERE, Marker.DELETE))
            continue
        m = marker('eq25', i, Marker.ARROW)
        m.points = [_point(arrows[name].start), _point(arrows[name].end)]
        m.scale.x, m.scale.y = style.arrow_width, 2.0 * style.arrow_width
        m.color = _color(arrows[name].color)
        m.text = name
        out.append(m)
    axes = {a.name: a for a in scene.axes}
    for i, name in enumerate(('hand_x', 'hand_y', 'hand_z', 'target_x', 'target_y', 'target_z')):
        if name not in axes:
            out.append(marker('frames', i, Marker.SPHERE, Marker.DELETE))
            continue
        m = marker('frames', i, Marker.ARROW)
        m.points = [_point(axes[name].start), _point(axes[name].end)]
        m.scale.x, m.scale.y = 0.5 * style.arrow_width, style.arrow_width
        m.color = _color(axes[name].color)
        m.text = name
        out.append(m)
    return MarkerArray(markers=out)


def test_marker_array_carries_the_scene() -> None:
    """The serialised MarkerArray, read back by rclpy's deserializer: every marker in frame
    'world' with the stamp; the link list holds the scene's segment end points, the sphere
    list the joints with their colours, a label on the failed joint only, arrows for the
    given terms and DELETE for the others and for a missing target; and the whole message
    equals the one rclpy's own classes build and serialise from the same scene."""
    model = RobotModel(urdf_path(), 'RBall', COMAN_JOINTS)
    markers = ArmMarkers(model)
    q = np.array([0.5, -0.3, 0.1, -1.2, 0.2, 0.1, 0.0])
    failed = np.zeros(7, dtype=bool)
    failed[0] = True
    for i in range(4):  # a path of several points
        scene = markers.scene(
            MarkerInput(q + 0.01 * i, failed, accelerations={'x_u2': np.array([0.0, 0.0, -9.0])})
        )
    stamp_ns = 12 * 10**9 + 5
    array = deserialize_message(marker_array_cdr(scene, stamp_ns), MarkerArray)
    stamp = Time(sec=12, nanosec=5)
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
    assert len(by_key[('path', 0)].points) == 4
    x_u2 = by_key[('eq25', TERM_NAMES.index('x_u2'))]
    assert x_u2.type == Marker.ARROW and x_u2.action == Marker.ADD
    end = np.array([x_u2.points[1].x, x_u2.points[1].y, x_u2.points[1].z])
    np.testing.assert_allclose(end - scene.hand, [0.0, 0.0, -9.0 * scene.style.arrow_scale])
    deleted = [m.id for m in array.markers if m.ns == 'eq25' and m.action == Marker.DELETE]
    assert len(deleted) == len(TERM_NAMES) - 1
    reference = deserialize_message(
        serialize_message(reference_marker_array(scene, stamp)), MarkerArray
    )
    assert array == reference


@pytest.fixture(scope='module')
def ros() -> Iterator[None]:
    rclpy.init()
    yield
    rclpy.try_shutdown()


@pytest.mark.ros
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


@pytest.mark.ros
def test_the_controller_node_publishes_its_view(ros: None) -> None:
    """The controller node: /robot_description (latched) is its URDF; joint-state callbacks
    alone never build markers; nothing is built while nobody subscribes; a subscriber gets
    arrays stamped with the last joint state whose joint spheres are the forward kinematics
    (computed here, full URDF) of that state, the failed joint red after a fault mask."""
    controller = ControllerNode()
    driver = Node('view_driver')
    executor = SingleThreadedExecutor()
    executor.add_node(controller)
    executor.add_node(driver)
    js_pub = driver.create_publisher(JointState, '/joint_states', sensor_qos())
    mask_pub = driver.create_publisher(Float64MultiArray, '/fault_mask', fault_mask_qos())
    descriptions: list[str] = []
    driver.create_subscription(String, '/robot_description', lambda m: descriptions.append(m.data),
                               robot_description_qos())  # fmt: skip
    q1 = np.array([0.4, -0.3, 0.2, -1.1, 0.1, 0.2, -0.1])
    msg = JointState(name=COMAN_JOINTS, position=q1.tolist(), velocity=[0.0] * 7)
    try:
        assert spin_until(executor, lambda: bool(descriptions), 10.0)
        assert descriptions == [urdf_path().read_text()]
        for i in range(200):  # the callback itself, as the executor calls it (serialized)
            msg.header.stamp.nanosec = 1_000_000 * (i + 1)
            controller._on_joint_state(serialize_message(msg))
        assert controller.live_view.published == 0
        spin_until(executor, lambda: False, 0.3)  # timers run: no subscriber, nothing built
        assert controller.live_view.published == 0
        arrays: list[MarkerArray] = []
        driver.create_subscription(MarkerArray, '/uosc_controller/markers', arrays.append,
                                   markers_qos())  # fmt: skip
        mask_pub.publish(Float64MultiArray(data=[0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0]))
        assert spin_until(executor, lambda: controller.supervisor.fault_mask[2] == 1.0, 5.0)
        msg.header.stamp.sec, msg.header.stamp.nanosec = 3, 500
        js_pub.publish(msg)
        assert spin_until(executor, lambda: controller.stack.core.state.stamp == 3.0 + 5e-7, 5.0)

        def latest() -> dict[tuple[str, int], Marker]:
            return {(m.ns, m.id): m for m in arrays[-1].markers} if arrays else {}

        assert spin_until(executor, lambda: ('joints', 0) in latest() and
                          latest()[('joints', 0)].header.stamp.sec == 3, 10.0)  # fmt: skip
        joints = latest()[('joints', 0)]
        assert joints.header.stamp.nanosec == 500
        origins, _ = Reference(urdf_path(), 'RBall', COMAN_JOINTS).placements(q1)
        got = np.array([[p.x, p.y, p.z] for p in joints.points])
        np.testing.assert_allclose(got, [origins[n] for n in COMAN_JOINTS], rtol=0, atol=1e-12)
        assert joints.colors[2].r > 0.8 and joints.colors[2].g < 0.1
        assert joints.colors[0].r < 0.8
        assert 'RShYaw failed' in latest()[('failed', 2)].text
        assert controller.live_view.published >= 1
    finally:
        executor.shutdown()
        driver.destroy_node()
        controller.destroy_node()


def test_pose_task_frames_are_the_hand_and_target_axes() -> None:
    """With ``frames`` the scene draws the hand's axes (the columns of the hand frame's
    rotation, Pinocchio's forward kinematics of the full URDF here, × ``axis_length``) and
    the target's (its rotation's columns at the target), serialised as six ARROWs in the
    ``frames`` namespace that rclpy deserialises; a 6-row eq. 25 term is drawn from its
    linear rows; without ``frames`` the six are DELETE markers."""
    model = RobotModel(urdf_path(), 'RBall', COMAN_JOINTS)
    full = pin.buildModelFromUrdf(str(urdf_path()))
    data = full.createData()
    style = MarkerStyle()
    rng = np.random.default_rng(3)
    q = rng.uniform(model.limits.lower, model.limits.upper)
    q_full = pin.neutral(full)
    for name, value in zip(COMAN_JOINTS, q, strict=True):
        q_full[full.idx_qs[full.getJointId(name)]] = value
    pin.framesForwardKinematics(full, data, q_full)
    hand = data.oMf[full.getFrameId('RBall')]
    target, turn = np.array([0.3, -0.2, 0.1]), pin.exp3(np.array([0.3, -0.5, 0.2]))
    term = {'x_a': rng.normal(size=6)}
    view = MarkerInput(q, np.zeros(7, dtype=bool), target, term, frames=True,
                       target_rotation=turn)  # fmt: skip
    scene = ArmMarkers(model, style).scene(view)
    assert [a.name for a in scene.axes] == [
        'hand_x',
        'hand_y',
        'hand_z',
        'target_x',
        'target_y',
        'target_z',
    ]
    for c in range(3):
        np.testing.assert_allclose(scene.axes[c].start, hand.translation, atol=1e-12)
        along = scene.axes[c].end - scene.axes[c].start
        np.testing.assert_allclose(along, style.axis_length * hand.rotation[:, c], atol=1e-12)
        along = scene.axes[3 + c].end - target
        np.testing.assert_allclose(along, style.axis_length * turn[:, c], atol=1e-12)
    (arrow,) = scene.arrows
    np.testing.assert_allclose(arrow.end - arrow.start, style.arrow_scale * term['x_a'][:3])
    array = deserialize_message(marker_array_cdr(scene, 5), MarkerArray)
    frames = [m for m in array.markers if m.ns == 'frames']
    assert [m.type for m in frames] == [Marker.ARROW] * 6
    for m, a in zip(frames, scene.axes, strict=True):
        got = np.array([[p.x, p.y, p.z] for p in m.points])
        np.testing.assert_allclose(got, [a.start, a.end], atol=1e-12)
    plain = ArmMarkers(model, style).scene(MarkerInput(q, np.zeros(7, dtype=bool), target))
    array = deserialize_message(marker_array_cdr(plain, 5), MarkerArray)
    assert [m.action for m in array.markers if m.ns == 'frames'] == [Marker.DELETE] * 6
