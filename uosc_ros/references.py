"""The task reference an operator sets: a held point, a new goal, or the paper's triangle.

ROS-free; the controller node feeds it from ``~/target`` and ``~/start_triangle``, the
supervisor asks it for the target of every tick.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np

from uosc_ros.config import ReferenceConfig, TaskSpace
from uosc_ros.core.controller import ControllerCore
from uosc_ros.trajectory import HoldPosition, Trajectory, TriangleTrajectory
from uosc_ros.types import TaskTarget


class ReferenceGenerator:
    """Holds the hand where it is at the first state, until told otherwise.

    :param config: the triangle's size and duration.
    :param ee_position: the hand position [m] at a configuration q (the model's).
    :param ee_rotation: the hand orientation at q, for the pose task (:mod:`uosc_ros.task_space`):
        the targets then carry an orientation, the one at the first state until a goal
        sets another; None: targets are positions only.
    """

    def __init__(
        self,
        config: ReferenceConfig,
        ee_position: Callable[[np.ndarray], np.ndarray],
        ee_rotation: Callable[[np.ndarray], np.ndarray] | None = None,
    ) -> None:
        self.config = config
        self._ee_position = ee_position
        self._ee_rotation = ee_rotation
        self._hold: np.ndarray | None = None
        self._rotation: np.ndarray | None = None  # R_d held (pose task)
        self._trajectory: Trajectory | None = None
        self._last: tuple[TaskTarget, TaskTarget] | None = None  # (sampled, oriented)

    def target(self, t: float, q: np.ndarray) -> TaskTarget:
        """The target at time t [s]; the first call holds the hand at configuration q."""
        if self._trajectory is None:
            self._hold = np.array(self._ee_position(q), dtype=float)
            self._trajectory = HoldPosition(self._hold)
            if self._ee_rotation is not None and self._rotation is None:
                self._rotation = np.array(self._ee_rotation(q), dtype=float)
        sampled = self._trajectory.sample(t)
        if self._rotation is None:
            return sampled
        if self._last is not None and self._last[0] is sampled:  # a held point: built once
            return self._last[1]
        oriented = TaskTarget(sampled.x, sampled.xd, sampled.xdd, self._rotation)
        self._last = (sampled, oriented)
        return oriented

    def set_target(
        self, x: Sequence[float] | np.ndarray, rotation: np.ndarray | None = None
    ) -> bool:
        """Regulate to point ``x`` [m] (eq. 11 with ẋ_d = ẍ_d = 0), and to orientation
        ``rotation`` (3, 3) when the targets carry one (None keeps the one held); False if
        either is invalid (nothing changes then)."""
        try:
            arr = np.asarray(x, dtype=float)
            valid = arr.shape == (3,) and bool(np.all(np.isfinite(arr)))
            if valid and rotation is not None:
                TaskTarget(arr, rotation=rotation)  # the rotation's checks
        except (TypeError, ValueError):  # MalformedInputError is a ValueError
            valid = False
        if not valid:
            return False
        self._hold = arr.copy()
        self._trajectory = HoldPosition(arr)
        if rotation is not None and self._ee_rotation is not None:
            self._rotation = np.array(rotation, dtype=float)
            self._last = None
        return True

    def start_triangle(self, t_now: float) -> bool:
        """Draw the Fig. 5 triangle from the current hold point, starting at ``t_now`` [s];
        False before the first state (no hold point yet) or for a non-finite time."""
        if self._hold is None or not math.isfinite(t_now):
            return False
        cfg = self.config
        self._trajectory = TriangleTrajectory(
            self._hold, cfg.triangle_side, cfg.triangle_duration, t_start=t_now
        )
        return True

    @property
    def hold_rotation(self) -> np.ndarray | None:
        """The orientation held (pose task), None for position targets or before the first
        state."""
        return None if self._rotation is None else self._rotation.copy()

    @property
    def hold_point(self) -> np.ndarray | None:
        """The point held (the triangle's start while drawing), None before the first state."""
        return None if self._hold is None else self._hold.copy()


def reference_for(core: ControllerCore) -> ReferenceGenerator:
    """The operator's reference for ``core``: orientations too when its task is the pose."""
    model, config = core.model, core.config
    rotation = model.ee_rotation if config.task.space is TaskSpace.POSE else None
    return ReferenceGenerator(config.reference, model.ee_position, rotation)
