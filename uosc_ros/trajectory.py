"""Task-space references: a held point and the paper's triangle in the y–z plane (Fig. 5)."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Protocol

import numpy as np
from scipy.interpolate import CubicSpline

from uosc_ros.types import TaskTarget


class Trajectory(Protocol):
    """A task reference: position, velocity and acceleration at time t [s]."""

    def sample(self, t: float) -> TaskTarget: ...


class HoldPosition:
    """Regulation to a fixed point (eq. 11 with ẋ_d = ẍ_d = 0)."""

    def __init__(self, x: np.ndarray | Sequence[float]) -> None:
        self._target = TaskTarget(np.array(x, dtype=float))

    def sample(self, t: float) -> TaskTarget:
        return self._target


class OrientedTrajectory:
    """A position trajectory with a fixed hand orientation R_d (the pose task's targets);
    a target the wrapped trajectory repeats (a held point) is oriented once."""

    def __init__(self, trajectory: Trajectory, rotation: np.ndarray) -> None:
        self._trajectory, self._rotation = trajectory, rotation
        self._cache: tuple[TaskTarget, TaskTarget] | None = None

    def sample(self, t: float) -> TaskTarget:
        sampled = self._trajectory.sample(t)
        if self._cache is None or self._cache[0] is not sampled:
            self._cache = (sampled, dataclasses.replace(sampled, rotation=self._rotation))
        return self._cache[1]


class TriangleTrajectory:
    """A triangle in the y–z plane through the start point, x held constant (Fig. 5).

    The corners are the start, ``side`` along −y, and the apex above their midpoint; a
    clamped cubic spline through them (zero velocity at start and end) gives x_d, ẋ_d, ẍ_d
    over ``duration`` seconds, each edge taking a third. Before ``t_start`` and after the
    end, the reference holds the start point.

    :param start: start (and end) point [m].
    :param side: edge length of the triangle [m].
    :param duration: time to draw it [s].
    :param t_start: time at which drawing starts [s].
    """

    def __init__(
        self,
        start: np.ndarray | Sequence[float],
        side: float = 0.1,
        duration: float = 3.0,
        t_start: float = 0.0,
    ) -> None:
        p0 = np.array(start, dtype=float)
        corners = np.array(
            [
                p0,
                p0 + [0.0, -side, 0.0],
                p0 + [0.0, -0.5 * side, side * np.sqrt(3.0) / 2.0],
                p0,
            ]
        )
        self.start = p0
        self.t_start = t_start
        self.duration = duration
        self.corners = corners
        self._spline = CubicSpline(
            np.linspace(0.0, duration, len(corners)), corners, bc_type='clamped'
        )
        self._velocity = self._spline.derivative(1)
        self._acceleration = self._spline.derivative(2)
        self._hold = TaskTarget(p0.copy())

    def sample(self, t: float) -> TaskTarget:
        s = t - self.t_start
        if s <= 0.0 or s >= self.duration:
            return self._hold
        return TaskTarget(
            np.asarray(self._spline(s)),
            np.asarray(self._velocity(s)),
            np.asarray(self._acceleration(s)),
        )
