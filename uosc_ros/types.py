"""The data every layer of the package shares: arm state, actuation, targets, tick results.

Nothing here computes more than a shape check; the model fills :class:`RobotState`, the
control laws return :class:`SolveResult`, the core returns :class:`ControlOutput`.

Conventions (k joints, n task rows: 3 for the paper's position task, 6 for the pose): arrays
are float64 in joint order; a fault mask has 1.0 for an un-actuated (failed) joint and 0.0
otherwise; every torque vector has all k entries, exactly 0 on un-actuated joints (Γ = Sᵀ Γ_a,
eq. 2).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from enum import Enum
from typing import Protocol

import numpy as np

from uosc_ros.config.choices import Mode
from uosc_ros.errors import MalformedInputError


@dataclass(frozen=True)
class JointLimits:
    """Limits of the controlled joints, in joint order [rad, rad/s, N·m]."""

    lower: np.ndarray
    upper: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray


@dataclass
class RobotState:
    """Configuration-dependent quantities of one tick, filled once by ``RobotModel.update``.

    Arrays are preallocated and overwritten in place every tick (linear task rows first).
    """

    q: np.ndarray  # [rad] (k,)
    v: np.ndarray  # [rad/s] (k,)
    A: np.ndarray  # joint-space inertia, symmetric (k, k), eq. 1
    b: np.ndarray  # Coriolis/centrifugal torque [N·m] (k,)
    g: np.ndarray  # gravity torque [N·m] (k,)
    h: np.ndarray  # b + g [N·m] (k,)
    J: np.ndarray  # task Jacobian in the base frame (n, k)
    jdot_qdot: np.ndarray  # J̇q̇, the task bias acceleration [m/s²] (n,)
    x: np.ndarray  # end-effector position in the base frame [m] (3,)
    rotation: np.ndarray  # end-effector orientation in the base frame (3, 3)
    xd: np.ndarray  # task velocity J q̇ (n,)
    stamp: float = 0.0  # [s] time of the measurement the state was computed from

    @property
    def nv(self) -> int:
        return int(self.q.shape[0])

    @classmethod
    def allocate(cls, k: int, n: int) -> RobotState:
        """A state for k joints and an n-row task: A = I, everything else zero."""
        return cls(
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


@dataclass(frozen=True)
class Actuation:
    """Which joints still have actuation. ``unactuated[i]`` is True for a failed joint."""

    unactuated: np.ndarray  # bool (k,)
    actuated_idx: np.ndarray  # int (k − u,)
    unactuated_idx: np.ndarray  # int (u,)

    @classmethod
    def from_mask(cls, mask: Sequence[float] | np.ndarray, k: int) -> Actuation:
        """Build from a fault mask (1.0 = un-actuated, 0.0 = actuated) of length k.

        :raises MalformedInputError: wrong length, or a value other than 0 and 1.
        """
        arr = np.asarray(mask, dtype=float)
        if arr.shape != (k,):
            raise MalformedInputError(f'fault mask must have {k} entries, got {arr.shape}')
        if not np.all((arr == 0.0) | (arr == 1.0)):
            raise MalformedInputError(f'fault mask values must be 0 or 1, got {arr.tolist()}')
        failed = arr == 1.0
        return cls(
            unactuated=failed,
            actuated_idx=np.flatnonzero(~failed),
            unactuated_idx=np.flatnonzero(failed),
        )

    @classmethod
    def full(cls, k: int) -> Actuation:
        """All k joints actuated."""
        return cls.from_mask(np.zeros(k), k)

    @property
    def k(self) -> int:
        return int(self.unactuated.shape[0])

    @property
    def n_actuated(self) -> int:
        return int(self.actuated_idx.shape[0])

    @property
    def key(self) -> bytes:
        """Identifies the set of failed joints (a dictionary key)."""
        return self.unactuated.tobytes()

    def selection_matrix(self) -> np.ndarray:
        """S of eq. 2: the rows of the identity that belong to actuated joints."""
        return np.eye(self.k)[self.actuated_idx]

    def as_mask(self) -> np.ndarray:
        """The fault mask as floats (1.0 = un-actuated)."""
        return self.unactuated.astype(float)


_EYE3 = np.eye(3)


@dataclass(frozen=True)
class TaskTarget:
    """Desired hand position, velocity, acceleration in the base frame [m, m/s, m/s²], and
    for the pose task (:mod:`uosc_ros.task_space`) the orientation R_d.

    ``xd`` and ``xdd`` have 3 entries (linear) or 6 (linear, then angular [rad/s, rad/s²]);
    ``rotation`` is None when only the position is wanted (the pose task then holds the
    orientation the hand has).
    """

    x: np.ndarray
    xd: np.ndarray = field(default_factory=lambda: np.zeros(3))
    xdd: np.ndarray = field(default_factory=lambda: np.zeros(3))
    rotation: np.ndarray | None = None

    def __post_init__(self) -> None:
        # The compiled tick takes contiguous float64 vectors.
        for name, sizes in (('x', (3,)), ('xd', (3, 6)), ('xdd', (3, 6))):
            value = np.ascontiguousarray(getattr(self, name), dtype=float)
            if value.ndim != 1 or value.shape[0] not in sizes:
                raise MalformedInputError(
                    f'target {name} must have {" or ".join(map(str, sizes))} entries, '
                    f'got {value.shape}'
                )
            object.__setattr__(self, name, value)
        if self.rotation is not None:
            r = np.ascontiguousarray(self.rotation, dtype=float)
            if r.shape != (3, 3) or not np.all(np.isfinite(r)):
                raise MalformedInputError(f'target rotation must be a finite 3×3, got {r.shape}')
            if np.abs(r @ r.T - _EYE3).max() > 1e-6 or np.linalg.det(r) <= 0.0:
                raise MalformedInputError('target rotation must be a rotation matrix')
            object.__setattr__(self, 'rotation', r)


@dataclass(slots=True)
class Decomposition:
    """The terms of eq. 25 [m/s²] and the model's prediction of the task acceleration."""

    x_a: np.ndarray  # J SᵀS J̄ ẍ*, producible by the actuated joints
    x_u1: np.ndarray  # J (I − SᵀS) J̄ ẍ*, demanded of the un-actuated joints
    x_u2: np.ndarray  # −J A⁻¹ (I − P_a)(b + g)
    jdot_qdot: np.ndarray  # J̇q̇
    x_dd_eq25: np.ndarray  # ẍ_a + ẍ_u1 + ẍ_u2 + J̇q̇
    x_dd_predicted: np.ndarray  # J A⁻¹ (Γ − b − g) + J̇q̇ for the torque actually commanded


class SolveStatus(Enum):
    """How a control law found its torque."""

    SOLVED = 'solved'  # the law's closed form, or a QP solver's optimum
    SHORTCUT = 'shortcut'  # a QP's exact optimum found without calling the solver
    FALLBACK = 'fallback'  # no solution: the torque is the law's fallback command


@dataclass(slots=True)
class SolveResult:
    """One tick of a control law (``gravity``, ``osc``, ``qp``, ``dynamics_qp``).

    Every array is finite. ``tau`` is within the torque limits and exactly 0 on un-actuated
    joints; ``tau_raw`` is the same command before clipping (the fallback's, in a fallback).
    """

    tau: np.ndarray  # [N·m] (k,)
    tau_raw: np.ndarray  # [N·m] (k,)
    x_dd: np.ndarray  # [m/s²] (n,) the task acceleration commanded (ẍ* or the QP's ẍ′)
    status: SolveStatus
    detail: str = ''  # the solver's own status or the fallback's reason, for logs only
    cost: float = float('nan')  # the law's objective at the solution (nan: it has none)
    solve_time: float = 0.0  # [s]
    build_time: float = 0.0  # [s]
    iterations: int = 0

    @property
    def found(self) -> bool:
        """The law's solution, not a fallback."""
        return self.status is not SolveStatus.FALLBACK


class TickStatus(Enum):
    """What the core's tick did."""

    OK = 'ok'
    TASK_DROPPED = 'task_dropped'  # fewer actuated joints than task rows: safe torque
    SOLVER_FALLBACK = 'qp_fallback'  # the QP failed: its fallback command
    NON_FINITE_TORQUE = 'non_finite_torque'  # the law's torque was not finite: safe torque


@dataclass(slots=True)
class ControlOutput:
    """Everything one tick produced; ``tau`` is what may be sent to the arm."""

    tau: np.ndarray  # [N·m] (k,) finite, within limits, zero on un-actuated joints
    tau_raw: np.ndarray  # [N·m] (k,) the law's command before any clipping
    x_dd_ref: np.ndarray  # ẍ* of eq. 11 [m/s²]
    x_dd_cmd: np.ndarray  # the reference used in eq. 16 (ẍ′ in qp mode) [m/s²]
    decomposition: Decomposition
    x: np.ndarray  # measured end-effector position [m]
    x_des: np.ndarray  # its reference [m]
    mode: Mode  # the control law of the tick
    saturated: bool  # some raw torque exceeded its limit and was clipped
    status: TickStatus
    solution: SolveResult  # the law's result (TickStatus.TASK_DROPPED: the safe torque's)
    task_condition: float = 1.0  # condition number of Ĵ W⁻¹ Ĵᵀ
    compute_time: float = 0.0  # [s] of the whole tick
    plan_active: bool = False  # dynamics_qp tracked a fault plan this tick

    @property
    def status_text(self) -> str:
        """The status as one word for logs and CSVs (``qp_fallback:<solver detail>``)."""
        if self.status is TickStatus.SOLVER_FALLBACK:
            return f'{self.status.value}:{self.solution.detail}'
        return self.status.value


@dataclass(slots=True)
class ControllerStep:
    """One tick of any controller the experiments drive (the core, TSID, the naive OSC)."""

    tau: np.ndarray  # [N·m] (k,) sent to the arm: within limits, 0 on failed joints
    tau_raw: np.ndarray  # [N·m] (k,) the controller's command before any clipping
    compute_time: float  # [s] the controller's own time for the tick
    status: str  # how the tick went, for logs ('ok', 'qp_fallback:…', TSID's 'relaxed'…)
    output: ControlOutput | None = None  # the core's whole tick (core rows only)


class Controller(Protocol):
    """A controller for the experiment loop (``uosc_ros.experiments.simulate``)."""

    def step(
        self,
        q: np.ndarray,
        v: np.ndarray,
        target: TaskTarget,
        mask: np.ndarray,
        t: float,
        effort: np.ndarray | None = None,
    ) -> ControllerStep:
        """The command for measured (q, q̇) [rad, rad/s], a target and the fault mask
        (1.0 = un-actuated) at time t [s]; ``effort`` [N·m] is what the drives report of
        the step that led to (q, q̇) (None: not reported)."""
        ...
