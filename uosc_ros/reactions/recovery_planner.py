"""A recovery plan after a joint failure: an optimal-control problem ending at an equilibrium.

Over the state x = (q, q̇) and the torque Γ, from the measured state x₀ at time t₀, for the
failed joints U and a static equilibrium q_e of ``uosc_ros.reactions.equilibrium``:

::

    min  Σ_k [ w_x ‖x_ee(q_k) − x*_k‖² + w_l B(x_k) + w_v ‖q̇_k‖² + w_a ‖q̈_k‖²
               + w_u ‖Γ_k − Γ_e‖² ] Δt  +  w_T ‖W (x_N − x_e)‖² + w_x ‖x_ee(q_N) − x*_N‖²
    s.t. x_{k+1} = RK4(x_k, Γ_k; Δt)     (eq. 1 through Pinocchio's ABA, Γ held over a step)
         −f τ_max ≤ Γ_k,i ≤ f τ_max (i actuated),   Γ_k,i = 0 (i ∈ U, the box [0, 0])

with x_e = (q_e, 0), Γ_e = g(q_e) on the actuated joints (0 on U), W = diag(1, β) and B the
quadratic barrier that is zero inside [q_lower + m, q_upper − m], |q̇| ≤ s q̇_max for the
actuated joints, and for the failed ones ``passive_margin`` inside their stops (the model has
no stops: a plan through one meets the real stop's impact) and ``passive_speed_fraction``
q̇_max; the box always leaves ``GOAL_CLEARANCE`` around q_e. The acceleration term keeps the
plan from chattering along a barrier. The horizon N Δt is long enough to damp the swing and
carry the passive link to q_e. After the horizon the plan's feedback law is the stationary LQR of
the last knot's model and costs at (x_e, Γ_e) (``RecoveryPlan.hold_gain``).

It is solved with Crocoddyl's box-FDDP. A first plan (precomputed at rest for every single
failure, or cold at a failure) starts from the straight joint-space path to q_e, smoothed
in time, with Γ_e (an infeasible guess: FDDP closes the gaps). A re-plan from a newly
measured state starts from the previous plan shifted in time and rolled out in closed loop
under its own feedback law (below) from the new x₀, so the guess is feasible and close
to the optimum, and a few iterations suffice (when that rollout diverges, the previous plan
shifted in time, with one gap at x₀).

The plan keeps the feedback gains K_k of the Riccati sweep (``RecoveryPlan.gains``); the arm
tracks the feedback law Γ = Γ_k − K_k (x − x_k). After the last iteration the solver's K belongs
to the iterate before its final step, so the sweep is run once more on the returned
trajectory (``computeDirection`` at that candidate) and those gains are kept: with the stale
ones a plan of three iterations sent the arm away within 0.3 s (docs/recovery.md).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from uosc_ros.core.recovery_plan import RecoveryPlan
from uosc_ros.errors import MalformedInputError
from uosc_ros.model import RobotModel
from uosc_ros.reactions.plan_clock import METER
from uosc_ros.reactions.planner import import_crocoddyl
from uosc_ros.reactions.recovery_guess import (
    Guess,
    closed_loop_rollout,
    cold_guess,
    shifted_guess,
    stationary_gain,
)
from uosc_ros.reactions.recovery_settings import (
    PlanRequest,
    PlanResult,
    PlanStatus,
    RecoveryPlanSettings,
)

HOLD_CACHE = 16  # stationary gains kept (one per goal)
GOAL_CLEARANCE = 0.02  # [rad] the barrier always leaves this much room around the goal


@dataclass
class _Problem:
    problem: Any
    solver: Any
    hand: list[Any]  # the hand residual of every knot
    costs: list[Any]  # the cost sum of every knot
    barriers: list[Any]  # the barrier activation of every knot
    terminal_state: Any
    terminal_activation: Any
    controls: list[Any]


class RecoveryPlanner:
    """Builds (once per set of failed joints) and solves the plan of the module docstring."""

    def __init__(self, model: RobotModel, settings: RecoveryPlanSettings | None = None) -> None:
        self.model = model
        self.settings = (settings or RecoveryPlanSettings()).validate()
        self._croc = import_crocoddyl()
        self._problems: dict[bytes, _Problem] = {}
        self._holds: dict[bytes, np.ndarray | None] = {}  # K_∞ per (failed joints, goal, task)

    def bounds(self, unactuated: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The torque box (Γ_lb, Γ_ub) of the plan: f τ_max, and [0, 0] on failed joints."""
        una = np.asarray(unactuated, dtype=bool)
        effort = self.settings.torque_fraction * self.model.limits.effort
        return np.where(una, 0.0, -effort), np.where(una, 0.0, effort)

    def state_bounds(
        self, unactuated: np.ndarray, stops: np.ndarray, q_e: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """The barrier's box on x = (q, q̇): margins m and ``passive_margin`` inside the
        limits, none on the side of a goal's stop, and always ``GOAL_CLEARANCE`` around the
        goal q_e (an equilibrium may rest a failed joint nearer its stop than the margin)."""
        s, lim, k = self.settings, self.model.limits, self.model.nv
        una = unactuated
        x_lb = np.r_[lim.lower + s.position_margin, -s.speed_fraction * lim.velocity]
        x_ub = np.r_[lim.upper - s.position_margin, s.speed_fraction * lim.velocity]
        x_lb[:k][una] = lim.lower[una] + np.where(stops[una] < 0, 0.0, s.passive_margin)
        x_ub[:k][una] = lim.upper[una] - np.where(stops[una] > 0, 0.0, s.passive_margin)
        x_lb[k:][una] = -s.passive_speed_fraction * lim.velocity[una]
        x_ub[k:][una] = s.passive_speed_fraction * lim.velocity[una]
        x_lb[:k] = np.maximum(np.minimum(x_lb[:k], q_e - GOAL_CLEARANCE), lim.lower)
        x_ub[:k] = np.minimum(np.maximum(x_ub[:k], q_e + GOAL_CLEARANCE), lim.upper)
        return x_lb, x_ub

    def _problem(self, unactuated: np.ndarray) -> _Problem:
        key = unactuated.tobytes()
        if key in self._problems:
            return self._problems[key]
        croc, s, m, k = self._croc, self.settings, self.model, self.model.nv
        state = croc.StateMultibody(m.model)
        actuation = croc.ActuationModelFull(state)
        una = unactuated
        x_lb, x_ub = -np.ones(2 * k), np.ones(2 * k)  # set per request (state_bounds)
        u_lb, u_ub = self.bounds(una)
        hands, controls, models, sums, barriers = [], [], [], [], []
        terminal_state = terminal_activation = None
        for i in range(s.knots + 1):
            costs = croc.CostModelSum(state, k)
            hand = croc.ResidualModelFrameTranslation(state, m.ee_frame_id, np.zeros(3), k)
            costs.addCost('hand', croc.CostModelResidual(state, hand), s.hand_weight)
            barrier = croc.ActivationModelQuadraticBarrier(croc.ActivationBounds(x_lb, x_ub))
            barriers.append(barrier)
            limits = croc.ResidualModelState(state, np.zeros(2 * k), k)
            costs.addCost('limits', croc.CostModelResidual(state, barrier, limits), s.limit_weight)
            if i < s.knots:
                speed = croc.ActivationModelWeightedQuad(np.r_[np.zeros(k), np.ones(k)])
                rest = croc.ResidualModelState(state, np.zeros(2 * k), k)
                costs.addCost(
                    'velocity', croc.CostModelResidual(state, speed, rest), s.velocity_weight
                )
                if s.acceleration_weight > 0.0:
                    accel = croc.ResidualModelJointAcceleration(state, k)
                    costs.addCost(
                        'acceleration', croc.CostModelResidual(state, accel), s.acceleration_weight
                    )
                control = croc.ResidualModelControl(state, np.zeros(k))
                costs.addCost('torque', croc.CostModelResidual(state, control), s.torque_weight)
                controls.append(control)
            else:
                w = np.r_[np.ones(k), s.terminal_velocity_scale * np.ones(k)]
                terminal_state = croc.ResidualModelState(state, np.zeros(2 * k), k)
                activation = terminal_activation = croc.ActivationModelWeightedQuad(w**2)
                costs.addCost(
                    'equilibrium',
                    croc.CostModelResidual(state, activation, terminal_state),
                    s.terminal_weight,
                )
            dam = croc.DifferentialActionModelFreeFwdDynamics(state, actuation, costs)
            dam.u_lb, dam.u_ub = u_lb, u_ub
            models.append(croc.IntegratedActionModelRK(dam, croc.RKType.four, s.dt))
            hands.append(hand)
            sums.append(costs)
        problem = croc.ShootingProblem(np.zeros(2 * k), models[:-1], models[-1])
        problem.nthreads = s.threads
        solver = croc.SolverBoxFDDP(problem)
        entry = _Problem(
            problem, solver, hands, sums, barriers, terminal_state, terminal_activation, controls
        )
        self._problems[key] = entry
        return entry

    def plan(self, request: PlanRequest) -> PlanResult:
        """Solve the plan of ``request``: a :class:`PlanResult` with the plan (CONVERGED or
        ITERATION_CAP), or SOLVER_FAILED with the reason (Crocoddyl raised, a non-finite
        solution, or the sweep that recomputes the gains failed).

        :raises MalformedInputError: wrong shapes or non-finite input (a caller's bug).
        """
        start = time.perf_counter()
        s, k = self.settings, self.model.nv
        n = s.knots
        una = np.asarray(request.unactuated, dtype=bool)
        q, v = np.asarray(request.q, dtype=float), np.asarray(request.v, dtype=float)
        q_e = np.asarray(request.equilibrium, dtype=float)
        targets = np.broadcast_to(np.asarray(request.targets, dtype=float), (n + 1, 3))
        for name, arr in (('q', q), ('v', v), ('equilibrium', q_e), ('unactuated', una)):
            if arr.shape != (k,):
                raise MalformedInputError(f'recovery plan: {name} must have shape ({k},)')
        if not all(np.all(np.isfinite(a)) for a in (q, v, q_e, targets)) or not una.any():
            raise MalformedInputError('recovery plan: non-finite input or no failed joint')
        stops = np.zeros(k, dtype=np.int8) if request.stops is None else request.stops
        entry = self._problem(una)
        x_lb, x_ub = self.state_bounds(una, np.asarray(stops, dtype=np.int8), q_e)
        for barrier in entry.barriers:
            barrier.bounds = self._croc.ActivationBounds(x_lb, x_ub)
        for residual, costs, target in zip(entry.hand, entry.costs, targets, strict=True):
            residual.reference = target
            costs.changeCostStatus('hand', bool(request.hand_task))
        u_e = np.where(una, 0.0, self.model.gravity_torque(q_e))
        for control in entry.controls:
            control.reference = u_e
        x_e = np.r_[q_e, np.zeros(k)]
        entry.terminal_state.reference = x_e
        w = np.r_[np.ones(k), s.terminal_velocity_scale * np.ones(k)]
        if request.free_angles is not None:
            w[:k][np.asarray(request.free_angles, dtype=bool)] = 0.0
        entry.terminal_activation.weights = w**2
        x0 = np.r_[q, v]
        entry.problem.x0 = x0
        xs0, us0, feasible = self._guess(entry, request, x0, q_e, u_e)
        iterations = request.max_iterations or (
            s.replan_iterations if request.warm is not None else s.cold_iterations
        )
        solver = entry.solver
        try:
            converged = bool(solver.solve(xs0, us0, iterations, feasible))
        except self._croc.Exception as exc:
            METER.ddp += s.knots  # the failed solve's first pass, at least
            return PlanResult(PlanStatus.SOLVER_FAILED, None, f'recovery plan: {exc}')
        METER.ddp += (int(solver.iter) + 1) * s.knots  # the modelled latency's work
        xs, us = np.array(solver.xs), np.array(solver.us)
        # Converged, the last step was negligible and the solver's gains belong to the returned
        # trajectory; otherwise they are one step stale and are swept again.
        gains = np.array(solver.K) if converged else self._gains(solver)
        if gains is None:
            return PlanResult(PlanStatus.SOLVER_FAILED, None, 'the Riccati sweep failed')
        if not (np.all(np.isfinite(xs)) and np.all(np.isfinite(us))):
            return PlanResult(PlanStatus.SOLVER_FAILED, None, 'a non-finite trajectory')
        us[:, una] = 0.0
        gains[:, una, :] = 0.0
        key = una.tobytes() + x_e.tobytes() + targets[-1].tobytes() + bytes([request.hand_task])
        if key not in self._holds:  # one Riccati solve per goal, not per re-plan
            if len(self._holds) >= HOLD_CACHE:
                self._holds.pop(next(iter(self._holds)))
            last = entry.problem.runningModels[-1]
            self._holds[key] = stationary_gain(last, x_e, u_e, una)
        hold = self._holds[key]
        plan = RecoveryPlan(
            t0=float(request.t0),
            dt=s.dt,
            xs=xs,
            us=us,
            gains=gains,
            unactuated=una.copy(),
            equilibrium=q_e.copy(),
            hold_torque=u_e,
            hold_gain=gains[-1].copy() if hold is None else hold,
            cost=float(solver.cost),
            iterations=int(solver.iter),
            solve_time=time.perf_counter() - start,
            converged=converged,
        )
        status = PlanStatus.CONVERGED if converged else PlanStatus.ITERATION_CAP
        return PlanResult(status, plan)

    def _guess(
        self,
        entry: _Problem,
        request: PlanRequest,
        x0: np.ndarray,
        q_e: np.ndarray,
        u_e: np.ndarray,
    ) -> Guess:
        """Closed-loop rollout of the previous plan, else it shifted, else the cold guess."""
        if request.warm is not None:
            box = self.bounds(request.unactuated)
            velocity = self.model.limits.velocity
            guess = closed_loop_rollout(entry.problem, request.warm, x0, request.t0, box, velocity)
            return guess or shifted_guess(request.warm, x0, request.t0, self.settings.knots)
        return cold_guess(x0, q_e, u_e, self.settings.knots)

    def _gains(self, solver: Any) -> np.ndarray | None:
        """The Riccati gains at the returned trajectory (module docstring); None if the
        sweep fails even regularised."""
        solver.setCandidate(solver.xs, solver.us, True)
        for _ in range(4):
            try:
                solver.computeDirection(True)
            except self._croc.Exception:
                solver.preg = max(1e3 * solver.preg, 1e-6)  # Q_uu not positive: regularise
                continue
            gains = np.array(solver.K)
            if np.all(np.isfinite(gains)):
                return gains
        return None
