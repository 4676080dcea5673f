"""``visualization_msgs/MarkerArray`` from an :class:`~uosc_ros.visualization.markers.ArmScene`.

One array per scene, in the scene's frame (``world``), with fixed namespaces and ids so that
RViz and Foxglove update the markers in place:

========== ===== ============== =====================================================
namespace  id    type           what
========== ===== ============== =====================================================
links      0     LINE_LIST      a segment per link, joint origin to joint origin
joints     0     SPHERE_LIST    one sphere per joint, coloured by its condition
failed     i     TEXT           the name of failed joint i above it (DELETE when not)
hand       0     SPHERE         the end-effector frame's origin
path       0     LINE_STRIP     the hand's recent path
target     0     SPHERE         the goal (DELETE when there is none)
eq25       i     ARROW          term ``TERM_NAMES[i]`` at the hand (DELETE when absent)
========== ===== ============== =====================================================
"""

from __future__ import annotations

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray

from uosc_ros.visualization.markers import TERM_NAMES, ArmScene, JointCondition, Rgba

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


def _color(c: Rgba) -> ColorRGBA:
    return ColorRGBA(r=float(c.r), g=float(c.g), b=float(c.b), a=float(c.a))


def _point(p: np.ndarray) -> Point:
    return Point(x=float(p[0]), y=float(p[1]), z=float(p[2]))


def _marker(scene: ArmScene, stamp: Time, ns: str, marker_id: int, kind: int) -> Marker:
    m = Marker(ns=ns, id=marker_id, type=kind, action=Marker.ADD)
    m.header.frame_id = scene.frame
    m.header.stamp = stamp
    m.pose.orientation.w = 1.0
    return m


def _deleted(scene: ArmScene, stamp: Time, ns: str, marker_id: int) -> Marker:
    m = _marker(scene, stamp, ns, marker_id, Marker.SPHERE)
    m.action = Marker.DELETE
    return m


def scene_to_marker_array(scene: ArmScene, stamp: Time) -> MarkerArray:
    """The markers of ``scene`` (see the module's table), stamped ``stamp``."""
    style = scene.style
    out: list[Marker] = []
    links = _marker(scene, stamp, 'links', 0, Marker.LINE_LIST)
    links.scale.x = style.link_width
    links.color = _color(style.link_color)
    links.points = [_point(p) for segment in scene.links for p in segment]
    out.append(links)

    joints = _marker(scene, stamp, 'joints', 0, Marker.SPHERE_LIST)
    joints.scale.x = joints.scale.y = joints.scale.z = 2.0 * style.joint_radius
    joints.color = _color(style.link_color)
    joints.points = [_point(j.center) for j in scene.joints]
    joints.colors = [_color(j.color) for j in scene.joints]
    out.append(joints)
    for i, joint in enumerate(scene.joints):
        if joint.condition is JointCondition.FAILED:
            label = _marker(scene, stamp, 'failed', i, Marker.TEXT_VIEW_FACING)
            label.pose.position = _point(joint.center)
            label.pose.position.z += 2.5 * style.joint_radius
            label.scale.z = 1.5 * style.joint_radius
            label.color = _color(joint.color)
            label.text = f'{joint.name} failed'
            out.append(label)
        else:
            out.append(_deleted(scene, stamp, 'failed', i))

    hand = _marker(scene, stamp, 'hand', 0, Marker.SPHERE)
    hand.pose.position = _point(scene.hand)
    hand.scale.x = hand.scale.y = hand.scale.z = 2.0 * style.hand_radius
    hand.color = _color(style.hand_color)
    out.append(hand)

    path = _marker(scene, stamp, 'path', 0, Marker.LINE_STRIP)
    path.scale.x = style.path_width
    path.color = _color(style.path_color)
    path.points = [_point(p) for p in scene.path]
    out.append(path)

    if scene.target is None:
        out.append(_deleted(scene, stamp, 'target', 0))
    else:
        target = _marker(scene, stamp, 'target', 0, Marker.SPHERE)
        target.pose.position = _point(scene.target)
        target.scale.x = target.scale.y = target.scale.z = 2.0 * style.target_radius
        target.color = _color(style.target_color)
        out.append(target)

    arrows = {arrow.name: arrow for arrow in scene.arrows}
    names = list(TERM_NAMES) + sorted(set(arrows) - set(TERM_NAMES))
    for i, name in enumerate(names):
        arrow = arrows.get(name)
        if arrow is None:
            out.append(_deleted(scene, stamp, 'eq25', i))
            continue
        m = _marker(scene, stamp, 'eq25', i, Marker.ARROW)
        m.points = [_point(arrow.start), _point(arrow.end)]
        m.scale.x = style.arrow_width  # shaft diameter
        m.scale.y = 2.0 * style.arrow_width  # head diameter
        m.scale.z = 0.0  # head length: RViz's default share of the arrow
        m.color = _color(arrow.color)
        m.text = name
        out.append(m)
    return MarkerArray(markers=out)
