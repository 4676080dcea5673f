"""A reaction plan for a joint failure: an optimal-control problem solved once, at the fault.

Beyond the paper. A one-step QP (``dynamics_qp``) sees neither the velocity limits coming
nor which way a free-swinging joint should be let go: after a shoulder-yaw failure it
holds the hand for a few hundred milliseconds and then loses it on the branch where the
elbow must straighten (docs/compare/fail-ShY.md). Over a horizon of a second or more the
way out is visible: let the passive joint swing the way gravity takes it, with the
actuated joints following the self-motion that keeps the hand in place, at the speed they
can follow.

``FaultPlanner`` poses that as a finite-horizon optimal-control problem over the state
x = (q, q̇) and the torque Γ, from the measured state at the fault:

::

    min  Σ_k  w_x ‖x_ee(q_k) − x*_k‖² + w_l B(q_k, q̇_k) + w_d ‖q̇_k‖² + w_u ‖Γ_k‖²
    s.t. q̈_k = FD(q_k, q̇_k, Γ_k)          (eq. 1, Pinocchio's ABA), Euler step dt
         Γ_lb ≤ Γ_k ≤ Γ_ub,  Γ_k,i = 0 for every un-actuated joint i   (eq. 2)

where B is a quadratic barrier that is zero inside [q_lower + m, q_upper − m] and
|q̇| ≤ β q̇_max for the actuated joints (the hard stops and no speed bound for the passive
ones, which only the arm's own stops limit). It is solved with Crocoddyl's box-FDDP
(controls boxed, states penalised), warm-started from gravity compensation.

The plan is not sent to the motors: it is a joint-space reference (q_k, q̇_k, q̈_k) that
``ControllerCore`` gives the dynamics QP as its posture task, q̈₀ = q̈_k + k_p(q_k − q) +
k_d(q̇_k − q̇), while the QP keeps the hand task, the exact under-actuation and every limit.
The model error of the coarse Euler step and of the plan is the QP's to absorb.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from uosc_ros import _kernels
from uosc_ros.errors import ConfigError
from uosc_ros.model import RobotModel

if TYPE_CHECKING:
    from uosc_ros.controller import ControllerCore, TaskTarget

RK_TYPES = {'rk2': 'two', 'rk3': 'three', 'rk4': 'four'}  # Crocoddyl's Runge-Kutta
ROLLOUT_DT = 1e-3  # [s] control tick of the rollouts that choose the reaction


@dataclass(frozen=True)
class JointPlan:
    """A joint trajectory sampled every ``dt`` from ``t0``: q (N+1, k), v (N+1, k), a (N, k)."""

    t0: float  # [s] time of the state it starts from
    dt: float  # [s]
    q: np.ndarray  # [rad]
    v: np.ndarray  # [rad/s]
    a: np.ndarray  # [rad/s²]
    tau: np.ndarray  # [N·m] (N, k) the planned torque (exactly 0 on the failed joints)
    unactuated: np.ndarray  # bool (k,), the failed joints it was planned for
    cost: float
    iterations: int
    solve_time: float  # [s] wall time of the solve
    converged: bool

    @property
    def t_end(self) -> float:
        return self.t0 + self.dt * (self.q.shape[0] - 1)

    def sample(self, t: float, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> None:
        """Write the reference at time t into q, v, a (linear in q and v, a held per step).

        Before t0 the first sample; after the end the last posture at rest.
        """
        scratch = np.zeros(q.shape[0])
        _kernels.plan_reference(
            t, self.t0, self.dt, self.q, self.v, self.a, scratch, scratch, 0.0, 0.0, q, v, a,
            np.zeros(q.shape[0]),
        )  # fmt: skip


@dataclass(frozen=True)
class FaultPlanSettings:
    """Horizon, step and weights of the fault plan (``ControllerConfig.fault_plan_*``)."""

    horizon: float = 1.5  # [s]
    dt: float = 0.01  # [s] step of the plan
    integrator: str = 'rk4'  # rk4 | rk3 | rk2 | euler (semi-implicit)
    max_iterations: int = 200
    task_weight: float = 1e4  # w_x [1/m²]
    limit_weight: float = 1e5  # w_l of the barrier
    damping_weight: float = 1e-4  # w_d [s²/rad²]
    torque_weight: float = 1e-7  # w_u [1/(N·m)²]
    position_margin: float = 0.02  # [rad] m of the barrier (actuated joints)
    speed_fraction: float = 0.95  # β of the barrier (actuated joints)
    passive_speed: float = 1e3  # bound of failed joints' |q̇| in the barrier [× q̇_max]
    passive_margin: float = 0.0  # [rad] m of the barrier on failed joints (0: their stops)

    def validate(self) -> FaultPlanSettings:
        if not (self.horizon > 0.0 and 0.0 < self.dt <= self.horizon):
            raise ConfigError('fault plan: need 0 < fault_plan_dt <= fault_plan_horizon')
        if self.integrator not in ('euler', *RK_TYPES):
            raise ConfigError(
                f'fault plan: integrator must be euler, rk2, rk3 or rk4, not {self.integrator!r}'
            )
        if self.max_iterations < 1:
            raise ConfigError('fault plan: fault_plan_iterations must be at least 1')
        weights = (self.task_weight, self.limit_weight, self.damping_weight, self.torque_weight)
        if min(weights) < 0.0 or not 0.0 < self.speed_fraction <= 1.0:
            raise ConfigError('fault plan: weights must be >= 0 and 0 < speed fraction <= 1')
        return self


def _crocoddyl() -> Any:
    try:
        import crocoddyl
    except ImportError as exc:  # pragma: no cover - an installation error, not a code path
        raise ConfigError(
            'fault_plan needs crocoddyl (pip install -r requirements.txt, or rosdep)'
        ) from exc
    return crocoddyl


class FaultPlanner:
    """Plans the reaction to a set of failed joints (see the module docstring).

    The shooting problem of each actuation (which joints are failed) is built on first
    use and kept: a later plan for the same failure only resets x₀, the hand targets and
    the warm start.
    """

    def __init__(self, model: RobotModel, settings: FaultPlanSettings | None = None) -> None:
        self.settings = (settings or FaultPlanSettings()).validate()
        self.model = model
        self._croc = _crocoddyl()
        self._problems: dict[bytes, tuple[Any, Any, list[Any]]] = {}
        self.n_knots = int(round(self.settings.horizon / self.settings.dt))

    def _problem(self, unactuated: np.ndarray) -> tuple[Any, Any, list[Any]]:
        key = np.asarray(unactuated, dtype=bool).tobytes()
        if key in self._problems:
            return self._problems[key]
        croc, s, m = self._croc, self.settings, self.model
        pin_model = m.model
        k = m.nv
        lim = m.limits
        state = croc.StateMultibody(pin_model)
        actuation = croc.ActuationModelFull(state)
        nu = actuation.nu
        una = np.asarray(unactuated, dtype=bool)
        x_lb = np.concatenate([lim.lower + s.position_margin, -s.speed_fraction * lim.velocity])
        x_ub = np.concatenate([lim.upper - s.position_margin, s.speed_fraction * lim.velocity])
        x_lb[:k][una] = lim.lower[una] + s.passive_margin
        x_ub[:k][una] = lim.upper[una] - s.passive_margin
        x_lb[k:][una] = -s.passive_speed * lim.velocity[una]
        x_ub[k:][una] = s.passive_speed * lim.velocity[una]
        u_lb = np.where(una, 0.0, -lim.effort)
        u_ub = np.where(una, 0.0, lim.effort)
        damping = np.concatenate([np.zeros(k), np.ones(k)])
        residuals = []
        models = []
        for _ in range(self.n_knots + 1):
            costs = croc.CostModelSum(state, nu)
            hand = croc.ResidualModelFrameTranslation(state, m.ee_frame_id, np.zeros(3), nu)
            costs.addCost('hand', croc.CostModelResidual(state, hand), s.task_weight)
            barrier = croc.ActivationModelQuadraticBarrier(croc.ActivationBounds(x_lb, x_ub))
            limits = croc.ResidualModelState(state, np.zeros(2 * k), nu)
            costs.addCost('limits', croc.CostModelResidual(state, barrier, limits), s.limit_weight)
            weighted = croc.ActivationModelWeightedQuad(damping)
            rest = croc.ResidualModelState(state, np.zeros(2 * k), nu)
            costs.addCost(
                'damping', croc.CostModelResidual(state, weighted, rest), s.damping_weight
            )
            torque = croc.ResidualModelControl(state, nu)
            costs.addCost('torque', croc.CostModelResidual(state, torque), s.torque_weight)
            dam = croc.DifferentialActionModelFreeFwdDynamics(state, actuation, costs)
            dam.u_lb, dam.u_ub = u_lb, u_ub
            if s.integrator in RK_TYPES:
                rk = getattr(croc.RKType, RK_TYPES[s.integrator])
                models.append(croc.IntegratedActionModelRK(dam, rk, s.dt))
            else:
                models.append(croc.IntegratedActionModelEuler(dam, s.dt))
            residuals.append(hand)
        problem = croc.ShootingProblem(np.zeros(2 * k), models[:-1], models[-1])
        solver = croc.SolverBoxFDDP(problem)
        self._problems[key] = (problem, solver, residuals)
        return self._problems[key]

    def plan(
        self,
        q: np.ndarray,
        v: np.ndarray,
        targets: np.ndarray,
        unactuated: np.ndarray,
        t0: float = 0.0,
    ) -> JointPlan:
        """Solve the plan from (q, q̇) at time t0 for the hand targets of every knot.

        :param targets: (3,) one hand target for the whole horizon, or (N+1, 3) per knot.
        """
        problem, solver, residuals = self._problem(unactuated)
        k = self.model.nv
        n = self.n_knots
        targets = np.broadcast_to(np.asarray(targets, dtype=float), (n + 1, 3))
        if not (
            np.all(np.isfinite(targets)) and np.all(np.isfinite(q)) and np.all(np.isfinite(v))
        ):
            raise ValueError('fault plan: non-finite state or target')
        for residual, target in zip(residuals, targets, strict=True):
            residual.reference = target
        x0 = np.concatenate([q, v])
        problem.x0 = x0
        una = np.asarray(unactuated, dtype=bool)
        g = self.model.gravity_torque(q)
        u0 = np.where(una, 0.0, np.clip(g, -self.model.limits.effort, self.model.limits.effort))
        start = time.perf_counter()
        converged = bool(solver.solve([x0] * (n + 1), [u0] * n, self.settings.max_iterations))
        elapsed = time.perf_counter() - start
        xs = np.array(solver.xs)
        us = np.array(solver.us)
        accelerations = np.diff(xs[:, k:], axis=0) / self.settings.dt
        return JointPlan(
            t0=t0,
            dt=self.settings.dt,
            q=xs[:, :k].copy(),
            v=xs[:, k:].copy(),
            a=accelerations,
            tau=us,
            unactuated=una.copy(),
            cost=float(solver.cost),
            iterations=int(solver.iter),
            solve_time=elapsed,
            converged=converged,
        )


@dataclass(frozen=True)
class ReactionChoice:
    """Which reaction a fault got, from rollouts of both on the controller's own model."""

    use_plan: bool
    rms_plan: float  # [m] predicted RMS hand error tracking the plan
    rms_qp: float  # [m] predicted RMS hand error of the one-step QP alone
    rollout_time: float  # [s] wall time of both rollouts


def rollout_error(
    core: ControllerCore,
    q: np.ndarray,
    v: np.ndarray,
    targets: Callable[[float], TaskTarget],
    t0: float,
    duration: float,
    dt: float = ROLLOUT_DT,
) -> float:
    """RMS hand error [m] of ``core`` closing the loop on its own model for ``duration``.

    The arm is Pinocchio's ABA under the core's torque, integrated with semi-implicit Euler
    at ``dt``. A joint that reaches a position limit is put on it and stopped by an
    inelastic impact (each step, before the positions move, while it rests there): the
    joint-space impulse e_i λ with λ = −q̇_i/(A⁻¹)_ii, so the whole arm's velocity changes
    by A⁻¹e_i λ (the stop's reaction through the inertia coupling), not the joint's alone.
    ``core`` must already hold its fault mask and plan (or none); its state is overwritten.
    """
    model = core.model
    lower, upper = model.limits.lower, model.limits.upper
    q, v = np.array(q, dtype=float), np.array(v, dtype=float)
    n = max(int(round(duration / dt)), 1)
    total = 0.0
    for i in range(n):
        t = t0 + i * dt
        target = targets(t)
        out = core.step(q, v, target, stamp=t)
        total += float(np.sum((out.x - target.x) ** 2))
        v += dt * model.forward_dynamics(q, v, out.tau)
        _stop_impacts(core.state.A, q, v, lower, upper)  # resting on a stop: before q moves
        q += dt * v
        if np.any(q < lower) or np.any(q > upper):  # arriving at a stop
            np.clip(q, lower, upper, out=q)
            _stop_impacts(core.state.A, q, v, lower, upper)
    return float(np.sqrt(total / n))


def _stop_impacts(
    A: np.ndarray, q: np.ndarray, v: np.ndarray, lower: np.ndarray, upper: np.ndarray
) -> None:
    """Inelastic impacts of the joints on a stop and moving into it, in place on v."""
    for j in np.flatnonzero(((q <= lower) & (v < 0.0)) | ((q >= upper) & (v > 0.0))):
        column = np.linalg.solve(A, np.eye(q.shape[0])[j])
        v -= column * (v[j] / column[j])
