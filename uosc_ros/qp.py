"""The paper's task optimisation (eq. 26–31): an amended reference ẍ′ for eq. 16.

Convention (the one of ``uosc_ros.osc``: q̈* = J̄ ẍ, no J̇q̇ inside the decomposition)
-----------------------------------------------------------------------------------
The decision variable is ẍ′ ∈ R³. Substituted into eq. 16 it produces

    ẍ′_a  = M_a ẍ′,  M_a = J SᵀS J̄        (``terms.m_a``)
    ẍ′_u1 = M_u ẍ′,  M_u = J (I − SᵀS) J̄  (``terms.m_u``)

and the residuals of the conditions eq. 26 and eq. 27 are

    χ_a = ẍ* − ẍ′_a − J̇q̇ = r_a − M_a ẍ′,   r_a = ẍ* − J̇q̇
    χ_u = ẍ′_u1 + ẍ_u2 = M_u ẍ′ + ẍ_u2     (ẍ_u2 = ``terms.x_u2``, fixed at this instant).

The paper prints J̄(ẍ′ − J̇q̇) inside χ; this package uses J̄ ẍ′ everywhere (see osc.py), so
the closed loop is ẍ = ẍ′ + ẍ_u2 + J̇q̇ while no torque limit is hit.

The QP (3 variables, k two-sided rows, a box)
---------------------------------------------
Eq. 28 with diagonal H_a = diag(``h_a``), H_u = diag(``h_u``):

    ½(χ_aᵀH_aχ_a + χ_uᵀH_uχ_u) = ½ẍ′ᵀPẍ′ + qᵀẍ′ + c,
    P = M_aᵀH_aM_a + M_uᵀH_uM_u,   q = −M_aᵀH_a r_a + M_uᵀH_u ẍ_u2,
    c = ½(r_aᵀH_a r_a + ẍ_u2ᵀH_u ẍ_u2).

P is positive definite whenever M_a + M_u = J J̄ = I (Λ not damped): Pẍ′ = 0 needs
M_aẍ′ = M_uẍ′ = 0. Eq. 29 is substituted, not passed as an equality:
Γ(ẍ′) = T ẍ′ + τ₀, T = ``terms.task_map`` = SᵀĴ⁺Λ, τ₀ = Sᵀ(NᵀΓ_a,0 + S̄ᵀ(b + g)).
Eq. 30 becomes the k rows τ_lb − τ₀ ≤ T ẍ′ ≤ τ_ub − τ₀; the rows of un-actuated joints are
identically zero (T and τ₀ vanish there) and get the bounds [−1, 1], so the problem keeps
its size k and the solver is allocated once. Eq. 31 is the box ẍ_lb ≤ ẍ′ ≤ ẍ_ub.

Fallback (``found=False``)
--------------------------
When the solver fails (infeasible: the torque limits cannot hold the arm; iteration cap;
non-finite input), the command is the plain eq. 16 with ẍ* clipped to the box of eq. 31
(non-finite entries of ẍ* replaced by 0): Γ = clip(T clip(ẍ*) + τ₀, τ_lb, τ_ub), zero on
un-actuated joints. If T or τ₀ is not finite either, Γ is the package's safe torque
(``uosc_ros.controller.safe_torque``), or zero if even that is not finite. Nothing returned
is ever NaN; ``cost`` is inf when it cannot be evaluated.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from uosc_ros import _kernels
from uosc_ros.config import ControllerConfig
from uosc_ros.errors import MalformedInputError
from uosc_ros.model import RobotState
from uosc_ros.osc import Actuation, OscTerms, UnderactuatedOsc
from uosc_ros.qp_backend import QpProblem, QpResult, QpSolverBackend, make_backend

N_TASK = 3  # the paper's 3-D position task
UNACTUATED_ROW_BOUND = 1.0  # |bound| on the identically-zero rows of failed joints


@dataclass
class TaskQpSolution:
    """One tick of the task QP; every array finite."""

    x_dd: np.ndarray  # ẍ′ [m/s²] (3,) (the fallback reference when not found)
    tau: np.ndarray  # Γ of eq. 29 [N·m] (k,), within limits, exactly 0 on failed joints
    found: bool
    status: str
    cost: float  # eq. 28 at x_dd, constant included (Fig. 6) [m²/s⁴ weighted]
    chi_a: np.ndarray  # χ_a = ẍ* − M_a ẍ′ − J̇q̇ (3,)
    chi_u: np.ndarray  # χ_u = M_u ẍ′ + ẍ_u2 (3,)
    solve_time: float  # [s]
    build_time: float  # [s]
    iterations: int
    active_torque: np.ndarray  # bool (k,): Γ_i at a torque limit (eq. 30)
    active_bounds: np.ndarray  # bool (3,): ẍ′_i at a bound (eq. 31)
    fallback: bool


class TaskQp:
    """Eq. 28–31 for k joints with a fixed-size, preallocated QP.

    The cost is built as a least-squares residual ρ = Bẍ′ + d with
    B = [√H_a M_a; √H_u M_u] and d = [−√H_a r_a; √H_u ẍ_u2], so ρ = [−√H_a χ_a; √H_u χ_u],
    P = BᵀB (exactly symmetric), q = Bᵀd and c = ½‖d‖².

    :param config: ``h_a``, ``h_u`` (eq. 28), ``x_dd_lower``/``x_dd_upper`` (eq. 31),
        ``qp_solver``.
    :param k: number of joints.
    :param torque_lower: Γ_lb [N·m] (k,), as resolved by ``ControllerCore``; must be ≤ 0.
    :param torque_upper: Γ_ub [N·m] (k,); must be ≥ 0.
    :param backend: a solver for (3, 0, k) problems; default from ``config.qp_solver``.
    :param unconstrained_shortcut: when the unconstrained minimiser −P⁻¹q already satisfies
        every constraint it is the exact optimum of this convex QP, so the solver is not
        called (status ``solved:unconstrained``). False always calls the solver.
    :raises MalformedInputError: limits of the wrong size, NaN, or not containing 0.
    :raises ConfigError: unknown solver.
    """

    def __init__(
        self,
        config: ControllerConfig,
        k: int,
        torque_lower: np.ndarray,
        torque_upper: np.ndarray,
        backend: QpSolverBackend | None = None,
        unconstrained_shortcut: bool = True,
    ) -> None:
        self.k = k
        self.h_a = np.array(config.h_a, dtype=float)
        self.h_u = np.array(config.h_u, dtype=float)
        self.torque_lower = np.array(torque_lower, dtype=float)
        self.torque_upper = np.array(torque_upper, dtype=float)
        if self.torque_lower.shape != (k,) or self.torque_upper.shape != (k,):
            raise MalformedInputError(f'torque limits must have {k} entries')
        if not (np.all(self.torque_lower <= 0.0) and np.all(self.torque_upper >= 0.0)):
            raise MalformedInputError('torque limits must contain 0 (failed joints get 0 N·m)')
        self.problem = QpProblem.allocate(N_TASK, 0, k)
        self.problem.lb[:] = config.x_dd_lower
        self.problem.ub[:] = config.x_dd_upper
        self.backend = backend or make_backend(config.qp_solver, N_TASK, 0, k)
        # Constant weights and work arrays of the 1 kHz path.
        self._sqrt_h = np.sqrt(np.concatenate([self.h_a, self.h_u]))
        self._chi_scale = 1.0 / np.concatenate([-self._sqrt_h[:N_TASK], self._sqrt_h[N_TASK:]])
        self._B = np.zeros((2 * N_TASK, N_TASK))
        self._d = np.zeros(2 * N_TASK)
        self._sqrt_ha = self._sqrt_h[:N_TASK].copy()
        self._sqrt_hu = self._sqrt_h[N_TASK:].copy()
        self._r_a = np.zeros(N_TASK)
        self._tau0 = np.zeros(k)
        self._actuation: Actuation | None = None
        self._lower_eff = self.torque_lower.copy()  # limits with ±1 on failed joints' rows
        self._upper_eff = self.torque_upper.copy()
        self._unactuated_idx = np.zeros(0, dtype=int)
        self.unconstrained_shortcut = unconstrained_shortcut
        self._x_free = np.zeros(N_TASK)
        self._free_feasible = False

    def _set_actuation(self, actuation: Actuation) -> None:
        """Row bounds of the failed joints: [−1, 1] on their identically-zero rows."""
        self._actuation = actuation
        una = actuation.unactuated
        self._lower_eff = np.where(una, -UNACTUATED_ROW_BOUND, self.torque_lower)
        self._upper_eff = np.where(una, UNACTUATED_ROW_BOUND, self.torque_upper)
        self._unactuated_idx = actuation.unactuated_idx.copy()

    # -- eq. 28–31 as data -----------------------------------------------------------------

    def build(
        self, state: RobotState, terms: OscTerms, x_dd_ref: np.ndarray, q_dd_null: np.ndarray
    ) -> QpProblem:
        """Fill the QP of eq. 28–31 for this tick (overwrites and returns ``self.problem``).

        ``problem.constant`` holds c, so ``problem.objective(ẍ′)`` is eq. 28 itself.
        """
        if terms.actuation is not self._actuation:
            self._set_actuation(terms.actuation)
        p = self.problem
        np.subtract(x_dd_ref, state.jdot_qdot, out=self._r_a)
        # Eq. 29 substituted: Γ = T ẍ′ + τ₀; eq. 30 on T ẍ′ (τ₀ and T vanish on failed rows).
        tau0 = UnderactuatedOsc.null_space_torque(terms, q_dd_null)
        tau0 += terms.bias_torque
        self._tau0 = tau0
        p.constant, self._free_feasible = _kernels.task_qp_build(
            terms.m_a,
            terms.m_u,
            self._sqrt_ha,
            self._sqrt_hu,
            self._r_a,
            terms.x_u2,
            terms.task_map,
            tau0,
            self._lower_eff,
            self._upper_eff,
            p.lb,
            p.ub,
            self._B,
            self._d,
            p.P,
            p.q,
            p.C,
            p.l,
            p.u,
            self._x_free,
        )
        return p

    @property
    def tau0(self) -> np.ndarray:
        """τ₀ of the last :meth:`build` (k,)."""
        return self._tau0

    # -- one tick ----------------------------------------------------------------------------

    def solve(
        self, state: RobotState, terms: OscTerms, x_dd_ref: np.ndarray, q_dd_null: np.ndarray
    ) -> TaskQpSolution:
        """Solve eq. 28–31 and return ẍ′ and Γ; never raises (see the module's fallback)."""
        t0 = time.perf_counter()
        try:
            problem = self.build(state, terms, x_dd_ref, q_dd_null)
        except Exception as exc:  # malformed terms: keep the controller alive
            reason = f'build_error:{type(exc).__name__}'
            return self._fallback(state, terms, x_dd_ref, q_dd_null, reason, t0, None)
        build_time = time.perf_counter() - t0
        # The limits and the box were validated once; only the tick's data can be non-finite.
        total = problem.P.sum() + problem.q.sum() + problem.C.sum() + self._tau0.sum()
        if not math.isfinite(total):
            return self._fallback(
                state, terms, x_dd_ref, q_dd_null, 'non_finite_input', t0, None, build_time
            )
        if self.unconstrained_shortcut and self._free_feasible:
            return self._solution(
                self._x_free.copy(),
                'solved:unconstrained',
                0.0,
                build_time,
                0,
                np.zeros(self.k, dtype=bool),
                np.zeros(N_TASK, dtype=bool),
            )
        result = self.backend.solve(problem, check=False)
        if not result.found:
            return self._fallback(
                state, terms, x_dd_ref, q_dd_null, result.status, t0, result, build_time
            )
        # The ±1 rows of failed joints are never active.
        return self._solution(
            result.x,
            result.status,
            result.solve_time,
            build_time,
            result.iterations,
            result.active_in,
            result.active_box,
        )

    def _solution(
        self,
        x: np.ndarray,
        status: str,
        solve_time: float,
        build_time: float,
        iterations: int,
        active_torque: np.ndarray,
        active_bounds: np.ndarray,
    ) -> TaskQpSolution:
        """Γ = T ẍ′ + τ₀ (eq. 29) clipped to the limits, and the residuals of eq. 28."""
        tau = self.problem.C.dot(x)
        tau += self._tau0
        np.minimum(tau, self.torque_upper, out=tau)
        np.maximum(tau, self.torque_lower, out=tau)
        tau[self._unactuated_idx] = 0.0
        chi_a, chi_u, cost = self._residuals(x)
        return TaskQpSolution(
            x_dd=x,
            tau=tau,
            found=True,
            status=status,
            cost=cost,
            chi_a=chi_a,
            chi_u=chi_u,
            solve_time=solve_time,
            build_time=build_time,
            iterations=iterations,
            active_torque=active_torque,
            active_bounds=active_bounds,
            fallback=False,
        )

    def _residuals(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
        """χ_a, χ_u of eq. 28 from ρ = Bẍ′ + d of the last build, and the cost ½‖ρ‖²."""
        rho = self._B.dot(x)
        rho += self._d
        chi = rho * self._chi_scale
        return chi[:N_TASK], chi[N_TASK:], 0.5 * float(rho.dot(rho))

    def _fallback(
        self,
        state: RobotState,
        terms: OscTerms,
        x_dd_ref: np.ndarray,
        q_dd_null: np.ndarray,
        reason: str,
        t0: float,
        result: QpResult | None,
        build_time: float | None = None,
    ) -> TaskQpSolution:
        """Eq. 16 with clip(ẍ*) and clipped torque; safe torque if the terms are not finite."""
        lb, ub = self.problem.lb, self.problem.ub
        ref = np.asarray(x_dd_ref, dtype=float)
        if ref.shape != (N_TASK,):
            ref = np.zeros(N_TASK)
        x = np.clip(np.where(np.isfinite(ref), ref, 0.0), lb, ub)
        una = np.asarray(terms.actuation.unactuated, dtype=bool)
        tau = np.full(self.k, np.nan)
        try:
            tau0 = UnderactuatedOsc.null_space_torque(terms, q_dd_null) + terms.bias_torque
            tau = terms.task_map @ x + tau0
        except Exception:
            pass
        if not np.all(np.isfinite(tau)):
            reason += ';safe_torque'
            tau = self._safe_torque(state, una)
        raw = tau.copy()
        np.clip(tau, self.torque_lower, self.torque_upper, out=tau)
        tau[una] = 0.0
        try:
            chi_a = ref - state.jdot_qdot - terms.m_a.dot(x)
            chi_u = terms.m_u.dot(x) + terms.x_u2
            cost = 0.5 * float(chi_a.dot(self.h_a * chi_a) + chi_u.dot(self.h_u * chi_u))
        except Exception:
            chi_a = chi_u = np.zeros(N_TASK)
            cost = float('inf')
        if not (np.all(np.isfinite(chi_a)) and np.all(np.isfinite(chi_u)) and np.isfinite(cost)):
            chi_a, chi_u, cost = np.zeros(N_TASK), np.zeros(N_TASK), float('inf')
        with np.errstate(invalid='ignore'):
            at_limit = (raw <= self.torque_lower) | (raw >= self.torque_upper)
        return TaskQpSolution(
            x_dd=x,
            tau=tau,
            found=False,
            status=reason,
            cost=cost,
            chi_a=chi_a,
            chi_u=chi_u,
            solve_time=0.0 if result is None else result.solve_time,
            build_time=(time.perf_counter() - t0) if build_time is None else build_time,
            iterations=0 if result is None else result.iterations,
            active_torque=at_limit & ~una,
            active_bounds=(x <= lb) | (x >= ub),
            fallback=True,
        )

    def _safe_torque(self, state: RobotState, unactuated: np.ndarray) -> np.ndarray:
        from uosc_ros.controller import safe_torque

        try:
            tau = safe_torque(
                state,
                Actuation.from_mask(unactuated.astype(float), self.k),
                self.torque_lower,
                self.torque_upper,
            )
        except Exception:
            tau = np.zeros(self.k)
        if not np.all(np.isfinite(tau)):
            tau = np.zeros(self.k)
        return tau
