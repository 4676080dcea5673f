"""Assembly of the dynamics QP and the torque from its solution (see :mod:`uosc_ros.dynamics_qp`).

One :class:`Slot` per actuation pattern holds the preallocated problem and solver; every tick
overwrites its matrices in place (:func:`build_problem`), and :func:`finish` turns the q̈ of
the solution into Γ = A q̈ + b + g, its prediction and the slacks (:class:`TorqueOutcome`).

The kernels take their inputs in a few tuples (numba's dispatch is fastest on plain tuples of
arrays and floats); each tuple's layout is made in one place next to them:
:func:`state_arrays`, :meth:`CostWeights.as_tuple`, :meth:`LimitSettings.as_tuple` and
:func:`problem_arrays`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np

from uosc_ros.dynamics_qp.costs import task_posture_cost
from uosc_ros.dynamics_qp.limits import (
    passive_speed_cap,
    position_rows,
    torque_rows,
    velocity_rows,
)
from uosc_ros.dynamics_qp.stops import under_actuation_rows
from uosc_ros.jit import kernel
from uosc_ros.qp.backend import QpSolverBackend
from uosc_ros.qp.problem import QpProblem
from uosc_ros.types import Actuation, RobotState

SLACK_TOL = 1e-9  # [rad/s²] |slack| above which a limit row counts as violated
K, N = 7, 3  # sizes of the warm-up examples


@dataclass(frozen=True)
class LimitSettings:
    """The limit rows' data of one actuation pattern (kernel argument ``limits``)."""

    q_lower: np.ndarray  # [rad] position bounds: margin kept on actuated joints, the hard
    q_upper: np.ndarray  # stops on un-actuated ones
    v_max: np.ndarray  # [rad/s] (inf where the URDF gives none)
    tau_lower: np.ndarray  # [N·m]
    tau_upper: np.ndarray
    horizon: float  # [s] of the position rows
    velocity_horizon: float  # [s] of the velocity rows
    braking: float  # [rad/s²]
    passive_fraction: float  # β of the speed cap (0: the URDF limit)

    def as_tuple(self) -> tuple[Any, ...]:
        return (
            self.q_lower, self.q_upper, self.v_max, self.tau_lower, self.tau_upper,
            self.horizon, self.velocity_horizon, self.braking, self.passive_fraction,
        )  # fmt: skip


@dataclass(frozen=True)
class CostWeights:
    """The objective's weights (kernel argument ``weights``; :mod:`uosc_ros.dynamics_qp.costs`)."""

    task: np.ndarray  # diag(H) of the hand task (3,)
    posture: float  # w_p
    regularisation: float  # w_r
    scale: float  # factor on the whole objective given to the solver

    def as_tuple(self, posture: float | None = None) -> tuple[np.ndarray, float, float, float]:
        """The kernel's tuple, with w_p = ``posture`` instead when given (a tracked plan's)."""
        w_p = self.posture if posture is None else float(posture)
        return (self.task, w_p, self.regularisation, self.scale)


def state_arrays(state: RobotState) -> tuple[np.ndarray, ...]:
    """Kernel argument ``state``: (q, q̇, A, b + g, J, J̇q̇) of ``state``."""
    return (state.q, state.v, state.A, state.h, state.J, state.jdot_qdot)


def problem_arrays(p: QpProblem) -> tuple[np.ndarray, ...]:
    """Kernel argument ``out``: (P, q, C, l, u, A_eq, b_eq) of ``p``, written in place."""
    return (p.P, p.q, p.C, p.l, p.u, p.A_eq, p.b_eq)


@dataclass
class Slot:
    """The preallocated problem and backend of one actuation pattern."""

    actuation: Actuation
    problem: QpProblem
    backend: QpSolverBackend
    limits: LimitSettings
    kernel_limits: tuple[Any, ...] = field(init=False, repr=False)
    kernel_out: tuple[np.ndarray, ...] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self.kernel_limits = self.limits.as_tuple()
        self.kernel_out = problem_arrays(self.problem)


@kernel(example=lambda: ((np.zeros(K),) * 8,))
def all_finite(arrays: tuple[np.ndarray, ...]) -> bool:
    """Every entry of every array finite."""
    for a in arrays:
        for x in a.ravel():
            if not np.isfinite(x):
                return False
    return True


def _build_example() -> tuple[object, ...]:
    z = np.zeros(K)
    state = state_arrays(RobotState.allocate(K, N))
    weights = CostWeights(np.ones(N), 1e-4, 1e-6, 0.01).as_tuple()
    limits = LimitSettings(np.full(K, -1.0), np.full(K, 1.0), np.ones(K), np.full(K, -1.0),
                           np.ones(K), 0.05, 0.01, 30.0, 0.8).as_tuple()  # fmt: skip
    actuation = (np.array([K - 1]), np.zeros(K, dtype=np.int8))
    out = problem_arrays(QpProblem.allocate(K, 1, 3 * K))
    return state, (np.zeros(N), z), weights, limits, actuation, out


@kernel(example=_build_example)
def build_problem(
    state: tuple[np.ndarray, ...],
    refs: tuple[np.ndarray, np.ndarray],
    weights: tuple[np.ndarray, float, float, float],
    limits: tuple[Any, ...],
    actuation: tuple[np.ndarray, np.ndarray],
    out: tuple[np.ndarray, ...],
) -> tuple[bool, float]:
    """Write the tick's blocks of the QP in place; return (inputs finite, objective constant).

    ``state`` = :func:`state_arrays`, ``refs`` = (ẍ*, q̈₀), ``weights`` =
    :meth:`CostWeights.as_tuple`, ``limits`` = :meth:`LimitSettings.as_tuple`, ``actuation``
    = (un-actuated indices, stop contacts ``locked``), ``out`` = :func:`problem_arrays` of
    the slot's problem. The slack block of P and the ±I blocks of C are constant and not
    touched. On non-finite input nothing is guaranteed about the outputs.
    """
    q, v, A, h, J, jdot_qdot = state
    x_dd_ref, q_dd_null = refs
    q_lower, q_upper, v_max, tau_lower, tau_upper, horizon, velocity_horizon, braking, beta = (
        limits
    )
    unactuated, locked = actuation
    P, qvec, C, lo, up, A_eq, b_eq = out
    if not all_finite((q, v, h, q_dd_null, jdot_qdot, x_dd_ref, A.ravel(), J.ravel())):
        return False, np.inf
    constant = task_posture_cost(J, jdot_qdot, x_dd_ref, q_dd_null, weights, P, qvec)
    k = q.shape[0]
    position_rows(q, v, (q_lower, q_upper), horizon, braking, lo[:k], up[:k])
    velocity_rows(v, v_max, velocity_horizon, lo[k : 2 * k], up[k : 2 * k])
    torque_rows(A, h, (tau_lower, tau_upper), C[2 * k :], lo[2 * k :], up[2 * k :])
    if beta > 0.0:  # failed joints: the speed cap replaces the URDF velocity limit
        caps = passive_speed_cap(J, v_max, unactuated, beta)
        for e in range(unactuated.shape[0]):
            i = unactuated[e]
            lo[k + i] = -(caps[e] + v[i]) / velocity_horizon
            up[k + i] = (caps[e] - v[i]) / velocity_horizon
    under_actuation_rows(A, h, unactuated, locked, A_eq, b_eq, lo[2 * k :], up[2 * k :])
    return True, constant


class TorqueOutcome(NamedTuple):
    """What :func:`finish` returns, in its order (``TorqueOutcome._make(finish(...))``)."""

    tau: np.ndarray  # Γ [N·m] (k,): clipped to the limits, exactly 0 on un-actuated joints
    tau_raw: np.ndarray  # Γ before clipping (k,)
    x_dd_predicted: np.ndarray  # J A⁻¹(Γ − b − g) + J̇q̇ (n,)
    task_error: np.ndarray  # x_dd_predicted − ẍ* (n,)
    equality_residual: float  # max |Γ_i| over un-actuated i before zeroing
    slack_norm: float  # ‖s‖
    active_torque: np.ndarray  # bool (k,): torque row active (actuated joints only)
    active_position: np.ndarray  # bool (k,): position row active or its slack > SLACK_TOL
    active_velocity: np.ndarray  # bool (k,): velocity row likewise
    slack: np.ndarray  # s = (s_p, s_v) (2k,): each limit row's signed violation


def _finish_example() -> tuple[object, ...]:
    z = np.zeros(K)
    rows = (np.full(3 * K, -1.0), np.full(3 * K, 1.0), np.zeros(3 * K, np.bool_))
    task = (np.zeros((K, N)), np.zeros(N), np.zeros(N))
    return z, rows, (np.eye(K), z), np.zeros(K, np.bool_), (np.full(K, -1.0), np.ones(K)), task


@kernel(example=_finish_example)
def finish(
    q_dd: np.ndarray,
    rows: tuple[np.ndarray, np.ndarray, np.ndarray],
    dynamics: tuple[np.ndarray, np.ndarray],
    unactuated: np.ndarray,
    limits: tuple[np.ndarray, np.ndarray],
    task: tuple[np.ndarray, np.ndarray, np.ndarray],
) -> tuple[Any, ...]:
    """Γ = A q̈ + b + g (exactly 0 on un-actuated joints, clipped), its prediction, the slack.

    ``rows`` = (l, u, active flags) of the problem, ``dynamics`` = (A, b + g), ``limits`` =
    (τ_lb, τ_ub), ``task`` = (A⁻¹Jᵀ, J̇q̇, ẍ*). Returns the fields of :class:`TorqueOutcome`
    in its order (a plain tuple: numba boxes a NamedTuple more slowly than the caller makes
    one). A limit row's slack is its signed violation q̈_i − hi (above) or q̈_i − lo
    (below), which is the slack variable at the optimum.
    """
    lo, up, active_rows = rows
    A, h = dynamics
    tau_lower, tau_upper = limits
    a_inv_jt, jdot_qdot, x_dd_ref = task
    k = A.shape[0]
    n = jdot_qdot.shape[0]
    tau = np.empty(k)
    raw = np.empty(k)
    slack = np.zeros(2 * k)
    residual = 0.0
    active_torque = np.zeros(k, dtype=np.bool_)
    active_position = np.zeros(k, dtype=np.bool_)
    active_velocity = np.zeros(k, dtype=np.bool_)
    slack2 = 0.0
    for i in range(k):
        acc = h[i]
        for j in range(k):
            acc += A[i, j] * q_dd[j]
        if unactuated[i]:
            residual = max(residual, abs(acc))
            acc = 0.0
        else:
            active_torque[i] = active_rows[2 * k + i]
        raw[i] = acc
        tau[i] = min(max(acc, tau_lower[i]), tau_upper[i])
        for row in (i, k + i):
            if q_dd[i] > up[row]:
                slack[row] = q_dd[i] - up[row]
            elif q_dd[i] < lo[row]:
                slack[row] = q_dd[i] - lo[row]
            slack2 += slack[row] * slack[row]
        active_position[i] = active_rows[i] or abs(slack[i]) > SLACK_TOL
        active_velocity[i] = active_rows[k + i] or abs(slack[k + i]) > SLACK_TOL
    predicted = np.empty(n)
    error = np.empty(n)
    for r in range(n):
        acc = jdot_qdot[r]
        for i in range(k):
            acc += a_inv_jt[i, r] * (tau[i] - h[i])
        predicted[r] = acc
        error[r] = acc - x_dd_ref[r]
    return (tau, raw, predicted, error, residual, np.sqrt(slack2), active_torque,
            active_position, active_velocity, slack)  # fmt: skip
