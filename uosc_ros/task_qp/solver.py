"""The task QP of eq. 28–31 for one arm: build, solve, and the torque of eq. 29."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from uosc_ros.config import TaskQpConfig
from uosc_ros.config.choices import row_indices
from uosc_ros.errors import MalformedInputError
from uosc_ros.osc.terms import OscTerms, UnderactuatedOsc
from uosc_ros.qp.backend import QpSolverBackend
from uosc_ros.qp.factory import make_backend
from uosc_ros.qp.problem import QpProblem
from uosc_ros.safe import safe_torque
from uosc_ros.task_qp.problem import N_TASK, TaskQpBuffers, build_task_qp
from uosc_ros.types import Actuation, RobotState, SolveResult, SolveStatus

UNACTUATED_ROW_BOUND = 1.0  # |bound| on the identically-zero rows of failed joints


@dataclass(slots=True)
class TaskQpSolution(SolveResult):
    """One tick of the task QP; every array finite. ``x_dd`` is ẍ′ (the fallback's clip(ẍ*)
    when not found), ``cost`` eq. 28 at ẍ′ with its constant (Fig. 6)."""

    chi_a: np.ndarray = field(default_factory=lambda: np.zeros(N_TASK))  # ẍ* − M_a ẍ′ − J̇q̇
    chi_u: np.ndarray = field(default_factory=lambda: np.zeros(N_TASK))  # M_u ẍ′ + ẍ_u2
    active_torque: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))  # (k,)
    active_bounds: np.ndarray = field(default_factory=lambda: np.zeros(N_TASK, dtype=bool))


@dataclass(frozen=True)
class _Limits:
    """Torque limits and the row bounds of the current actuation (±1 on failed rows)."""

    actuation: Actuation
    lower: np.ndarray  # [N·m] (k,)
    upper: np.ndarray


class TaskQp:
    """Eq. 28–31 for k joints with a fixed-size, preallocated QP.

    The cost is built as a least-squares residual ρ = Bẍ′ + d (``uosc_ros.task_qp.problem``),
    so ρ = [−√H_a χ_a; √H_u χ_u], P = BᵀB (exactly symmetric), q = Bᵀd and c = ½‖d‖².

    :param config: H_a, H_u (eq. 28), the box of eq. 31, the solver.
    :param torque_lower: Γ_lb [N·m] (k,); must be ≤ 0.
    :param torque_upper: Γ_ub [N·m] (k,); must be ≥ 0.
    :param backend: a solver for (n, 0, k) problems; default ``config.solver``.
    :param rows: the task rows of the state: 3 (the position), 6 (the pose) or the pose
        rows selected (indices into x y z rx ry rz; the state then holds those rows only).
    :param unconstrained_shortcut: when the unconstrained minimiser −P⁻¹q already satisfies
        every constraint it is the exact optimum of this convex QP, so the solver is not
        called (status ``SHORTCUT``). False always calls the solver.
    :raises MalformedInputError: limits of the wrong size, NaN, or not containing 0.
    :raises ConfigError: unknown solver.
    """

    def __init__(
        self,
        config: TaskQpConfig,
        torque_lower: np.ndarray,
        torque_upper: np.ndarray,
        backend: QpSolverBackend | None = None,
        unconstrained_shortcut: bool = True,
        rows: int | tuple[int, ...] = N_TASK,
    ) -> None:
        self.k = k = int(np.shape(torque_lower)[0])
        self.rows = row_indices(rows)
        self.n = n = len(self.rows)
        self.torque_lower, self.torque_upper = self._checked_limits(torque_lower, torque_upper)
        self.buffers = TaskQpBuffers.allocate(k, n)
        self.problem = self.buffers.problem
        self.h_a, self.h_u = np.zeros(n), np.zeros(n)
        self._set_weights(config)
        self.backend = backend or make_backend(config.solver, n, 0, k)
        self.unconstrained_shortcut = unconstrained_shortcut
        self._r_a = np.zeros(n)
        self._tau0 = np.zeros(k)
        self._limits = self._limits_for(Actuation.full(k))
        self._free_feasible = False

    def _checked_limits(
        self, lower: np.ndarray, upper: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        lower, upper = np.array(lower, dtype=float), np.array(upper, dtype=float)
        if lower.shape != (self.k,) or upper.shape != (self.k,):
            raise MalformedInputError(f'torque limits must have {self.k} entries')
        if not (np.all(lower <= 0.0) and np.all(upper >= 0.0)):
            raise MalformedInputError('torque limits must contain 0 (failed joints get 0 N·m)')
        return lower, upper

    def _set_weights(self, config: TaskQpConfig) -> None:
        """H_a, H_u, their square roots (the residual's weights) and the box of eq. 31."""
        n = self.n
        self.h_a[:], self.h_u[:] = config.weights(self.rows)
        sqrt_h = np.sqrt(np.concatenate([self.h_a, self.h_u]))
        self._weights = (sqrt_h[:n].copy(), sqrt_h[n:].copy())
        self._chi_scale = 1.0 / np.concatenate([-sqrt_h[:n], sqrt_h[n:]])
        self.problem.lb[:], self.problem.ub[:] = config.box(self.rows)

    def reconfigure(
        self, config: TaskQpConfig, torque_lower: np.ndarray, torque_upper: np.ndarray
    ) -> None:
        """H_a, H_u, the box of eq. 31 and the torque limits from the next tick on (the
        solver, its warm start and the sizes stay).

        :raises MalformedInputError: limits of the wrong size or not containing 0; nothing
            is changed then.
        """
        lower, upper = self._checked_limits(torque_lower, torque_upper)
        np.copyto(self.torque_lower, lower)
        np.copyto(self.torque_upper, upper)
        self._set_weights(config)
        self._limits = self._limits_for(self._limits.actuation)

    def reset(self) -> None:
        """Forget the solver's warm start."""
        self.backend.reset()

    def _limits_for(self, actuation: Actuation) -> _Limits:
        una = actuation.unactuated
        return _Limits(
            actuation,
            np.where(una, -UNACTUATED_ROW_BOUND, self.torque_lower),
            np.where(una, UNACTUATED_ROW_BOUND, self.torque_upper),
        )

    # -- eq. 28–31 as data -----------------------------------------------------------------

    def build(
        self, state: RobotState, terms: OscTerms, x_dd_ref: np.ndarray, q_dd_null: np.ndarray
    ) -> QpProblem:
        """Fill the QP of eq. 28–31 for this tick (overwrites and returns ``self.problem``).

        ``problem.constant`` holds c, so ``problem.objective(ẍ′)`` is eq. 28 itself.
        """
        if terms.actuation is not self._limits.actuation:
            self._limits = self._limits_for(terms.actuation)
        p = self.problem
        np.subtract(x_dd_ref, state.jdot_qdot, out=self._r_a)
        # Eq. 29 substituted: Γ = T ẍ′ + τ₀; eq. 30 on T ẍ′ (τ₀ and T vanish on failed rows).
        tau0 = UnderactuatedOsc.null_space_torque(terms, q_dd_null)
        tau0 += terms.bias_torque
        self._tau0 = tau0
        limits = self._limits
        p.constant, self._free_feasible = build_task_qp(
            (terms.m_a, terms.m_u, terms.x_u2, terms.task_map),
            self._weights,
            self._r_a,
            tau0,
            (limits.lower, limits.upper, p.lb, p.ub),
            self.buffers.kernel_out,
        )
        return p

    @property
    def tau0(self) -> np.ndarray:
        """τ₀ of the last :meth:`build` (k,)."""
        return self._tau0

    # -- one tick ----------------------------------------------------------------------------

    def solve(
        self,
        state: RobotState,
        terms: OscTerms,
        x_dd_ref: np.ndarray,
        q_dd_null: np.ndarray,
        posture_weight: float | None = None,
    ) -> TaskQpSolution:
        """Solve eq. 28–31 and return ẍ′ and Γ; never raises (see the package's fallback).

        ``posture_weight`` is not used: the null space of eq. 29 is eq. 16's.
        """
        t0 = time.perf_counter()
        try:
            problem = self.build(state, terms, x_dd_ref, q_dd_null)
        except Exception as exc:  # malformed terms: keep the controller alive
            problem = None
            reason = f'build_error:{type(exc).__name__}'
        build_time = time.perf_counter() - t0
        if problem is not None:
            # The limits and the box were validated once; only the tick's data can be NaN.
            total = problem.P.sum() + problem.q.sum() + problem.C.sum() + self._tau0.sum()
            reason = '' if math.isfinite(total) else 'non_finite_input'
        if problem is None or reason:
            solution = self._fallback(state, terms, x_dd_ref, q_dd_null, reason)
        elif self.unconstrained_shortcut and self._free_feasible:
            x = self.buffers.x_free.copy()
            no_rows, no_box = np.zeros(self.k, dtype=bool), np.zeros(self.n, dtype=bool)
            solution = self._solution(x, SolveStatus.SHORTCUT, 'unconstrained', no_rows, no_box)
        else:
            result = self.backend.solve(problem, check=False)
            if not result.found:
                solution = self._fallback(state, terms, x_dd_ref, q_dd_null, result.status)
                solution.solve_time, solution.iterations = result.solve_time, result.iterations
            else:  # (the ±1 rows of failed joints are never active)
                solution = self._solution(
                    result.x, SolveStatus.SOLVED, result.status, result.active_in,
                    result.active_box,
                )  # fmt: skip
                solution.solve_time, solution.iterations = result.solve_time, result.iterations
        solution.build_time = build_time
        return solution

    def _solution(
        self,
        x: np.ndarray,
        status: SolveStatus,
        detail: str,
        active_torque: np.ndarray,
        active_bounds: np.ndarray,
    ) -> TaskQpSolution:
        """Γ = T ẍ′ + τ₀ (eq. 29) clipped to the limits, and the residuals of eq. 28."""
        raw = self.problem.C.dot(x)
        raw += self._tau0
        tau = np.minimum(raw, self.torque_upper)
        np.maximum(tau, self.torque_lower, out=tau)
        tau[self._limits.actuation.unactuated_idx] = 0.0
        chi_a, chi_u, cost = self._residuals(x)
        return TaskQpSolution(
            tau=tau,
            tau_raw=raw,
            x_dd=x,
            status=status,
            detail=detail,
            cost=cost,
            chi_a=chi_a,
            chi_u=chi_u,
            active_torque=active_torque,
            active_bounds=active_bounds,
        )

    def _residuals(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
        """χ_a, χ_u of eq. 28 from ρ = Bẍ′ + d of the last build, and the cost ½‖ρ‖²."""
        rho = self.buffers.B.dot(x)
        rho += self.buffers.d
        chi = rho * self._chi_scale
        return chi[: self.n], chi[self.n :], 0.5 * float(rho.dot(rho))

    def _fallback(
        self,
        state: RobotState,
        terms: OscTerms,
        x_dd_ref: np.ndarray,
        q_dd_null: np.ndarray,
        reason: str,
    ) -> TaskQpSolution:
        """Eq. 16 with clip(ẍ*) and clipped torque; safe torque if the terms are not finite."""
        lb, ub = self.problem.lb, self.problem.ub
        ref = np.asarray(x_dd_ref, dtype=float)
        if ref.shape != (self.n,):
            ref = np.zeros(self.n)
        x = np.clip(np.where(np.isfinite(ref), ref, 0.0), lb, ub)
        actuation = terms.actuation
        una = np.asarray(actuation.unactuated, dtype=bool)
        tau = np.full(self.k, np.nan)
        try:
            tau0 = UnderactuatedOsc.null_space_torque(terms, q_dd_null) + terms.bias_torque
            tau = terms.task_map @ x + tau0
        except Exception:
            pass
        if not np.all(np.isfinite(tau)):
            reason += ';safe_torque'
            tau = self._safe_torque(state, actuation)
        raw = tau.copy()
        np.clip(tau, self.torque_lower, self.torque_upper, out=tau)
        tau[una] = 0.0
        try:
            chi_a = ref - state.jdot_qdot - terms.m_a.dot(x)
            chi_u = terms.m_u.dot(x) + terms.x_u2
            cost = 0.5 * float(chi_a.dot(self.h_a * chi_a) + chi_u.dot(self.h_u * chi_u))
        except Exception:
            chi_a = chi_u = np.zeros(self.n)
            cost = float('inf')
        if not (np.all(np.isfinite(chi_a)) and np.all(np.isfinite(chi_u)) and np.isfinite(cost)):
            chi_a, chi_u, cost = np.zeros(self.n), np.zeros(self.n), float('inf')
        with np.errstate(invalid='ignore'):
            at_limit = (raw <= self.torque_lower) | (raw >= self.torque_upper)
        return TaskQpSolution(
            tau=tau,
            tau_raw=raw,
            x_dd=x,
            status=SolveStatus.FALLBACK,
            detail=reason,
            cost=cost,
            chi_a=chi_a,
            chi_u=chi_u,
            active_torque=at_limit & ~una,
            active_bounds=(x <= lb) | (x >= ub),
        )

    def _safe_torque(self, state: RobotState, actuation: Actuation) -> np.ndarray:
        try:
            tau = safe_torque(state, actuation, self.torque_lower, self.torque_upper)
        except Exception:
            tau = np.zeros(self.k)
        if not np.all(np.isfinite(tau)):
            tau = np.zeros(self.k)
        return tau
