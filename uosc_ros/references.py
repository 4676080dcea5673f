"""The task reference an operator sets: a held point, a new goal, or the paper's triangle.

ROS-free; the controller node feeds it from ``~/target`` and ``~/start_triangle``, the
supervisor asks it for the target of every tick.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np

from uosc_ros.config import ReferenceConfig
from uosc_ros.trajectory import HoldPosition, Trajectory, TriangleTrajectory
from uosc_ros.types import TaskTarget


class ReferenceGenerator:
    """Holds the hand where it is at the first state, until told otherwise.

    :param config: the triangle's size and duration.
    :param ee_position: the hand position [m] at a configuration q (the model's).
    """

    def __init__(
        self, config: ReferenceConfig, ee_position: Callable[[np.ndarray], np.ndarray]
    ) -> None:
        self.config = config
        self._ee_position = ee_position
        self._hold: np.ndarray | None = None
        self._trajectory: Trajectory | None = None

    def target(self, t: float, q: np.ndarray) -> TaskTarget:
        """The target at time t [s]; the first call holds the hand at configuration q."""
        if self._trajectory is None:
            self._hold = np.array(self._ee_position(q), dtype=float)
            self._trajectory = HoldPosition(self._hold)
        return self._trajectory.sample(t)

    def set_target(self, x: Sequence[float] | np.ndarray) -> bool:
        """Regulate to point ``x`` [m] (eq. 11 with ẋ_d = ẍ_d = 0); False if invalid."""
        try:
            arr = np.asarray(x, dtype=float)
            valid = arr.shape == (3,) and bool(np.all(np.isfinite(arr)))
        except (TypeError, ValueError):
            valid = False
        if not valid:
            return False
        self._hold = arr.copy()
        self._trajectory = HoldPosition(arr)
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
    def hold_point(self) -> np.ndarray | None:
        """The point held (the triangle's start while drawing), None before the first state."""
        return None if self._hold is None else self._hold.copy()
