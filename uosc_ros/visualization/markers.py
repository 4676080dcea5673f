"""Marker geometry of the arm for a live 3-D view without TF (ROS-free).

From a :class:`~uosc_ros.model.RobotModel` and a configuration q, Pinocchio's forward
kinematics give the placement of every joint frame; the scene drawn from them, in the
model's base frame (``world``) [m]:

- **links**: one segment from each joint's origin to its child joint's origin, and from the
  last joint to the end-effector frame;
- **joints**: a sphere at each joint origin, coloured by state: failed (un-actuated) red,
  near a position limit (within ``limit_margin``) orange, otherwise grey;
- **hand** (the end-effector frame's origin) and its **recent path** (a bounded ring of
  the last ``path_length`` positions, one per :meth:`ArmMarkers.scene` call);
- **target**: the regulation goal, when given;
- **arrows** at the hand: the eq. 25 terms (ẍ_a, ẍ_u1, ẍ_u2, J̇q̇, predicted ẍ) [m/s²],
  each drawn as ``start = x``, ``end = x + arrow_scale · a`` [m per m/s²].

The kinematics use their own ``pinocchio.Data``: a scene never disturbs the controller's
model state. Meant for ≤ 30 Hz, off the 1 kHz path (a scene allocates its small arrays).
"""

from __future__ import annotations

import enum
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from uosc_ros.errors import MalformedInputError
from uosc_ros.model import RobotModel

TERM_NAMES = ('x_a', 'x_u1', 'x_u2', 'jdot_qdot', 'x_dd_predicted')  # eq. 25, as the topics


@dataclass(frozen=True)
class Rgba:
    """A colour, each channel in [0, 1]."""

    r: float
    g: float
    b: float
    a: float = 1.0


class JointCondition(enum.Enum):
    """How a joint is drawn."""

    ACTUATED = 'actuated'
    NEAR_LIMIT = 'near_limit'  # actuated, within limit_margin of a position limit
    FAILED = 'failed'  # un-actuated (free-swinging)


@dataclass(frozen=True)
class MarkerStyle:
    """Sizes [m], colours and scales of the scene."""

    link_width: float = 0.02
    joint_radius: float = 0.035
    hand_radius: float = 0.03
    target_radius: float = 0.04
    path_width: float = 0.005
    arrow_scale: float = 0.02  # [m per m/s²]
    arrow_width: float = 0.01
    axis_length: float = 0.08  # [m] of the hand's and the target's frame axes (pose task)
    axis_colors: tuple[Rgba, Rgba, Rgba] = (
        Rgba(0.9, 0.1, 0.1), Rgba(0.1, 0.8, 0.1), Rgba(0.1, 0.2, 0.95),
    )  # fmt: skip
    limit_margin: float = 0.05  # [rad]
    link_color: Rgba = Rgba(0.75, 0.75, 0.78)
    joint_colors: Mapping[JointCondition, Rgba] = field(
        default_factory=lambda: {
            JointCondition.ACTUATED: Rgba(0.35, 0.45, 0.55),
            JointCondition.NEAR_LIMIT: Rgba(1.0, 0.55, 0.0),
            JointCondition.FAILED: Rgba(0.9, 0.05, 0.05),
        }
    )
    hand_color: Rgba = Rgba(0.2, 0.6, 1.0)
    target_color: Rgba = Rgba(0.1, 0.8, 0.2, 0.6)
    path_color: Rgba = Rgba(0.2, 0.6, 1.0, 0.8)
    term_colors: Mapping[str, Rgba] = field(
        default_factory=lambda: {
            'x_a': Rgba(0.1, 0.8, 0.2),
            'x_u1': Rgba(0.1, 0.4, 1.0),
            'x_u2': Rgba(0.9, 0.1, 0.8),
            'jdot_qdot': Rgba(0.6, 0.6, 0.6),
            'x_dd_predicted': Rgba(1.0, 0.85, 0.1),
        }
    )


@dataclass(frozen=True)
class JointMarker:
    """A joint's sphere."""

    name: str
    center: np.ndarray  # [m] (3,) joint origin in the base frame
    condition: JointCondition
    color: Rgba


@dataclass(frozen=True)
class Arrow:
    """An eq. 25 vector drawn at the hand."""

    name: str  # one of TERM_NAMES (or the caller's own)
    start: np.ndarray  # [m] (3,)
    end: np.ndarray  # [m] (3,)
    color: Rgba


@dataclass(frozen=True)
class MarkerInput:
    """What one scene shows.

    :param q: joint positions [rad] (k,), in the model's joint order.
    :param unactuated: True for each failed joint (k,).
    :param target: the regulation goal [m] (3,), or None.
    :param accelerations: eq. 25 terms by name [m/s²] (3,) each (of a 6-row term its
        linear rows); non-finite ones are left out.
    :param frames: draw the hand's frame axes, and the target's when ``target_rotation``
        is given (the pose task).
    """

    q: np.ndarray
    unactuated: np.ndarray
    target: np.ndarray | None = None
    accelerations: Mapping[str, np.ndarray] = field(default_factory=dict)
    frames: bool = False
    target_rotation: np.ndarray | None = None


@dataclass(frozen=True)
class ArmScene:
    """Everything drawn, in the base frame [m]; arrays are copies the caller may keep."""

    frame: str  # the base frame's name (the URDF root link)
    links: np.ndarray  # (m, 2, 3) segment end points
    joints: tuple[JointMarker, ...]
    hand: np.ndarray  # (3,)
    path: np.ndarray  # (p, 3) oldest first, the hand included last
    target: np.ndarray | None  # (3,)
    arrows: tuple[Arrow, ...]
    style: MarkerStyle
    axes: tuple[Arrow, ...] = ()  # hand x y z, then the target's (``MarkerInput.frames``)


class HandPath:
    """The last ``capacity`` hand positions, in a preallocated ring."""

    def __init__(self, capacity: int) -> None:
        if capacity < 1:
            raise ValueError('the path needs a capacity of at least 1')
        self._ring = np.zeros((capacity, 3))
        self._next = 0
        self._count = 0

    def append(self, x: np.ndarray) -> None:
        self._ring[self._next] = x
        self._next = (self._next + 1) % self._ring.shape[0]
        self._count = min(self._count + 1, self._ring.shape[0])

    def points(self) -> np.ndarray:
        """The positions, oldest first (a copy)."""
        if self._count < self._ring.shape[0]:
            return self._ring[: self._count].copy()
        return np.roll(self._ring, -self._next, axis=0)

    def clear(self) -> None:
        self._next = self._count = 0


class ArmMarkers:
    """Builds :class:`ArmScene` s of one arm (see the module).

    :param frame: the name given to the model's base frame (Pinocchio's universe), which the
        packaged URDF's root link ``world`` is.
    """

    def __init__(
        self,
        model: RobotModel,
        style: MarkerStyle | None = None,
        path_length: int = 300,
        frame: str = 'world',
    ) -> None:
        self.model = model
        self.style = style or MarkerStyle()
        self.path = HandPath(path_length)
        self.frame = frame  # the name of Pinocchio's universe (the URDF's root link)
        self._data = model.model.createData()  # never the controller's data
        pmodel = model.model
        self.joint_ids = [pmodel.getJointId(name) for name in model.joint_names]
        self.parents = [int(pmodel.parents[j]) for j in self.joint_ids]

    def scene(self, view: MarkerInput) -> ArmScene:
        """The scene at ``view.q``; appends the hand position to the path.

        :raises MalformedInputError: q or the mask has the wrong shape, q is not finite, or
            the target is not a finite 3-vector.
        """
        k = self.model.nv
        q = np.asarray(view.q, dtype=float)
        una = np.asarray(view.unactuated, dtype=bool)
        if q.shape != (k,) or una.shape != (k,):
            raise MalformedInputError(f'q and unactuated must have {k} entries')
        if not np.all(np.isfinite(q)):
            raise MalformedInputError('q contains NaN or inf')
        target = None
        if view.target is not None:
            target = np.array(view.target, dtype=float)
            if target.shape != (3,) or not np.all(np.isfinite(target)):
                raise MalformedInputError('target must be a finite 3-vector')
        pmodel, data = self.model.model, self._data
        pin.forwardKinematics(pmodel, data, q)
        pin.updateFramePlacement(pmodel, data, self.model.ee_frame_id)
        origins = {j: np.array(data.oMi[j].translation) for j in self.joint_ids}
        hand = np.array(data.oMf[self.model.ee_frame_id].translation)
        segments = [
            (origins[parent], origins[j])
            for j, parent in zip(self.joint_ids, self.parents, strict=True)
            if parent in origins
        ]
        segments.append((origins[self.joint_ids[-1]], hand))
        links = np.array(segments, dtype=float).reshape(-1, 2, 3)
        style = self.style
        joints = []
        limits = self.model.limits
        for i, (name, j) in enumerate(zip(self.model.joint_names, self.joint_ids, strict=True)):
            if una[i]:
                condition = JointCondition.FAILED
            elif min(q[i] - limits.lower[i], limits.upper[i] - q[i]) < style.limit_margin:
                condition = JointCondition.NEAR_LIMIT
            else:
                condition = JointCondition.ACTUATED
            joints.append(JointMarker(name, origins[j], condition, style.joint_colors[condition]))
        arrows = []
        for name, value in view.accelerations.items():
            a = np.asarray(value, dtype=float)[:3]
            if a.shape != (3,) or not np.all(np.isfinite(a)):
                continue
            color = style.term_colors.get(name, Rgba(1.0, 1.0, 1.0))
            arrows.append(Arrow(name, hand.copy(), hand + style.arrow_scale * a, color))
        axes: list[Arrow] = []
        if view.frames:
            frames = [('hand', hand, np.array(data.oMf[self.model.ee_frame_id].rotation))]
            if target is not None and view.target_rotation is not None:
                frames.append(('target', target, np.asarray(view.target_rotation, float)))
            for label, origin, rotation in frames:
                for c, axis in enumerate('xyz'):
                    end = origin + style.axis_length * rotation[:, c]
                    axes.append(Arrow(f'{label}_{axis}', origin.copy(), end,
                                      style.axis_colors[c]))  # fmt: skip
        self.path.append(hand)
        return ArmScene(
            frame=self.frame,
            links=links,
            joints=tuple(joints),
            hand=hand,
            path=self.path.points(),
            target=target,
            arrows=tuple(arrows),
            style=style,
            axes=tuple(axes),
        )
