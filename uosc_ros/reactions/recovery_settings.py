"""What a recovery plan is asked for: its settings, a request, and the typed outcome of a solve.

See :mod:`uosc_ros.reactions.recovery_planner` for the optimal-control problem.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np

from uosc_ros.core.recovery_plan import RecoveryPlan
from uosc_ros.errors import ConfigError


@dataclass(frozen=True)
class RecoveryPlanSettings:
    """Horizon, step, weights and margins of the recovery plan (module docstring)."""

    horizon: float = 2.0  # [s] N Δt
    dt: float = 0.01  # [s] Δt, RK4
    hand_weight: float = 1e3  # w_x [1/m²]
    limit_weight: float = 1e3  # w_l of the barrier
    velocity_weight: float = 0.1  # w_v [s²/rad²]
    acceleration_weight: float = 1e-4  # w_a [s⁴/rad²] of ‖q̈_k‖²
    torque_weight: float = 1e-5  # w_u [1/(N·m)²]
    terminal_weight: float = 1e3  # w_T
    terminal_velocity_scale: float = 0.3  # β of W
    position_margin: float = 0.05  # [rad] m, actuated joints
    speed_fraction: float = 0.8  # s, actuated joints
    passive_speed_fraction: float = 1.5  # failed joints' speed bound [× q̇_max]
    passive_margin: float = 0.15  # [rad] kept from the failed joints' stops (not a goal's)
    torque_fraction: float = 0.9  # f: headroom for the feedback
    cold_iterations: int = 200
    replan_iterations: int = 3
    threads: int = 1  # Crocoddyl's threads over the knots

    @property
    def knots(self) -> int:
        return int(round(self.horizon / self.dt))

    def validate(self) -> RecoveryPlanSettings:
        if not (self.dt > 0.0 and self.horizon >= self.dt):
            raise ConfigError('recovery plan: need 0 < dt <= horizon')
        weights = (
            self.hand_weight, self.limit_weight, self.velocity_weight, self.torque_weight,
            self.terminal_weight, self.terminal_velocity_scale, self.acceleration_weight,
            self.position_margin, self.passive_margin,
        )  # fmt: skip
        if min(weights) < 0.0 or not 0.0 < self.torque_fraction <= 1.0:
            raise ConfigError('recovery plan: weights >= 0 and 0 < torque_fraction <= 1')
        if min(self.cold_iterations, self.replan_iterations, self.threads) < 1:
            raise ConfigError('recovery plan: iterations and threads must be >= 1')
        return self


@dataclass(frozen=True)
class PlanRequest:
    """What to plan: from x₀ = (q, q̇) at t₀ to the equilibrium, with the hand targets."""

    q: np.ndarray  # [rad] (k,)
    v: np.ndarray  # [rad/s] (k,)
    t0: float  # [s]
    unactuated: np.ndarray  # bool (k,)
    equilibrium: np.ndarray  # q_e [rad] (k,)
    targets: np.ndarray  # [m] (3,) for every knot or (N+1, 3)
    warm: RecoveryPlan | None = None  # previous plan (same failure): shifted warm start
    max_iterations: int | None = None  # default: cold or re-plan iterations of the settings
    hand_task: bool = True  # False: no hand cost (the goal is the equilibrium alone)
    stops: np.ndarray | None = None  # int8 (k,): the goal rests these failed joints on
    # their upper (+1) / lower (−1) stop, which the barrier then lets them reach
    free_angles: np.ndarray | None = None  # bool (k,): failed joints whose final angle is
    # free (a NEUTRAL goal: gravity does not hold them anywhere), not in the terminal cost


class PlanStatus(enum.Enum):
    """How a recovery solve ended (no exceptions across layers: the caller branches on this)."""

    CONVERGED = 'converged'  # box-FDDP converged
    ITERATION_CAP = 'iteration_cap'  # a usable plan, the iteration cap reached first
    STOP_GOAL = 'stop_goal'  # no plan: the goal rests a failed joint on its stop
    NO_EQUILIBRIUM = 'no_equilibrium'  # no static equilibrium for these failed joints
    SOLVER_FAILED = 'solver_failed'  # Crocoddyl raised, or a non-finite plan or gains
    NOT_STARTED = 'not_started'  # a re-plan or re-time before the session's start
    DIVERGED = 'diverged'  # a re-plan whose cost jumped (receding.REPLAN_COST_JUMP): refused

    @property
    def has_plan(self) -> bool:
        return self in (PlanStatus.CONVERGED, PlanStatus.ITERATION_CAP)


@dataclass(frozen=True)
class PlanResult:
    """A solve's outcome: the plan when ``status.has_plan``, else None, and why (logs)."""

    status: PlanStatus
    plan: RecoveryPlan | None = None
    detail: str = ''

    @property
    def converged(self) -> bool:
        return self.status is PlanStatus.CONVERGED

    @property
    def failed(self) -> bool:
        return self.status in (
            PlanStatus.NO_EQUILIBRIUM,
            PlanStatus.SOLVER_FAILED,
            PlanStatus.NOT_STARTED,
            PlanStatus.DIVERGED,
        )
