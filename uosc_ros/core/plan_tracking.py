"""The 1 kHz law that tracks a recovery plan's feedback law inside every limit.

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
from uosc_ros.core.recovery_plan import KNOT_TOL, RecoveryPlan
from uosc_ros.dynamics_qp.solver import DynamicsQp, DynamicsQpSolution
from uosc_ros.jit import kernel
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


FeedbackArrays = tuple[
    float,
    float,
    np.ndarray,
    np.ndarray,
    np.ndarray,
    np.ndarray,
    np.ndarray,
    np.ndarray,
    np.ndarray,
]  # (t0, dt, xs, us, gains, unactuated as 0/1, q_e, Γ_e, K_∞) of a RecoveryPlan


def feedback_arrays(plan: RecoveryPlan) -> FeedbackArrays:
    """The plan's arrays as :func:`clipped_feedback_torque` takes them."""
    return (
        float(plan.t0), float(plan.dt),
        np.ascontiguousarray(plan.xs, dtype=float), np.ascontiguousarray(plan.us, dtype=float),
        np.ascontiguousarray(plan.gains, dtype=float), plan.unactuated.astype(float),
        np.ascontiguousarray(plan.equilibrium, dtype=float),
        np.ascontiguousarray(plan.hold_torque, dtype=float),
        np.ascontiguousarray(plan.hold_gain, dtype=float),
    )  # fmt: skip


def _feedback_example() -> tuple[object, ...]:
    k, n = 7, 2
    z = np.zeros(k)
    plan = (
        0.0, 0.01, np.zeros((n + 1, 2 * k)), np.zeros((n, k)), np.zeros((n, k, 2 * k)),
        z.copy(), z.copy(), z.copy(), np.zeros((k, 2 * k)),
    )  # fmt: skip
    return 0.0, plan, (z, z), (-np.ones(k), np.ones(k)), z.copy()


@kernel(example=_feedback_example)
def clipped_feedback_torque(
    t: float,
    plan: FeedbackArrays,
    measured: tuple[np.ndarray, np.ndarray],
    limits: tuple[np.ndarray, np.ndarray],
    out: np.ndarray,
) -> bool:
    """Γ_ref = clip(Γ_k − K_k((q, q̇) − x_ref(t))) into ``out`` [N·m], 0 on failed joints;
    whether the clip changed an actuated joint's torque.

    The compiled form of ``RecoveryPlan.feedback_torque`` followed by the clip to
    ``limits`` = (lower, upper) (tested against it): x_ref linear between knots, knot
    k = ⌊(t − t0)/dt + KNOT_TOL⌋; after the end Γ_e − K_∞((q, q̇) − (q_e, 0)).
    """
    t0, dt, xs, us, gains, unactuated, equilibrium, hold_torque, hold_gain = plan
    q, v = measured
    lower, upper = limits
    n = q.shape[0]
    knots = us.shape[0]
    dx = np.empty(2 * n)
    if t >= t0 + dt * knots:
        for j in range(n):
            dx[j] = q[j] - equilibrium[j]
            dx[n + j] = v[j]
        for i in range(n):
            acc = hold_torque[i]
            for j in range(2 * n):
                acc -= hold_gain[i, j] * dx[j]
            out[i] = acc
    else:
        s = (t - t0) / dt
        k = int(min(max(np.floor(s + KNOT_TOL), 0.0), knots - 1.0))
        a = min(max(s - k, 0.0), 1.0)
        for j in range(2 * n):
            x_ref = (1.0 - a) * xs[k, j] + a * xs[k + 1, j]
            dx[j] = (q[j] if j < n else v[j - n]) - x_ref
        for i in range(n):
            acc = us[k, i]
            for j in range(2 * n):
                acc -= gains[k, i, j] * dx[j]
            out[i] = acc
    saturated = False
    for i in range(n):
        if unactuated[i] > 0.5:
            out[i] = 0.0
        elif out[i] < lower[i]:
            out[i] = lower[i]
            saturated = True
        elif out[i] > upper[i]:
            out[i] = upper[i]
            saturated = True
    return saturated


class PlanTracker:
    """Tracks a plan's feedback law through the dynamics QP (module docstring).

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
        self._tau_ref = np.zeros(model.nv)  # Γ_ref of the last tick (overwritten per tick)
        self._limits = (self.torque_lower, self.torque_upper)
        self._plan: RecoveryPlan | None = None  # the plan whose arrays are cached
        self._plan_arrays: FeedbackArrays | None = None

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

    def warm_up(self) -> None:
        """Ready the tracker's QP (:meth:`DynamicsQp.warm_up`)."""
        self.qp.warm_up()

    def reference(
        self, plan: RecoveryPlan, t: float, state: RobotState
    ) -> tuple[np.ndarray, bool]:
        """Γ_ref of the plan at t, clipped to the limits (failed joints 0), and whether it
        had to be clipped. The array is the tracker's, overwritten on the next call."""
        if plan is not self._plan or self._plan_arrays is None:
            self._plan, self._plan_arrays = plan, feedback_arrays(plan)
        out = self._tau_ref
        saturated = clipped_feedback_torque(
            t, self._plan_arrays, (state.q, state.v), self._limits, out
        )
        return out, bool(saturated)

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
        return TrackingOutput(tau_ref.copy(), tau_ref.copy(), saturated, None)
