"""Rigid-body model of a fixed-base serial arm on Pinocchio, and its per-tick state.

``RobotModel`` loads any fixed-base serial URDF, keeps the joints it is given (others are
locked at zero), and fills a preallocated ``RobotState`` once per tick with everything the
controllers need: A, b, g (eq. 1), the task Jacobian J, J̇q̇, and the end-effector pose and
velocity. Nothing in here depends on ROS.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
import pinocchio as pin

from uosc_ros import _kernels
from uosc_ros.errors import ConfigError, MalformedInputError

TaskKind = Literal['position', 'pose']
_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


@dataclass(frozen=True)
class JointLimits:
    """Limits of the controlled joints, in joint order [rad, rad/s, N·m]."""

    lower: np.ndarray
    upper: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray


@dataclass
class RobotState:
    """Configuration-dependent quantities of one tick, computed once by ``RobotModel.update``.

    Shapes: k joints, n task rows (3 for a position task, 6 for a pose task, linear rows
    first). Arrays are preallocated and overwritten in place every tick.
    """

    q: np.ndarray  # [rad] (k,)
    v: np.ndarray  # [rad/s] (k,)
    A: np.ndarray  # joint-space inertia, symmetric (k, k)
    b: np.ndarray  # Coriolis/centrifugal torque [N·m] (k,)
    g: np.ndarray  # gravity torque [N·m] (k,)
    h: np.ndarray  # b + g [N·m] (k,)
    J: np.ndarray  # task Jacobian in the base frame (n, k)
    jdot_qdot: np.ndarray  # J̇q̇, the task bias acceleration [m/s²] (n,)
    x: np.ndarray  # end-effector position in the base frame [m] (3,)
    rotation: np.ndarray  # end-effector orientation in the base frame (3, 3)
    xd: np.ndarray  # task velocity J q̇ (n,)
    stamp: float = 0.0  # [s] time of the measurement the state was computed from
    extras: dict[str, np.ndarray] = field(default_factory=dict)

    @property
    def nv(self) -> int:
        return int(self.q.shape[0])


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
        k, n = self.nv, self.task_dim
        return RobotState(
            q=np.zeros(k),
            v=np.zeros(k),
            A=np.eye(k),
            b=np.zeros(k),
            g=np.zeros(k),
            h=np.zeros(k),
            J=np.zeros((n, k)),
            jdot_qdot=np.zeros(n),
            x=np.zeros(3),
            rotation=np.eye(3),
            xd=np.zeros(n),
        )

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
        if not _kernels.all_finite(self._q_in, self._v_in):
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
        _kernels.fill_dynamics(
            m_upper,
            nle,
            grav,
            jac,
            state.v,
            state.A,
            state.b,
            state.g,
            state.h,
            state.J,
            state.xd,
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
