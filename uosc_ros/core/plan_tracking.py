"""The 1 kHz law that tracks a recovery plan's feedback policy inside every limit.

The plan (:class:`~uosc_ros.core.recovery_plan.RecoveryPlan`, made by
``uosc_ros.reactions.recovery_planner``) gives at time t the torque

    Γ_ref = Γ_k − K_k (x − x_ref(t)),   Γ_ref,i = 0 on the failed joints,

which the arm should apply. Γ_ref is not sent as it is: the dynamics QP (its own
:class:`~uosc_ros.dynamics_qp.solver.DynamicsQp`, with the failed joints' rows of
:class:`TrackingSettings`) is given the joint acceleration it would produce,

    q̈₀ = FD(q, q̇, clip(Γ_ref)) = A⁻¹(clip(Γ_ref) − b − g)      (Pinocchio's ABA)

as its posture reference, with posture weight ``posture_weight``, and the task acceleration
the same q̈₀ produces, ẍ* = J q̈₀ + J̇q̇ (so the task and posture terms agree). Where no limit
row is active the QP's optimum is q̈₀ itself — it satisfies the failed joints' equality
(their torque in Γ_ref is 0) and the torque rows — and the QP returns Γ = A q̈₀ + b + g =
clip(Γ_ref). Where a joint-limit or velocity row would be violated, the QP bends q̈ away from
q̈₀ as little as the weighted task and posture costs allow, with the failed joints' torque
still exactly 0 and every torque within its limits.

``PlanTracker.direct`` is the plain alternative measured beside it: Γ = clip(Γ_ref) with the
failed joints' torque 0, no limit rows.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import pinocchio as pin

from uosc_ros.config import DynamicsQpConfig
from uosc_ros.core.recovery_plan import RecoveryPlan
from uosc_ros.dynamics_qp.solver import DynamicsQp, DynamicsQpSolution
from uosc_ros.dynamics_qp.stops import STOP_TOL
from uosc_ros.model import RobotModel
from uosc_ros.osc.terms import OscTerms
from uosc_ros.types import RobotState


@dataclass(frozen=True)
class TrackingSettings:
    """Weights of the tracking QP (the other dynamics-QP settings come from the config)."""

    posture_weight: float = 1.0  # w_p of q̈₀ (the task weights H of the config stay)
    passive_speed_fraction: float = 0.0  # the QP's speed cap on failed joints (0: URDF)
    passive_speed_weight: float = 1e-6  # slack weight of that cap (the plan bounds the swing)
    braking_acceleration: float = 100.0  # [rad/s²] of the QP's position rows
    passive_limit_weight: float = 1.0  # slack weight of a failed joint's position rows


@dataclass
class TrackingOutput:
    """One tick of the tracker; ``tau`` is finite, within limits, 0 on failed joints."""

    tau: np.ndarray  # [N·m] (k,)
    tau_ref: np.ndarray  # Γ_ref before clipping [N·m] (k,)
    saturated: bool  # Γ_ref left the torque limits somewhere
    solution: DynamicsQpSolution | None  # None for the direct law


def resting_on_stops(
    stops: np.ndarray, q: np.ndarray, lower: np.ndarray, upper: np.ndarray, tol: float = STOP_TOL
) -> bool:
    """Whether every failed joint that the goal puts on a stop (``stops`` +1 upper, −1 lower,
    as ``Equilibrium.stops``) is within ``tol`` of it, and there is one: from then on the stop
    holds the joint and the plan (a model without stops) is over."""
    upper_ok = np.all(q[stops > 0] >= upper[stops > 0] - tol)
    lower_ok = np.all(q[stops < 0] <= lower[stops < 0] + tol)
    return bool(np.any(stops != 0) and upper_ok and lower_ok)


class PlanTracker:
    """Tracks a plan's policy through the dynamics QP (module docstring).

    :param config: the controller's dynamics-QP settings; the tracker's own QP takes them
        with the failed joints' rows of :class:`TrackingSettings`.
    """

    def __init__(
        self,
        config: DynamicsQpConfig,
        model: RobotModel,
        torque_lower: np.ndarray,
        torque_upper: np.ndarray,
        settings: TrackingSettings | None = None,
    ) -> None:
        self.settings = settings or TrackingSettings()
        self.model = model
        self.qp = DynamicsQp(self.qp_config(config), model, torque_lower, torque_upper)
        self.torque_lower = np.array(torque_lower, dtype=float)
        self.torque_upper = np.array(torque_upper, dtype=float)
        self._data = model.model.createData()
        self._q_dd = np.zeros(model.nv)
        self._x_dd = np.zeros(3)

    def qp_config(self, config: DynamicsQpConfig) -> DynamicsQpConfig:
        """The tracking QP's settings: ``config`` with the failed joints' rows relaxed."""
        s = self.settings
        return replace(
            config,
            passive_speed_fraction=s.passive_speed_fraction,
            passive_speed_weight=s.passive_speed_weight,
            braking_acceleration=s.braking_acceleration,
            passive_limit_weight=s.passive_limit_weight,
        )

    def reconfigure(
        self, config: DynamicsQpConfig, torque_lower: np.ndarray, torque_upper: np.ndarray
    ) -> None:
        """New run-time settings or torque limits (``ControllerCore.reconfigure``)."""
        self.qp.reconfigure(self.qp_config(config), torque_lower, torque_upper)
        np.copyto(self.torque_lower, torque_lower)
        np.copyto(self.torque_upper, torque_upper)

    def reset(self) -> None:
        self.qp.reset()

    def reference(
        self, plan: RecoveryPlan, t: float, state: RobotState
    ) -> tuple[np.ndarray, bool]:
        """Γ_ref of the plan at t, clipped to the limits (failed joints 0), and whether it
        had to be clipped."""
        tau = plan.feedback_torque(t, state.q, state.v)
        clipped = np.clip(tau, self.torque_lower, self.torque_upper)
        clipped[plan.unactuated] = 0.0
        return clipped, bool(np.any(clipped != tau))

    def track(
        self, plan: RecoveryPlan, t: float, state: RobotState, terms: OscTerms
    ) -> TrackingOutput:
        """The QP-tracked torque of the module docstring (``terms`` of this tick's state)."""
        tau_ref, saturated = self.reference(plan, t, state)
        q_dd = self._q_dd
        q_dd[:] = pin.aba(self.model.model, self._data, state.q, state.v, tau_ref)
        self._x_dd[:] = state.J @ q_dd + state.jdot_qdot
        solution = self.qp.solve(state, terms, self._x_dd, q_dd, self.settings.posture_weight)
        return TrackingOutput(solution.tau, tau_ref, saturated, solution)

    def direct(self, plan: RecoveryPlan, t: float, state: RobotState) -> TrackingOutput:
        """Γ = clip(Γ_ref), failed joints 0 (the alternative without limit rows)."""
        tau_ref, saturated = self.reference(plan, t, state)
        return TrackingOutput(tau_ref.copy(), tau_ref, saturated, None)
