"""The dynamics QP for one arm: one solve per tick, stop contacts, the equality shortcut."""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field

import numpy as np

from uosc_ros.config import DynamicsQpConfig
from uosc_ros.config.choices import row_indices
from uosc_ros.dynamics_qp.problem import (
    CostWeights,
    LimitSettings,
    Slot,
    TorqueOutcome,
    build_problem,
    finish,
    state_arrays,
)
from uosc_ros.dynamics_qp.stops import driven_into_stops, still_held, stops_push
from uosc_ros.errors import ConfigError, MalformedInputError
from uosc_ros.model import RobotModel
from uosc_ros.osc.terms import OscTerms
from uosc_ros.qp.factory import make_backend, resolve_solver
from uosc_ros.qp.kernels import equality_qp_solve
from uosc_ros.qp.problem import QpProblem, QpResult, result_for
from uosc_ros.safe import safe_torque
from uosc_ros.types import Actuation, RobotState, SolveResult, SolveStatus

N_TASK = 3  # the paper's 3-D position task
POSITION_MARGIN = 0.02  # [rad] distance kept from each position limit (actuated joints)
SHORTCUT_RETRY = 10  # [ticks] between attempts of the equality shortcut after one failed
# proxsuite on this problem: warm started from the previous iterate with the default
# proximal parameters (adapted ones stall the next solve); the Hessian's eigenvalues reach
# down to 2·(posture_weight + regularisation) and ProxQP's rho must stay well below that
# (docs/performance.md), so rho = 0.1·(posture_weight + regularisation) in RHO_RANGE.
PROXSUITE_OPTIONS: dict[str, object] = {'reset_proximal': True, 'max_iter': 50}
RHO_RANGE = (1e-12, 1e-8)


def _zeros(k: int = 0, dtype: type = float) -> np.ndarray:
    return np.zeros(k, dtype=dtype)


@dataclass(slots=True)
class DynamicsQpSolution(SolveResult):
    """One tick of the dynamics QP; every array finite. ``x_dd`` is ẍ*; ``cost`` the cost of
    :mod:`uosc_ros.dynamics_qp`, unscaled (inf in a fallback)."""

    q_dd: np.ndarray = field(default_factory=_zeros)  # q̈ [rad/s²] (k,)
    x_dd_predicted: np.ndarray = field(default_factory=_zeros)  # J A⁻¹(Γ − h) + J̇q̇ (n,)
    task_error: np.ndarray = field(default_factory=_zeros)  # x_dd_predicted − ẍ* (n,)
    slack: np.ndarray = field(default_factory=_zeros)  # (s_p, s_v) [rad/s²] (2k,)
    slack_norm: float = 0.0  # ‖slack‖
    equality_residual: float = 0.0  # max |(A q̈ + b + g)_i|, i un-actuated, before zeroing
    active_torque: np.ndarray = field(default_factory=lambda: _zeros(0, bool))  # (k,)
    active_position: np.ndarray = field(default_factory=lambda: _zeros(0, bool))  # (k,)
    active_velocity: np.ndarray = field(default_factory=lambda: _zeros(0, bool))  # (k,)
    solver: str = ''  # the backend's name, 'kkt' for the shortcut
    stop_contact: bool = False  # a failed joint resting on its stop was held by it


@dataclass(frozen=True)
class _Solved:
    """A solution of one problem: q̈ and what the solver said."""

    z: np.ndarray
    detail: str
    iterations: int
    objective: float
    solve_time: float
    active_in: np.ndarray
    solver: str

    @property
    def status(self) -> SolveStatus:
        return SolveStatus.SHORTCUT if self.solver == 'kkt' else SolveStatus.SOLVED


class DynamicsQp:
    """The dynamics QP of :mod:`uosc_ros.dynamics_qp` for one arm.

    :param config: the QP's weights, horizons and solver.
    :param model: the controller's model (joint position and velocity limits, k).
    :param torque_lower: Γ_lb [N·m] (k,).
    :param torque_upper: Γ_ub [N·m] (k,).
    :param position_margin: [rad] kept from each position limit of actuated joints.
    :param cost_scale: factor on the whole objective given to the solver (the minimiser is
        the same); default 1/max(H), so that the largest task weight is 1 (ProxQP's
        tolerances are absolute and it stalls on the unscaled objective).
    :param equality_shortcut: first solve the equality-constrained problem (its KKT system);
        when no limit row is violated there it is the exact optimum of the convex QP and the
        solver is not called (status SHORTCUT, solver ``kkt``). False always calls the solver.
    :param rows: the task rows of the state: 3 (the position), 6 (the pose, weighted by
        ``orientation_weight`` on the orientation rows) or the pose rows selected (indices
        into x y z rx ry rz; the state then holds those rows only).
    :param solver_options: passed to the backend (e.g. ``eps_abs``, ``max_iter``).
    :raises ConfigError: rows not pose rows or not the model's, or an unknown solver.
    """

    def __init__(
        self,
        config: DynamicsQpConfig,
        model: RobotModel,
        torque_lower: np.ndarray,
        torque_upper: np.ndarray,
        position_margin: float = POSITION_MARGIN,
        cost_scale: float | None = None,
        equality_shortcut: bool = True,
        rows: int | tuple[int, ...] = N_TASK,
        **solver_options: object,
    ) -> None:
        k = self.k = model.nv
        self.rows = row_indices(rows)
        self.n, self.config, self.h_a = len(self.rows), config, config.weights(self.rows)
        if self.rows[-1] >= model.task_dim:
            raise ConfigError(f'the model has {model.task_dim} task rows, not rows {self.rows}')
        self._auto_scale = not cost_scale  # 1/max(H), again after a reconfigure
        self.cost_scale = float(cost_scale or 1.0 / np.max(self.h_a))
        self.weights = self._cost_weights()
        self.solver_options = dict(solver_options)
        # daqp when it is installed, else proxsuite (logged once), tuned as below.
        self.solver_name = resolve_solver(config.solver)
        if self.solver_name == 'proxsuite':
            for key, value in PROXSUITE_OPTIONS.items():
                self.solver_options.setdefault(key, value)
            rho = 0.1 * (config.posture_weight + config.regularisation)
            self.solver_options.setdefault('rho', float(np.clip(rho, *RHO_RANGE)))
        self.torque_lower = np.array(torque_lower, dtype=float)
        self.torque_upper = np.array(torque_upper, dtype=float)
        if self.torque_lower.shape != (k,) or self.torque_upper.shape != (k,):
            raise MalformedInputError(f'torque limits must have {k} entries')
        lim = model.limits
        self.q_lower = lim.lower + position_margin
        self.q_upper = lim.upper - position_margin
        self.hard_lower = np.array(lim.lower, dtype=float)
        self.hard_upper = np.array(lim.upper, dtype=float)
        self.v_max = np.where(lim.velocity > 0.0, lim.velocity, np.inf)
        self._slots: dict[bytes, Slot] = {}
        self.equality_shortcut = equality_shortcut
        self._free = np.zeros(k, dtype=np.int8)  # no un-actuated joint held by a stop
        self._last_result: QpResult | None = None
        self._held: np.ndarray | None = None  # the stop contacts of the last tick
        self._skip_shortcut = 0  # ticks before the equality shortcut is tried again
        self._z_free = np.zeros(k)
        self.slot(Actuation.full(k))  # the healthy problem (an unknown solver fails here)

    def warm_up(self) -> None:
        """Allocate the problem and backend of no failure and of every single-joint failure,
        and run each backend once on a dummy problem, so that neither the first fault nor the
        first active limit stalls the 1 kHz loop on a solver set-up (ms): k + 1 solves, once,
        before the first tick. Every backend and the warm-start state are reset afterwards."""
        k = self.k
        eye = np.eye(k)
        slots = [self.slot(Actuation.full(k))]
        slots += [self.slot(Actuation.from_mask(eye[i], k)) for i in range(k)]
        state = RobotState.allocate(k, self.n)
        for slot in slots:
            self.build(state, slot.actuation, np.zeros(self.n), np.zeros(k))
            slot.problem.q[:] = 1.0
            slot.backend.solve(slot.problem, check=False)
            slot.backend.reset()
        self.reset()

    def reset(self) -> None:
        """Forget every warm start: backends, held stop contacts, the shortcut's back-off."""
        for slot in self._slots.values():
            slot.backend.reset()
        self._held = None
        self._skip_shortcut = 0
        self._last_result = None

    # -- problem data ------------------------------------------------------------------------

    def slot(self, actuation: Actuation) -> Slot:
        """The problem and backend of ``actuation`` (allocated on first use)."""
        key = actuation.key
        slot = self._slots.get(key)
        if slot is None:
            cfg, k = self.config, self.k
            u = int(actuation.unactuated_idx.size)
            problem = QpProblem.allocate(k, u, 3 * k)
            eye = np.eye(k)
            # Constant: the limit rows q̈ (position, velocity), soft with the slack weights
            # (½·soft·s² in the scaled objective is cost_scale·w_s·s²); torque rows hard.
            una = actuation.unactuated
            problem.soft = self._soft_weights(actuation)
            problem.C[:k] = eye
            problem.C[k : 2 * k] = eye
            backend = make_backend(
                self.solver_name, k, u, 3 * k, soft_rows=np.arange(2 * k), **self.solver_options
            )
            limits = LimitSettings(
                q_lower=np.where(una, self.hard_lower, self.q_lower),
                q_upper=np.where(una, self.hard_upper, self.q_upper),
                v_max=self.v_max,
                tau_lower=self.torque_lower,
                tau_upper=self.torque_upper,
                horizon=float(cfg.limit_horizon),
                velocity_horizon=float(cfg.velocity_horizon),
                braking=float(cfg.braking_acceleration),
                passive_fraction=float(cfg.passive_speed_fraction),
            )
            slot = Slot(actuation, problem, backend, limits)
            self._slots[key] = slot
        return slot

    def _cost_weights(self) -> CostWeights:
        cfg = self.config
        return CostWeights(
            self.h_a, float(cfg.posture_weight), float(cfg.regularisation), self.cost_scale
        )

    def _soft_weights(self, actuation: Actuation) -> np.ndarray:
        """``QpProblem.soft`` of the limit rows: the slack weights times the cost scale."""
        cfg, una = self.config, actuation.unactuated
        w_pos = np.where(una, cfg.passive_limit_weight, cfg.slack_weight)
        w_vel = np.where(una, cfg.passive_speed_weight, cfg.slack_weight)
        return np.r_[2.0 * self.cost_scale * np.r_[w_pos, w_vel], np.zeros(self.k)]

    def reconfigure(
        self, config: DynamicsQpConfig, torque_lower: np.ndarray, torque_upper: np.ndarray
    ) -> None:
        """The hand task's weights and the torque limits from the next tick on.

        Only ``task_weight`` may differ from the current configuration (the other settings
        shape the problems and backends allocated at start). The default cost scale
        follows the weights (1/max(H)), and every allocated problem's soft weights with it
        (a new array, which the backends compare). Solvers and warm starts stay.

        :raises ConfigError: another field changed; :raises MalformedInputError: limits of
            the wrong size. Nothing is changed then.
        """
        same = dataclasses.replace(
            config,
            task_weight=self.config.task_weight,
            orientation_weight=self.config.orientation_weight,
        )
        if same != self.config:
            raise ConfigError(
                'the dynamics QP can change only task_weight and orientation_weight at run time'
            )
        lower, upper = np.array(torque_lower, dtype=float), np.array(torque_upper, dtype=float)
        if lower.shape != (self.k,) or upper.shape != (self.k,):
            raise MalformedInputError(f'torque limits must have {self.k} entries')
        self.config = config
        self.h_a[:] = config.weights(self.rows)
        np.copyto(self.torque_lower, lower)  # in place: every slot's limits hold these
        np.copyto(self.torque_upper, upper)
        if self._auto_scale:
            self.cost_scale = float(1.0 / np.max(self.h_a))
            for slot in self._slots.values():
                slot.problem.soft = self._soft_weights(slot.actuation)
        self.weights = self._cost_weights()

    def build(
        self,
        state: RobotState,
        actuation: Actuation,
        x_dd_ref: np.ndarray,
        q_dd_null: np.ndarray,
        locked: np.ndarray | None = None,
        posture_weight: float | None = None,
    ) -> QpProblem:
        """Fill the QP of this tick in place and return it (``objective`` = cost_scale × cost).

        ``locked`` (int8, k): +1/−1 for an un-actuated joint held by its upper/lower hard
        stop (see :mod:`uosc_ros.dynamics_qp.stops`); None: every failed joint moves freely.

        :raises MalformedInputError: a non-finite number among the state, ẍ* and q̈₀ (the
            problem is then partly overwritten and must not be solved).
        """
        slot = self.slot(actuation)
        p = slot.problem
        finite, constant = build_problem(
            state_arrays(state),
            (x_dd_ref, q_dd_null),
            self.weights.as_tuple(posture_weight),
            slot.kernel_limits,
            (actuation.unactuated_idx, self._free if locked is None else locked),
            slot.kernel_out,
        )
        if not finite:
            raise MalformedInputError('non-finite state, task reference or posture reference')
        p.constant = constant
        return p

    # -- one tick ------------------------------------------------------------------------------

    def solve(
        self,
        state: RobotState,
        terms: OscTerms,
        x_dd_ref: np.ndarray,
        q_dd_null: np.ndarray,
        posture_weight: float | None = None,
    ) -> DynamicsQpSolution:
        """Solve this tick's QP and return Γ; never raises (fallback: the safe torque).

        :param posture_weight: w_p of this tick (a tracked fault plan raises it); None: the
            configured ``posture_weight``.
        """
        t0 = time.perf_counter()
        actuation = terms.actuation
        try:
            x_dd_ref = np.ascontiguousarray(x_dd_ref, dtype=float)
            q_dd_null = np.ascontiguousarray(q_dd_null, dtype=float)
        except (TypeError, ValueError):  # not numbers at all
            return self._fallback(state, terms, np.zeros(0), 'malformed_input', None, 0.0)
        if x_dd_ref.shape != (self.n,) or q_dd_null.shape != (self.k,):
            return self._fallback(state, terms, x_dd_ref, 'wrong_shape', None, 0.0)

        def build(locked: np.ndarray | None) -> QpProblem:
            return self.build(state, actuation, x_dd_ref, q_dd_null, locked, posture_weight)

        # A contact held on the previous tick is tried first: while the stop still pushes
        # (its torque strictly out of the limit) that is the solution, and the free
        # problem need not be solved (half the solves while a joint rests on its stop).
        held = self._held_contacts(state, actuation)
        try:
            problem = build(held)
        except MalformedInputError:
            return self._fallback(state, terms, x_dd_ref, 'non_finite_input', None, 0.0)
        except Exception as exc:  # anything else malformed: keep the controller alive
            reason = f'build_error:{type(exc).__name__}'
            return self._fallback(state, terms, x_dd_ref, reason, None, 0.0)
        build_time = time.perf_counter() - t0
        solved = self._solve_problem(problem, actuation, t0, build_time)
        if held is not None and (
            solved is None or not stops_push(held, state.A, state.h, solved.z)
        ):
            # The stop would pull (or that problem failed): the joint is free this tick.
            held = None
            problem = build(None)
            solved = self._solve_problem(problem, actuation, t0, build_time)
        if solved is None:
            self._held = None
            result = self._last_result
            detail = result.status if result is not None else 'not_found'
            return self._fallback(state, terms, x_dd_ref, detail, result, build_time)
        # A free-swinging joint on its hard stop that the solution drives further in: the
        # stop holds it (q̈_i = 0), so solve again with that contact and those already held.
        # Holding one joint can drive another into its stop: repeat, adding contacts only
        # (at most one solve per failed joint).
        for _ in range(actuation.unactuated_idx.size):
            locked = self._stop_contacts(state, actuation, solved.z)
            if locked is not None and held is not None:
                locked[held != 0] = 0  # held already (its q̈_i is 0 up to round-off)
                locked = locked + held if locked.any() else None
            if locked is None:
                break
            problem = build(locked)
            again = self._solve_problem(problem, actuation, t0, build_time)
            if again is None:
                break
            solved, held = again, locked
        self._held = held
        out = TorqueOutcome._make(
            finish(
                solved.z,
                (problem.l, problem.u, solved.active_in),
                (state.A, state.h),
                actuation.unactuated,
                (self.torque_lower, self.torque_upper),
                (terms.a_inv_jt, state.jdot_qdot, x_dd_ref),
            )
        )
        return DynamicsQpSolution(
            tau=out.tau,
            tau_raw=out.tau_raw,
            x_dd=x_dd_ref.copy(),
            status=solved.status,
            detail=solved.detail,
            cost=solved.objective / self.cost_scale,
            solve_time=solved.solve_time,
            build_time=build_time,
            iterations=solved.iterations,
            q_dd=solved.z,
            x_dd_predicted=out.x_dd_predicted,
            task_error=out.task_error,
            slack=out.slack,
            slack_norm=out.slack_norm,
            equality_residual=out.equality_residual,
            active_torque=out.active_torque,
            active_position=out.active_position,
            active_velocity=out.active_velocity,
            solver=solved.solver,
            stop_contact=held is not None,
        )

    def _solve_problem(
        self, problem: QpProblem, actuation: Actuation, t0: float, build_time: float
    ) -> _Solved | None:
        """The shortcut's or the backend's solution, or None when the backend failed."""
        # After the shortcut failed it is tried again only every SHORTCUT_RETRY ticks: while
        # limits are active it rarely holds and would add its cost to the solver's.
        attempt = self.equality_shortcut and self._skip_shortcut == 0
        self._skip_shortcut = max(self._skip_shortcut - 1, 0)
        if attempt and equality_qp_solve(
            problem.P, problem.q, problem.A_eq, problem.b_eq, problem.C, problem.l, problem.u,
            self._z_free,
        ):  # fmt: skip
            # No inequality active at the equality-constrained optimum: it is the optimum.
            elapsed = time.perf_counter() - t0 - build_time
            kkt = result_for(
                problem, self._z_free.copy(), True, 'solved:no_limit_active', elapsed, 0
            )
            return _Solved(kkt.x, kkt.status, 0, kkt.objective, elapsed, kkt.active_in, 'kkt')
        backend = self.slot(actuation).backend
        if attempt:
            self._skip_shortcut = SHORTCUT_RETRY - 1
        result = backend.solve(problem, check=False)  # the kernel checked the inputs
        self._last_result = result
        if not result.found:
            return None
        return _Solved(
            result.x, result.status, result.iterations, result.objective, result.solve_time,
            result.active_in, backend.name,
        )  # fmt: skip

    def _held_contacts(self, state: RobotState, actuation: Actuation) -> np.ndarray | None:
        """The last tick's stop contacts whose joints are still un-actuated and within
        STOP_TOL of that stop, or None."""
        if self._held is None:
            return None
        held = self._held.copy()
        if still_held(held, actuation.unactuated, state.q, self.hard_lower, self.hard_upper):
            return held
        return None

    def _stop_contacts(
        self, state: RobotState, actuation: Actuation, z: np.ndarray
    ) -> np.ndarray | None:
        """+1/−1 for each un-actuated joint within STOP_TOL of its upper/lower hard stop
        whose q̈ in solution ``z`` points further into it; None when there is none."""
        locked = np.zeros(self.k, dtype=np.int8)
        if driven_into_stops(
            locked, actuation.unactuated_idx, state.q, z, self.hard_lower, self.hard_upper
        ):
            return locked
        return None

    def _fallback(
        self,
        state: RobotState,
        terms: OscTerms,
        x_dd_ref: np.ndarray,
        reason: str,
        result: QpResult | None,
        build_time: float,
    ) -> DynamicsQpSolution:
        """The safe torque, with whatever can be predicted for it (zeros if nothing)."""
        k = self.k
        una = np.asarray(terms.actuation.unactuated, dtype=bool)
        try:
            tau = safe_torque(state, terms.actuation, self.torque_lower, self.torque_upper)
        except Exception:
            tau = np.zeros(k)
        if not np.all(np.isfinite(tau)):
            tau = np.zeros(k)
            reason += ';zero_torque'
        tau[una] = 0.0
        n = self.n
        predicted = np.zeros(n)
        q_dd = np.zeros(k)
        try:
            predicted = terms.a_inv_jt.T @ (tau - state.h) + state.jdot_qdot
            q_dd = np.linalg.solve(state.A, tau - state.h)
        except Exception:
            pass
        if not (np.all(np.isfinite(predicted)) and np.all(np.isfinite(q_dd))):
            predicted, q_dd = np.zeros(n), np.zeros(k)
        shaped = x_dd_ref.shape == (n,)
        error = predicted - x_dd_ref if shaped else np.zeros(n)
        if not np.all(np.isfinite(error)):
            error = np.zeros(n)
        with np.errstate(invalid='ignore'):
            at_limit = (tau <= self.torque_lower) | (tau >= self.torque_upper)
        x_dd = np.nan_to_num(x_dd_ref) if shaped else np.zeros(n)
        return DynamicsQpSolution(
            tau=tau,
            tau_raw=tau.copy(),
            x_dd=x_dd,
            status=SolveStatus.FALLBACK,
            detail=reason,
            cost=float('inf'),
            solve_time=0.0 if result is None else result.solve_time,
            build_time=build_time,
            iterations=0 if result is None else result.iterations,
            q_dd=q_dd,
            x_dd_predicted=predicted,
            task_error=error,
            slack=np.zeros(2 * k),
            active_torque=at_limit & ~una,
            active_position=np.zeros(k, dtype=bool),
            active_velocity=np.zeros(k, dtype=bool),
            solver=self.slot(terms.actuation).backend.name,
        )
