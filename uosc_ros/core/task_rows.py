"""A pose task on some of its rows (``task.rows``, the idea of TSID's ``setMask``).

The model fills the six pose rows every tick; a masked task takes the selected rows
(indices into x y z rx ry rz) into a state of its own, and every law runs on those m rows
(eq. 11, eq. 4–16, the paper's QP, the dynamics QP). What the tick hands out is on all six
rows again, so that every reader (the supervisor, the pose topics, the recorder) sees the
shape of the pose task:

* ẍ* and ẍ′ are 0 on a row outside the task (it is not commanded);
* of eq. 25, ẍ_a = ẍ_u1 = ẍ_u2 = 0 there (eq. 25 splits a task's reference) and J̇q̇ is
  the row's own, so their sum is J̇q̇;
* the prediction J A⁻¹(Γ − b − g) + J̇q̇ is the row's physical acceleration under the torque
  sent, as on the task's rows.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from uosc_ros.task_space import POSE_ROWS
from uosc_ros.types import Decomposition, RobotState


class MaskedRows:
    """The selected rows of a pose state, copied into preallocated arrays each tick.

    :param pose_state: the model's 6-row state; the masked state shares its q, q̇, A, b, g,
        h, x and R arrays and has J, J̇q̇ and J q̇ of its own.
    :param indices: the task's rows, increasing, a strict subset of 0–5.
    """

    def __init__(self, pose_state: RobotState, indices: tuple[int, ...]) -> None:
        self.indices = np.array(indices, dtype=np.intp)
        m, k = self.indices.size, pose_state.nv
        self._pose = pose_state
        self.state = dataclasses.replace(
            pose_state, J=np.empty((m, k)), jdot_qdot=np.empty(m), xd=np.empty(m)
        )

    def fill(self) -> RobotState:
        """The task's rows of the pose state as it is now (J, J̇q̇, J q̇ and the stamp)."""
        pose, state, idx = self._pose, self.state, self.indices
        np.take(pose.J, idx, axis=0, out=state.J)
        np.take(pose.jdot_qdot, idx, out=state.jdot_qdot)
        np.take(pose.xd, idx, out=state.xd)
        state.stamp = pose.stamp
        return state

    def expand(self, rows: np.ndarray) -> np.ndarray:
        """A vector on the task's rows as six pose rows, 0 on the rows outside the task."""
        out = np.zeros(POSE_ROWS)
        out[self.indices] = rows
        return out

    def decomposition(self, task: Decomposition, tau: np.ndarray) -> Decomposition:
        """Eq. 25 of the task's rows (``task``) on all six pose rows (see the module): the
        rows outside get ẍ_a = ẍ_u1 = ẍ_u2 = 0, their J̇q̇, and J A⁻¹(Γ − b − g) + J̇q̇."""
        pose, idx = self._pose, self.indices
        jdot_qdot = pose.jdot_qdot.copy()
        predicted = pose.J @ np.linalg.solve(pose.A, tau - pose.h) + jdot_qdot
        predicted[idx] = task.x_dd_predicted  # the kernel's figures on the task's rows
        eq25 = jdot_qdot.copy()
        eq25[idx] = task.x_dd_eq25
        return Decomposition(
            self.expand(task.x_a), self.expand(task.x_u1), self.expand(task.x_u2),
            jdot_qdot, eq25, predicted,
        )  # fmt: skip
