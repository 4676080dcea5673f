"""Rigid-body model of a fixed-base serial arm on Pinocchio, and its per-tick state.

``RobotModel`` loads any fixed-base serial URDF, keeps the joints it is given (others are
locked at zero), and fills a preallocated ``RobotState`` once per tick with everything the
controllers need: A, b, g (eq. 1), the task Jacobian J, J̇q̇, and the end-effector pose and
velocity. Nothing in here depends on ROS.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Literal

import numpy as np
import pinocchio as pin

from uosc_ros.errors import ConfigError, MalformedInputError
from uosc_ros.jit import kernel
from uosc_ros.types import JointLimits, RobotState

TaskKind = Literal['position', 'pose']
_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


class RobotModel:
    """Pinocchio model of a fixed-base serial arm with one end-effector frame.

    :param urdf: path of the URDF file.
    :param ee_frame: name of the controlled frame (a link or a fixed-joint frame).
    :param joint_names: the controlled joints, in the order used for every array; joints of
        the URDF that are not listed are locked at zero. ``None`` keeps all of them.
    :param task: ``'position'`` (3 rows, the paper's task) or ``'pose'`` (6 rows).
    """

    def __init__(
        self,
        urdf: str | Path,
        ee_frame: str,
        joint_names: Sequence[str] | None = None,
        task: TaskKind = 'position',
    ) -> None:
        full = pin.buildModelFromUrdf(str(urdf))
        names = list(full.names)[1:]
        if joint_names is None:
            joint_names = names
        unknown = [j for j in joint_names if j not in names]
        if unknown:
            raise ConfigError(f'joints {unknown} are not in {urdf}; it has {names}')
        if len(set(joint_names)) != len(joint_names):
            raise ConfigError(f'duplicated joint names in {list(joint_names)}')
        locked = [full.getJointId(j) for j in names if j not in joint_names]
        model = pin.buildReducedModel(full, locked, pin.neutral(full)) if locked else full
        for j in model.joints[1:]:
            if j.nq != 1 or j.nv != 1:
                raise ConfigError('only 1-DoF joints (revolute/prismatic) are supported')
        order = [model.getJointId(j) for j in joint_names]
        if order != sorted(order):
            raise ConfigError(
                f'joint_names must follow the kinematic order of the URDF: '
                f'{[model.names[i] for i in sorted(order)]}'
            )
        if not model.existFrame(ee_frame):
            raise ConfigError(f'frame {ee_frame!r} is not in {urdf}')
        if task not in ('position', 'pose'):
            raise ConfigError(f'task must be position or pose, not {task!r}')
        self.model = model
        self.data = model.createData()
        self.joint_names: tuple[str, ...] = tuple(joint_names)
        self.ee_frame = ee_frame
        self.ee_frame_id = model.getFrameId(ee_frame)
        self.task: TaskKind = task
        self.task_dim = 3 if task == 'position' else 6
        self.nv = model.nv
        self.limits = JointLimits(
            lower=np.array(model.lowerPositionLimit, dtype=float),
            upper=np.array(model.upperPositionLimit, dtype=float),
            velocity=np.array(model.velocityLimit, dtype=float),
            effort=np.array(model.effortLimit, dtype=float),
        )
        self._zero = np.zeros(self.nv)
        self._q_in = np.zeros(self.nv)  # validation scratch of update()
        self._v_in = np.zeros(self.nv)

    def new_state(self) -> RobotState:
        """Allocate a state to be filled by :meth:`update`."""
        return RobotState.allocate(self.nv, self.task_dim)

    def check_joint_vectors(self, q: np.ndarray, v: np.ndarray) -> None:
        """Raise ``MalformedInputError`` unless q and v are finite vectors of length k."""
        for name, arr in (('q', q), ('v', v)):
            if np.shape(arr) != (self.nv,):
                raise MalformedInputError(
                    f'{name} must have shape ({self.nv},), got {np.shape(arr)}'
                )
            if not np.all(np.isfinite(arr)):
                raise MalformedInputError(f'{name} contains NaN or Inf: {arr}')

    def update(self, state: RobotState, q: np.ndarray, v: np.ndarray, stamp: float = 0.0) -> None:
        """Fill ``state`` for configuration q [rad] and velocity v [rad/s].

        One pass of CRBA, RNEA (b + g and g), the joint Jacobians and a forward-kinematics
        pass with zero acceleration, whose classical frame acceleration is J̇q̇.
        """
        if np.shape(q) != (self.nv,) or np.shape(v) != (self.nv,):
            self.check_joint_vectors(q, v)
        # Validate in scratch buffers: a rejected measurement must leave ``state`` (the last
        # good tick, which the safe torque is computed from) untouched.
        try:
            np.copyto(self._q_in, q, casting='same_kind')
            np.copyto(self._v_in, v, casting='same_kind')
        except (TypeError, ValueError) as exc:
            raise MalformedInputError(f'q and v must be real vectors: {exc}') from exc
        if not all_finite(self._q_in, self._v_in):
            self.check_joint_vectors(q, v)
        np.copyto(state.q, self._q_in)
        np.copyto(state.v, self._v_in)
        model, data = self.model, self.data
        state.stamp = stamp
        m_upper = pin.crba(model, data, state.q)
        nle = pin.nonLinearEffects(model, data, state.q, state.v)
        grav = pin.computeGeneralizedGravity(model, data, state.q)
        # Kinematics with q̈ = 0: the frame's classical acceleration is J̇q̇.
        pin.forwardKinematics(model, data, state.q, state.v, self._zero)
        pin.computeJointJacobians(model, data, state.q)
        placement = pin.updateFramePlacement(model, data, self.ee_frame_id)
        jac = pin.getFrameJacobian(model, data, self.ee_frame_id, _LWA)
        acc = pin.getFrameClassicalAcceleration(model, data, self.ee_frame_id, _LWA)
        fill_dynamics(
            m_upper, nle, grav, jac, state.v, state.A, state.b, state.g, state.h, state.J, state.xd
        )
        state.x[:] = placement.translation
        state.rotation[:] = placement.rotation
        state.jdot_qdot[:3] = acc.linear
        if self.task_dim == 6:
            state.jdot_qdot[3:] = acc.angular

    def forward_dynamics(self, q: np.ndarray, v: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """Joint acceleration q̈ [rad/s²] of the model under torque tau (Pinocchio's ABA)."""
        return np.array(pin.aba(self.model, self.data, q, v, tau))

    def gravity_torque(self, q: np.ndarray) -> np.ndarray:
        """Gravity torque g(q) [N·m] (Pinocchio's RNEA with q̇ = q̈ = 0)."""
        return np.array(pin.computeGeneralizedGravity(self.model, self.data, q))

    def ee_position(self, q: np.ndarray) -> np.ndarray:
        """End-effector position [m] at configuration q."""
        pin.framesForwardKinematics(self.model, self.data, q)
        return np.array(self.data.oMf[self.ee_frame_id].translation)

    def ee_placement(self, q: np.ndarray) -> pin.SE3:
        """End-effector pose in the base frame at configuration q (a copy)."""
        pin.framesForwardKinematics(self.model, self.data, q)
        return pin.SE3(self.data.oMf[self.ee_frame_id])

    def ee_rotation(self, q: np.ndarray) -> np.ndarray:
        """End-effector orientation (3, 3) in the base frame at configuration q."""
        pin.framesForwardKinematics(self.model, self.data, q)
        return np.array(self.data.oMf[self.ee_frame_id].rotation)


def _vectors(k: int = 7) -> tuple[np.ndarray, np.ndarray]:
    return np.zeros(k), np.zeros(k)


@kernel(example=_vectors)
def all_finite(a: np.ndarray, b: np.ndarray) -> bool:
    """True when every entry of both vectors is finite."""
    for x in a:
        if not np.isfinite(x):
            return False
    for x in b:
        if not np.isfinite(x):
            return False
    return True


def _fill_example(k: int = 7, n: int = 3) -> tuple[np.ndarray, ...]:
    return (np.eye(k), np.zeros(k), np.zeros(k), np.zeros((6, k)), np.zeros(k), np.eye(k),
            np.zeros(k), np.zeros(k), np.zeros(k), np.zeros((n, k)), np.zeros(n))  # fmt: skip


@kernel(example=_fill_example)
def fill_dynamics(
    m_upper: np.ndarray,
    nle: np.ndarray,
    grav: np.ndarray,
    jac6: np.ndarray,
    v: np.ndarray,
    A: np.ndarray,
    b: np.ndarray,
    g: np.ndarray,
    h: np.ndarray,
    J: np.ndarray,
    xd: np.ndarray,
) -> None:
    """Copy Pinocchio's outputs into a state: A symmetric from CRBA's upper triangle,
    b = nle − g, J = the first n rows of the 6×k frame Jacobian, ẋ = J q̇."""
    k = A.shape[0]
    for i in range(k):
        for j in range(i, k):
            A[i, j] = m_upper[i, j]
            A[j, i] = m_upper[i, j]
        h[i] = nle[i]
        g[i] = grav[i]
        b[i] = nle[i] - grav[i]
    n = J.shape[0]
    for r in range(n):
        s = 0.0
        for c in range(k):
            J[r, c] = jac6[r, c]
            s += jac6[r, c] * v[c]
        xd[r] = s


def quaternion_xyzw(rotation: np.ndarray) -> np.ndarray:
    """The unit quaternion (x, y, z, w), w ≥ 0 (ROS order), of a rotation matrix (3, 3).

    Shepperd's method: the square root is taken of the largest of 4w², 4x², 4y², 4z² (from
    the trace and the diagonal), so no division is by a small number. Plain NumPy:
    ``pinocchio.Quaternion(R)`` of Pinocchio 4.0 keeps ~76 bytes per call, which at 1 kHz
    is a leak.
    """
    m = np.asarray(rotation, dtype=float)
    m00, m11, m22 = m[0, 0], m[1, 1], m[2, 2]
    trace = m00 + m11 + m22
    if trace >= max(m00, m11, m22):
        s = 2.0 * math.sqrt(max(1.0 + trace, 0.0))
        q = ((m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, 0.25 * s)
    elif m00 >= m11 and m00 >= m22:
        s = 2.0 * math.sqrt(max(1.0 + m00 - m11 - m22, 0.0))
        q = (0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s, (m[2, 1] - m[1, 2]) / s)
    elif m11 >= m22:
        s = 2.0 * math.sqrt(max(1.0 - m00 + m11 - m22, 0.0))
        q = ((m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s, (m[0, 2] - m[2, 0]) / s)
    else:
        s = 2.0 * math.sqrt(max(1.0 - m00 - m11 + m22, 0.0))
        q = ((m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s, (m[1, 0] - m[0, 1]) / s)
    out = np.array(q)
    out /= np.linalg.norm(out)
    return -out if out[3] < 0.0 else out
