"""The hand task's rows: the position (3, the paper's) or the pose (6), and its error.

Conventions, stated once for every layer:

* Rows are (x, y, z, then rotation about x, y, z), all in the world (base) frame: J is
  Pinocchio's LOCAL_WORLD_ALIGNED frame Jacobian, so J q̇ = (v, ω) with ω the hand's
  angular velocity in the world frame, and J̇q̇ = (a, α) its classical acceleration at
  q̈ = 0.
* The orientation error is e_o = log₃(R_d Rᵀ) [rad]: the rotation vector, in the world
  frame, that turns the hand's orientation R into the desired R_d (Pinocchio's ``log3``).
  For a small error ė_o = ω_d − ω, so eq. 11 on the orientation rows reads
  ω̇* = k_p,o e_o + k_v,o (ω_d − ω) + ω̇_d (the usual resolved-acceleration law; the
  exact derivative adds the Jacobian of log₃, which is I + O(|e_o|)).
* The pose task runs while every joint is actuated. After a failure the core runs the
  position rows alone (position first; the orientation is left to the null space), and a
  fault reaction's goal stays a position.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pinocchio as pin

from uosc_ros.types import RobotState, TaskTarget

POSITION_ROWS = 3
POSE_ROWS = 6


def position_rows(state: RobotState) -> RobotState:
    """The position task's state of a pose state: its first three task rows, as views.

    Filling ``state`` fills this one too, except ``stamp`` (a float): the caller copies it.
    """
    if state.J.shape[0] == POSITION_ROWS:
        return state
    return dataclasses.replace(
        state,
        J=state.J[:POSITION_ROWS],
        jdot_qdot=state.jdot_qdot[:POSITION_ROWS],
        xd=state.xd[:POSITION_ROWS],
    )


def orientation_error(rotation: np.ndarray, rotation_des: np.ndarray) -> np.ndarray:
    """e_o = log₃(R_d Rᵀ) [rad] (3,): the world-frame rotation vector from R to R_d."""
    return np.asarray(pin.log3(rotation_des @ rotation.T), dtype=float)


def angle_between(rotation: np.ndarray, rotation_des: np.ndarray) -> float:
    """|log₃(R_d Rᵀ)| [rad]: the angle of the rotation between two orientations."""
    return float(np.linalg.norm(orientation_error(rotation, rotation_des)))


def tilt_between(rotation: np.ndarray, rotation_des: np.ndarray) -> float:
    """The angle [rad] between the world vertical seen from two orientations (Rᵀ e_z and
    R_dᵀ e_z): zero exactly when R_d Rᵀ turns about the vertical alone (the error a mask
    of ``rz`` leaves to the task)."""
    a, b = rotation[2], rotation_des[2]
    return math.atan2(float(np.linalg.norm(np.cross(a, b))), float(a @ b))


class PoseReference:
    """The 6-row inputs of eq. 11 for one tick, preallocated: measured (x, ẋ) and desired
    (x_d, ẋ_d, ẍ_d), written so that the kernel's x_d − x is (x_d − x, log₃(R_d Rᵀ)).

    The measured vector's orientation entries are 0 and the desired one's hold e_o: the
    compiled eq. 11 then reads the same for both kinds of rows.
    """

    def __init__(self) -> None:
        self.x = np.zeros(POSE_ROWS)  # (x, 0)
        self.x_des = np.zeros(POSE_ROWS)  # (x_d, e_o)
        self.xd_des = np.zeros(POSE_ROWS)  # (v_d, ω_d)
        self.xdd_des = np.zeros(POSE_ROWS)  # (a_d, ω̇_d)

    def fill(self, x: np.ndarray, rotation: np.ndarray, target: TaskTarget) -> None:
        """Write this tick's vectors; a target without an orientation holds R (e_o = 0)."""
        self.x[:3] = x
        self.x_des[:3] = target.x
        if target.rotation is None:
            self.x_des[3:] = 0.0
        else:
            self.x_des[3:] = orientation_error(rotation, target.rotation)
        for out, given in ((self.xd_des, target.xd), (self.xdd_des, target.xdd)):
            out[: given.shape[0]] = given
            out[given.shape[0] :] = 0.0
