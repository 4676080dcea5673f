"""``visualization_msgs/MarkerArray`` of an :class:`~uosc_ros.visualization.markers.ArmScene`,
as its serialised (CDR) bytes, without ROS.

The controller node publishes these bytes as they are (a raw publish) and the offline
runner writes them to its MCAP recordings, so both carry the same markers. One array per
scene, in the scene's frame (``world``), with fixed namespaces and ids so that RViz and
Foxglove update the markers in place:

========== ===== ============== =====================================================
namespace  id    type           what
========== ===== ============== =====================================================
links      0     LINE_LIST      a segment per link, joint origin to joint origin
joints     0     SPHERE_LIST    one sphere per joint, coloured by its condition
failed     i     TEXT           the name of failed joint i above it (DELETE when not)
hand       0     SPHERE         the end-effector frame's origin
path       0     LINE_STRIP     the hand's recent path
target     0     SPHERE         the reference (DELETE when there is none)
eq25       i     ARROW          term ``TERM_NAMES[i]`` at the hand (DELETE when absent)
frames     i     ARROW          axis ``AXIS_NAMES[i]``: hand then target x y z (pose task)
========== ===== ============== =====================================================
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from uosc_ros.recording.cdr import CdrWriter
from uosc_ros.visualization.markers import TERM_NAMES, ArmScene, JointCondition, Rgba

AXIS_NAMES = ('hand_x', 'hand_y', 'hand_z', 'target_x', 'target_y', 'target_z')

TYPE_NAME = 'visualization_msgs/msg/MarkerArray'
# visualization_msgs/Marker constants
ARROW, SPHERE, LINE_STRIP, LINE_LIST, SPHERE_LIST, TEXT_VIEW_FACING = 0, 2, 4, 5, 7, 9
ADD, DELETE = 0, 2
_NO_POINTS = np.zeros((0, 3))
_IDENTITY = (0.0, 0.0, 0.0, 1.0)  # quaternion x, y, z, w


@dataclass(frozen=True)
class MarkerFields:
    """The fields of one Marker that the scene sets (the others are zero or empty)."""

    ns: str
    id: int
    type: int
    action: int = ADD
    position: tuple[float, float, float] = (0.0, 0.0, 0.0)  # [m] of the pose
    scale: tuple[float, float, float] = (0.0, 0.0, 0.0)  # [m]
    color: Rgba = Rgba(0.0, 0.0, 0.0, 0.0)
    points: np.ndarray = field(default_factory=lambda: _NO_POINTS)  # [m] (n, 3)
    colors: tuple[Rgba, ...] = ()
    text: str = ''


def _rgba(c: Rgba) -> tuple[float, float, float, float]:
    return (float(c.r), float(c.g), float(c.b), float(c.a))


def write_marker(w: CdrWriter, m: MarkerFields, frame: str, stamp_ns: int) -> None:
    """One visualization_msgs/Marker, in the order of its ``.msg``."""
    w.header(stamp_ns, frame)
    w.string(m.ns)
    w.int32(m.id)
    w.int32(m.type)
    w.int32(m.action)
    w.float64s((*m.position, *_IDENTITY))  # pose: position, orientation
    w.float64s(m.scale)
    w.float32s(_rgba(m.color))
    w.time(0)  # lifetime: forever
    w.boolean(False)  # frame_locked
    w.sequence(len(m.points))
    if len(m.points):
        w.float64s(m.points)
    w.sequence(len(m.colors))
    for c in m.colors:
        w.float32s(_rgba(c))
    w.string('')  # texture_resource
    w.header(0, '')  # texture: sensor_msgs/CompressedImage (header, format, data)
    w.string('')
    w.octets(b'')
    w.sequence(0)  # uv_coordinates
    w.string(m.text)
    w.string('')  # mesh_resource
    w.string('')  # mesh_file: filename, data
    w.octets(b'')
    w.boolean(False)  # mesh_use_embedded_materials


def _xyz(p: np.ndarray) -> tuple[float, float, float]:
    return (float(p[0]), float(p[1]), float(p[2]))


def scene_markers(scene: ArmScene) -> list[MarkerFields]:
    """The markers of ``scene`` (see the module's table)."""
    style = scene.style
    d_joint, d_hand = 2.0 * style.joint_radius, 2.0 * style.hand_radius
    out = [
        MarkerFields('links', 0, LINE_LIST, scale=(style.link_width, 0.0, 0.0),
                     color=style.link_color, points=scene.links.reshape(-1, 3)),
        MarkerFields('joints', 0, SPHERE_LIST, scale=(d_joint, d_joint, d_joint),
                     color=style.link_color, points=np.array([j.center for j in scene.joints]),
                     colors=tuple(j.color for j in scene.joints)),
    ]  # fmt: skip
    for i, joint in enumerate(scene.joints):
        if joint.condition is JointCondition.FAILED:
            above = joint.center + np.array([0.0, 0.0, 2.5 * style.joint_radius])
            out.append(MarkerFields('failed', i, TEXT_VIEW_FACING, position=_xyz(above),
                                    scale=(0.0, 0.0, 1.5 * style.joint_radius),
                                    color=joint.color, text=f'{joint.name} failed'))  # fmt: skip
        else:
            out.append(MarkerFields('failed', i, SPHERE, DELETE))
    out.append(MarkerFields('hand', 0, SPHERE, position=_xyz(scene.hand),
                            scale=(d_hand, d_hand, d_hand), color=style.hand_color))  # fmt: skip
    out.append(MarkerFields('path', 0, LINE_STRIP, scale=(style.path_width, 0.0, 0.0),
                            color=style.path_color, points=scene.path))  # fmt: skip
    if scene.target is None:
        out.append(MarkerFields('target', 0, SPHERE, DELETE))
    else:
        d = 2.0 * style.target_radius
        out.append(MarkerFields('target', 0, SPHERE, position=_xyz(scene.target),
                                scale=(d, d, d), color=style.target_color))  # fmt: skip
    arrows = {arrow.name: arrow for arrow in scene.arrows}
    names = list(TERM_NAMES) + sorted(set(arrows) - set(TERM_NAMES))
    for i, name in enumerate(names):
        arrow = arrows.get(name)
        if arrow is None:
            out.append(MarkerFields('eq25', i, SPHERE, DELETE))
            continue
        # scale: shaft diameter, head diameter, head length (0: RViz's default share)
        out.append(MarkerFields('eq25', i, ARROW, scale=(style.arrow_width,
                                2.0 * style.arrow_width, 0.0), color=arrow.color,
                                points=np.array([arrow.start, arrow.end]), text=name))  # fmt: skip
    axes = {arrow.name: arrow for arrow in scene.axes}
    for i, name in enumerate(AXIS_NAMES):
        arrow = axes.get(name)
        if arrow is None:
            out.append(MarkerFields('frames', i, SPHERE, DELETE))
            continue
        out.append(MarkerFields('frames', i, ARROW, scale=(0.5 * style.arrow_width,
                                style.arrow_width, 0.0), color=arrow.color,
                                points=np.array([arrow.start, arrow.end]), text=name))  # fmt: skip
    return out


def marker_array_cdr(scene: ArmScene, stamp_ns: int) -> bytes:
    """The serialised MarkerArray of ``scene``, every marker stamped ``stamp_ns`` [ns]."""
    markers = scene_markers(scene)
    w = CdrWriter()
    w.sequence(len(markers))
    for m in markers:
        write_marker(w, m, scene.frame, stamp_ns)
    return w.bytes()
