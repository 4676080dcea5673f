"""A reaction plan for a joint failure: an optimal-control problem solved from the fault.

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
    s.t. q̈_k = FD(q_k, q̇_k, Γ_k)          (eq. 1, Pinocchio's ABA), RK or Euler step dt
         Γ_lb ≤ Γ_k ≤ Γ_ub,  Γ_k,i = 0 for every un-actuated joint i   (eq. 2)

where B is a quadratic barrier that is zero inside [q_lower + m, q_upper − m] and
|q̇| ≤ β q̇_max for the actuated joints (the hard stops and no speed bound for the passive
ones, which only the arm's own stops limit). It is solved with Crocoddyl's box-FDDP
(controls boxed, states penalised), warm-started from gravity compensation.

The plan is not sent to the motors: it is a joint-space reference (q_k, q̇_k, q̈_k) that
the core gives the dynamics QP as its posture task, q̈₀ = q̈_k + k_p(q_k − q) +
k_d(q̇_k − q̇), while the QP keeps the hand task, the exact under-actuation and every limit.
The model error of the plan's integration step is the QP's to absorb.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from uosc_ros.config import FaultPlanConfig
from uosc_ros.core.reaction import JointPlan
from uosc_ros.errors import ConfigError
from uosc_ros.model import RobotModel

RK_TYPES = {'rk2': 'two', 'rk3': 'three', 'rk4': 'four'}  # Crocoddyl's Runge-Kutta


def import_crocoddyl() -> Any:
    """The crocoddyl module, or a ConfigError saying how to install it (both planners)."""
    try:
        import crocoddyl
    except ImportError as exc:  # pragma: no cover - an installation error, not a code path
        raise ConfigError(
            'the fault plans need crocoddyl (pip install -r requirements.txt, or rosdep)'
        ) from exc
    return crocoddyl


class FaultPlanner:
    """Plans the reaction to a set of failed joints (see the module docstring).

    The shooting problem of each actuation (which joints are failed) is built on first
    use and kept: a later plan for the same failure only resets x₀, the hand targets and
    the warm start.
    """

    def __init__(self, model: RobotModel, settings: FaultPlanConfig | None = None) -> None:
        self.settings = settings or FaultPlanConfig()
        self.model = model
        self._croc = import_crocoddyl()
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
        converged = bool(solver.solve([x0] * (n + 1), [u0] * n, self.settings.iterations))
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
