"""A limit-aware controller for an arm with un-actuated joints: one QP over q̈ per tick.

Beyond the paper (``mode: dynamics_qp``). Eq. 16 fixes the torque through Ĵ⁺ and leaves
the drift ẍ_u2 + J̇q̇ of eq. 25 in the task; the QP of eq. 28–31 trades it off over ẍ′.
This module instead chooses the joint acceleration directly, with the rigid-body
dynamics of eq. 1 and the under-actuation of eq. 2 as constraints, so that whatever the
arm can do in task space it is asked to do, inside its torque and joint limits.

The QP (over q̈, with the slacks s_p, s_v of its soft limit rows)
-----------------------------------------------------------------
::

    min  ‖H^{1/2}(J q̈ + J̇q̇ − ẍ*)‖² + w_p ‖q̈ − q̈₀‖² + w_r ‖q̈‖² + w_s (‖s_p‖² + ‖s_v‖²)
    s.t. (A q̈ + b + g)_i = 0                            i un-actuated   (eq. 1, 2)
         τ_lb − (b + g) ≤ (A q̈)_i ≤ τ_ub − (b + g)      i actuated
         q̈_lb,p ≤ q̈ − s_p ≤ q̈_ub,p,   q̈_lb,v ≤ q̈ − s_v ≤ q̈_ub,v

with H = diag(``h_a``), q̈₀ = ``q_dd_null`` (the package's null-space reference
k_pj(q_posture − q) − k_vj q̇), w_p = ``posture_weight``, w_r = ``regularisation``,
w_s = ``slack_weight``. The torque is Γ = A q̈ + b + g (eq. 1), so the un-actuated rows
are zero by construction; after the solve the residual they have (solver accuracy,
≲1e-9 N·m) is reported as ``equality_residual`` and those entries are set to exactly 0.

Joint limits as acceleration bounds over the horizon h = ``limit_horizon`` (the joint
bounds of TSID, each softened by its own slack):

- position: q + h q̇ + ½h² q̈ ∈ [q_lower + m, q_upper − m] (m = ``position_margin``)
  ⇔ q̈ ∈ [2(q_lower + m − q − h q̇)/h², 2(q_upper − m − q − h q̇)/h²], tightened by a
  braking (viability) bound: the velocity towards a limit at distance d may not exceed
  √(2 a d), a = ``braking_acceleration``, reached within ``VIABILITY_STEP``:
  q̈ ≤ (√(2 a d_up) − q̇)/Δ and q̈ ≥ (−√(2 a d_lo) − q̇)/Δ. Re-solved every tick, the
  horizon bound alone behaves like an under-damped spring and lets a fast joint overshoot
  into its stop; the braking bound makes it arrive with the speed it can still shed;
- velocity: |q̇ + h_v q̈| ≤ q̇_max ⇔ q̈ ∈ [(−q̇_max − q̇)/h_v, (q̇_max − q̇)/h_v], over its own
  horizon h_v = ``velocity_horizon`` (shorter: re-solved every tick the velocity approaches
  q̇_max with time constant h_v and cannot pass it; with h_v = h = 0.05 s a joint was slowed
  long before its limit, and reg-wide of the compare experiment lost 0.04 cm RMS to it).

A free-swinging joint's velocity rows are a speed cap instead of its URDF limit: the
hand motion J_i q̇_i it causes must stay compensable by the actuated joints within their
velocity limits, so with the least-squares compensation q̇_a = −J_a⁺ J_i q̇_i (J_a⁺ =
J_aᵀ(J_a J_aᵀ)⁻¹) the cap is |q̇_i| ≤ β·min_j q̇_max,j/|(J_a⁺ J_i)_j| (β =
``passive_speed_fraction``, at most its own q̇_max), with slack weight
``passive_speed_weight``. The QP brakes the swing through the coupling before it outruns
the joints that hold the hand (reg-wide of the compare experiment: 0.04 → 0.02 cm RMS).

The position rows of un-actuated joints carry the low slack weight ``passive_limit_weight``
instead of w_s: a free-swinging joint can be kept off its stop only through the others,
and a high-weight slack on it would sacrifice the task for a limit that the hardware stop
enforces anyway (TSID leaves such joints out of its bounds altogether). Their position
rows use the hard limits, without the margin m: a passive joint resting on its stop is
where the hardware holds it, not in violation (with the margin, fail-ShR of the compare
experiment, RShLat resting on its stop at 0, spent slack on every tick and its RMS error
was 0.45 cm instead of 0.13). The slack still reports how far the passive joint is
pushed past what its limits allow.

The slacks are free in sign (a two-sided row q̈ − s ∈ [lo, hi] with cost w_s s² is the
same as a non-negative slack on each side: the optimal |s| is the violation), so the
problem is feasible in every state: τ = 0 satisfies the torque rows and the equality
with q̈ = −A⁻¹(b + g), and the slacks absorb any limit row, even a passive joint already
moving into its stop, whose q̈ the equality ties to the others. A solution with some
|s_i| > ``SLACK_TOL`` is one where that limit could not be respected over the horizon
(then the ``active_position``/``active_velocity`` flag of the joint is set).

A free-swinging joint resting on its hard stop (within ``STOP_TOL``) that the solution
drives further in is not free: the stop holds it. The tick is then solved again with that
joint's equality replaced by q̈_i = 0 and its torque row bounded so the stop only pushes
out of the limit (status ``…:stop_contact``); the command on it stays exactly 0 N·m.
Holding one joint can drive another into its stop, so contacts are added until none is
(at most one more solve per failed joint). A contact held on the previous tick is tried
first, and let go when its stop would have to pull (then the joint is free again). This
resolves the complementarity of the unilateral stops for the cases that occur here (one or
two failed joints); it is not a general LCP solver.

Convention of the task acceleration (compare ``uosc_ros.osc``): the QP targets the full
task acceleration, J q̈ + J̇q̇ = ẍ*, so J̇q̇ and the drift ẍ_u2 are compensated. Eq. 16
(all joints actuated) gives ẍ = ẍ* + J̇q̇ instead; with a failed joint ẍ = ẍ* + ẍ_u2 + J̇q̇.
``x_dd_predicted`` = J A⁻¹(Γ − b − g) + J̇q̇ for the returned Γ: what Pinocchio's ABA
gives for Γ, to round-off, whatever the QP's active set; the real arm follows it until a
hard stop (an emulator joint limit) acts.

Size and solver
---------------
The solver sees k variables (q̈), 3k two-sided rows (position and velocity, both soft, and
torque; torque rows of un-actuated joints are unbounded, the equality holds them) and u
equality rows. A soft row ``QpProblem.soft`` is the slack of the QP above without its
variable: the penalty ½·soft·dist(q̈_i, [lo, hi])², soft = 2·cost_scale·w_s, has the same
minimiser, and the slack is the row's signed violation at the solution. DAQP takes soft
rows natively; for proxsuite and the qpsolvers solvers the backend layer adds the 2k slack
variables back (:class:`~uosc_ros.qp_backend.SoftRowsExpansion`), so they solve the 3k-variable
problem as written. One :class:`~uosc_ros.qp_backend.QpProblem` and one backend
(``config.dynamics_qp_solver``: DAQP by default, or proxsuite, both preallocated and warm
started, or any qpsolvers solver) are kept per actuation pattern, built on first use (the
full actuation at construction): a fault changes u once, then every tick updates the
matrices of the same problem in place (two numba kernels fill the matrices and turn the
solution into Γ and its prediction). The objective handed to the solver is the cost
times ``cost_scale`` (default 1/max(h_a)); ``cost`` is reported unscaled.

DAQP, a dual active-set method, solves these problems exactly on the active rows in a few
iterations from the previous working set: on the logged problems of the compare runs the
whole backend call takes p50 7–13 µs, p99 13–26 µs, against 60–350 µs p50 for proxsuite on
the expanded problem (benchmarks/bench_dynamics_qp.py). proxsuite runs with
``PROXSUITE_OPTIONS`` and a primal proximal parameter rho tied to the smallest weight (see
below); both keep it within a few iterations where its defaults stall.

Fallback (``found=False``)
--------------------------
Non-finite input (state, ẍ*, q̈₀) or a solver failure (iteration cap): the package's safe
torque (gravity compensation and joint damping on the actuated joints, clipped; zero if
even that is not finite). Nothing returned is ever NaN.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numba
import numpy as np

from uosc_ros import _kernels  # (also sets the numba cache directory before numba)
from uosc_ros.config import ControllerConfig
from uosc_ros.errors import ConfigError, MalformedInputError
from uosc_ros.model import RobotModel, RobotState
from uosc_ros.osc import Actuation, OscTerms, predict_task_acceleration
from uosc_ros.qp_backend import (
    QpProblem,
    QpResult,
    QpSolverBackend,
    make_backend,
    result_for,
)

N_TASK = 3  # the paper's 3-D position task
POSITION_MARGIN = 0.02  # [rad] distance kept from each position limit
VIABILITY_STEP = 0.002  # [s] time within which the braking bound restores the velocity
STOP_TOL = 2e-3  # [rad] a passive joint this close to a limit may be resting on its stop
SHORTCUT_RETRY = 10  # [ticks] between attempts of the equality shortcut after one failed
STOP_FORCE_TOL = 1e-9  # [N·m] a held stop whose torque is not beyond this lets go
SLACK_TOL = 1e-9  # [rad/s²] |slack| above which a limit row counts as violated
# proxsuite settings for this problem (benchmarks/bench_dynamics_qp.py): warm started from
# the previous iterate but with the default proximal parameters (the adapted ones stall the
# next solve). The Hessian has eigenvalues from 2·slack_weight down to
# 2·(posture_weight + regularisation); ProxQP's primal proximal parameter rho must stay
# well below the smallest or it needs hundreds of iterations (default 1e-6: ~800 at
# weights 1e-6), so rho = 0.1·(posture_weight + regularisation) within [1e-12, 1e-8].
PROXSUITE_OPTIONS: dict[str, object] = {'reset_proximal': True, 'max_iter': 50}
RHO_RANGE = (1e-12, 1e-8)
# DAQP factorises P; its smallest eigenvalue is 2·cost_scale·(posture_weight +
# regularisation) next to 2·cost_scale·slack_weight, and below this sum the Cholesky
# factorisation fails (measured: 2e-8 solves, 2e-10 does not).
DAQP_MIN_WEIGHT = 1e-9


@dataclass
class DynamicsQpSolution:
    """One tick of the dynamics QP; every array finite."""

    tau: np.ndarray  # Γ = A q̈ + b + g [N·m] (k,), within limits, exactly 0 on failed joints
    q_dd: np.ndarray  # q̈ of the QP [rad/s²] (k,) (A⁻¹(Γ − b − g) in a fallback)
    x_dd_predicted: np.ndarray  # J A⁻¹(Γ − b − g) + J̇q̇ for the returned Γ [m/s²] (3,)
    task_error: np.ndarray  # x_dd_predicted − ẍ* [m/s²] (3,)
    slack: np.ndarray  # (s_p, s_v) [rad/s²] (2k,)
    slack_norm: float  # ‖slack‖
    found: bool
    status: str
    cost: float  # the cost of the module docstring, unscaled (inf in a fallback)
    equality_residual: float  # max |(A q̈ + b + g)_i| over un-actuated i before zeroing [N·m]
    solve_time: float  # [s]
    build_time: float  # [s]
    iterations: int
    active_torque: np.ndarray  # bool (k,): Γ_i at a torque limit
    active_position: np.ndarray  # bool (k,): position row at its bound or violated
    active_velocity: np.ndarray  # bool (k,): velocity row at its bound or violated
    fallback: bool
    solver: str


@dataclass
class _Slot:
    """The preallocated problem and backend of one actuation pattern."""

    actuation: Actuation
    problem: QpProblem
    backend: QpSolverBackend
    q_lower: np.ndarray  # [rad] position bounds of the limit rows: margin kept on actuated
    q_upper: np.ndarray  # joints, none on un-actuated ones (their hard stop is their limit)


class DynamicsQp:
    """The dynamics QP of the module docstring for one arm.

    :param config: ``h_a`` (H), ``limit_horizon``, ``velocity_horizon``, ``slack_weight``,
        ``regularisation``,
        ``posture_weight``, ``dynamics_qp_solver``.
    :param model: the controller's model (joint position and velocity limits, k).
    :param torque_lower: Γ_lb [N·m] (k,), as resolved by ``ControllerCore``.
    :param torque_upper: Γ_ub [N·m] (k,).
    :param position_margin: [rad] kept from each position limit.
    :param cost_scale: factor on the whole objective given to the solver (the minimiser is
        the same); default 1/max(h_a), so that the largest task weight is 1. ProxQP's
        tolerances are absolute, and with the objective as stated (slack weight 1e6) it
        stalls on states with large slack (seen with the arm far into a stop).
    :param equality_shortcut: first solve the equality-constrained problem (its KKT
        system); when no limit row is violated there it is the exact optimum of the convex
        QP and the solver is not called (status ``solved:no_limit_active``, solver
        ``kkt``). False always calls the solver.
    :param solver_options: passed to the backend (e.g. ``eps_abs``, ``max_iter``).
    """

    def __init__(
        self,
        config: ControllerConfig,
        model: RobotModel,
        torque_lower: np.ndarray,
        torque_upper: np.ndarray,
        position_margin: float = POSITION_MARGIN,
        cost_scale: float | None = None,
        equality_shortcut: bool = True,
        **solver_options: object,
    ) -> None:
        k = model.nv
        self.k = k
        self.h_a = np.array(config.h_a, dtype=float)
        if self.h_a.shape != (N_TASK,) or model.task_dim != N_TASK:
            raise ConfigError('the dynamics QP is for the 3-D position task')
        self.horizon = float(config.limit_horizon)
        self.velocity_horizon = float(config.velocity_horizon)
        if not (self.horizon > 0.0 and self.velocity_horizon > 0.0):
            raise ConfigError('limit_horizon and velocity_horizon must be positive')
        self.braking_acceleration = float(config.braking_acceleration)
        if not self.braking_acceleration > 0.0:
            raise ConfigError('braking_acceleration must be positive')
        self.slack_weight = float(config.slack_weight)
        self.passive_limit_weight = float(config.passive_limit_weight)
        self.passive_speed_weight = float(config.passive_speed_weight)
        self.passive_speed_fraction = float(config.passive_speed_fraction)
        if not 0.0 <= self.passive_speed_fraction <= 1.0:
            raise ConfigError('passive_speed_fraction must be within [0, 1]')
        self.regularisation = float(config.regularisation)
        self.posture_weight = float(config.posture_weight)
        self.cost_scale = float(cost_scale or 1.0 / np.max(self.h_a))
        if (
            min(self.slack_weight, self.passive_limit_weight, self.passive_speed_weight) <= 0.0
            or min(self.regularisation, self.posture_weight) < 0.0
        ):
            raise ConfigError('slack weights must be > 0, the other weights >= 0')
        self.solver_name = config.dynamics_qp_solver
        weakest = self.posture_weight + self.regularisation
        if self.solver_name == 'daqp' and weakest < DAQP_MIN_WEIGHT:
            raise ConfigError(
                'dynamics_qp_solver daqp factorises the Hessian, which needs posture_weight + '
                f'regularisation >= {DAQP_MIN_WEIGHT:g}; use proxsuite for smaller weights'
            )
        self.solver_options = dict(solver_options)
        if self.solver_name == 'proxsuite':
            for key, value in PROXSUITE_OPTIONS.items():
                self.solver_options.setdefault(key, value)
            rho = 0.1 * (self.posture_weight + self.regularisation)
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
        self._slots: dict[bytes, _Slot] = {}
        self.equality_shortcut = equality_shortcut
        self._free = np.zeros(k, dtype=np.int8)  # no un-actuated joint held by a stop
        self._last_result: QpResult | None = None
        self._held: np.ndarray | None = None  # the stop contacts of the last tick
        self._skip_shortcut = 0  # ticks before the equality shortcut is tried again
        self._z_free = np.zeros(k)
        self.slot(Actuation.full(k))
        self._warm_up()

    def _warm_up(self) -> None:
        """Allocate the problem and backend of every single-joint failure, and run each
        compiled kernel and the solver path once on dummy data, so that neither the first
        fault nor the first stop contact or active limit stalls the 1 kHz loop on a
        solver set-up or a kernel load (ms each). The backends are reset afterwards."""
        k = self.k
        eye = np.eye(k)
        slots = [self.slot(Actuation.from_mask(eye[i], k)) for i in range(k)]
        slots.append(self.slot(Actuation.full(k)))
        locked = np.zeros(k, dtype=np.int8)
        locked[0] = 1
        z = np.zeros(k)
        for slot in slots:
            p = slot.problem
            una = slot.actuation.unactuated_idx
            _build_kernel(
                np.zeros(k), np.zeros(k), eye, np.zeros(k), np.zeros((N_TASK, k)),
                np.zeros(N_TASK), np.zeros(N_TASK), np.zeros(k), self.h_a, self.posture_weight,
                self.regularisation, self.horizon, self.velocity_horizon,
                self.passive_speed_fraction, self.braking_acceleration, self.cost_scale,
                slot.q_lower, slot.q_upper, self.v_max, self.torque_lower, self.torque_upper,
                una, locked if una.size else self._free, p.P, p.q, p.C, p.l, p.u, p.A_eq,
                p.b_eq,
            )  # fmt: skip
            p.q[:] = 1.0  # q̈ = −P⁻¹q violates no row: shortcut; the solver is run below
            _kernels_shortcut(p, z)
            slot.backend.solve(p, check=False)
            slot.backend.reset()
        self._skip_shortcut = 0
        self._held = None
        _still_held(locked.copy(), np.ones(k, dtype=np.bool_), z, self.hard_lower, self.hard_upper)
        _stops_push(locked, eye, np.zeros(k), z)
        _driven_into_stops(locked.copy(), slots[0].actuation.unactuated_idx, z, z, z, z)
        _finish_kernel(
            z, slots[0].problem.l, slots[0].problem.u, eye, np.zeros(k), np.zeros(k, np.bool_),
            self.torque_lower, self.torque_upper, np.zeros((k, N_TASK)), np.zeros(N_TASK),
            np.zeros(N_TASK), np.zeros(3 * k, np.bool_),
        )  # fmt: skip

    # -- problem data ------------------------------------------------------------------------

    def slot(self, actuation: Actuation) -> _Slot:
        """The problem and backend of ``actuation`` (allocated on first use)."""
        key = actuation.unactuated.tobytes()
        slot = self._slots.get(key)
        if slot is None:
            k = self.k
            u = int(actuation.unactuated_idx.size)
            problem = QpProblem.allocate(k, u, 3 * k)
            eye = np.eye(k)
            # Constant: the limit rows q̈ (position, velocity), soft with the slack weights
            # (½·soft·s² in the scaled objective is cost_scale·w_s·s²); torque rows hard.
            una = actuation.unactuated
            w_pos = np.where(una, self.passive_limit_weight, self.slack_weight)
            w_vel = np.where(una, self.passive_speed_weight, self.slack_weight)
            problem.soft = np.r_[2.0 * self.cost_scale * np.r_[w_pos, w_vel], np.zeros(k)]
            problem.C[:k] = eye
            problem.C[k : 2 * k] = eye
            backend = make_backend(
                self.solver_name, k, u, 3 * k, soft_rows=np.arange(2 * k), **self.solver_options
            )
            q_lower = np.where(una, self.hard_lower, self.q_lower)
            q_upper = np.where(una, self.hard_upper, self.q_upper)
            slot = _Slot(actuation, problem, backend, q_lower, q_upper)
            self._slots[key] = slot
        return slot

    def build(
        self,
        state: RobotState,
        actuation: Actuation,
        x_dd_ref: np.ndarray,
        q_dd_null: np.ndarray,
        locked: np.ndarray | None = None,
    ) -> QpProblem:
        """Fill the QP of this tick in place and return it (``objective`` = cost_scale × cost).

        ``locked`` (int8, k): +1/−1 for an un-actuated joint held by its upper/lower hard
        stop (see :meth:`solve`); None: every un-actuated joint moves freely.

        :raises MalformedInputError: a non-finite number among the state, ẍ* and q̈₀ (the
            problem is then partly overwritten and must not be solved).
        """
        slot = self.slot(actuation)
        p = slot.problem
        finite, constant = _build_kernel(
            state.q,
            state.v,
            state.A,
            state.h,
            state.J,
            state.jdot_qdot,
            x_dd_ref,
            q_dd_null,
            self.h_a,
            self.posture_weight,
            self.regularisation,
            self.horizon,
            self.velocity_horizon,
            self.passive_speed_fraction,
            self.braking_acceleration,
            self.cost_scale,
            slot.q_lower,
            slot.q_upper,
            self.v_max,
            self.torque_lower,
            self.torque_upper,
            actuation.unactuated_idx,
            self._free if locked is None else locked,
            p.P,
            p.q,
            p.C,
            p.l,
            p.u,
            p.A_eq,
            p.b_eq,
        )
        if not finite:
            raise MalformedInputError('non-finite state, task reference or posture reference')
        p.constant = constant
        return p

    # -- one tick ------------------------------------------------------------------------------

    def solve(
        self, state: RobotState, terms: OscTerms, x_dd_ref: np.ndarray, q_dd_null: np.ndarray
    ) -> DynamicsQpSolution:
        """Solve this tick's QP and return Γ; never raises (see the module's fallback)."""
        t0 = time.perf_counter()
        actuation = terms.actuation
        x_dd_ref = np.ascontiguousarray(x_dd_ref, dtype=float)
        q_dd_null = np.ascontiguousarray(q_dd_null, dtype=float)
        if x_dd_ref.shape != (N_TASK,) or q_dd_null.shape != (self.k,):
            return self._fallback(state, terms, x_dd_ref, 'wrong_shape', t0, None, 0.0)
        # A contact held on the previous tick is tried first: while the stop still pushes
        # (its torque strictly out of the limit) that is the solution, and the free
        # problem need not be solved (half the solves while a joint rests on its stop).
        held = self._held_contacts(state, actuation)
        try:
            problem = self.build(state, actuation, x_dd_ref, q_dd_null, held)
        except MalformedInputError:
            return self._fallback(state, terms, x_dd_ref, 'non_finite_input', t0, None, 0.0)
        except Exception as exc:  # anything else malformed: keep the controller alive
            reason = f'build_error:{type(exc).__name__}'
            return self._fallback(state, terms, x_dd_ref, reason, t0, None, 0.0)
        build_time = time.perf_counter() - t0
        solved = self._solve_problem(problem, actuation, t0, build_time)
        if held is not None and (solved is None or not self._stop_pushes(state, held, solved[0])):
            # The stop would pull (or that problem failed): the joint is free this tick.
            held = None
            problem = self.build(state, actuation, x_dd_ref, q_dd_null)
            solved = self._solve_problem(problem, actuation, t0, build_time)
        if solved is None:
            self._held = None
            result = self._last_result
            status = result.status if result is not None else 'not_found'
            return self._fallback(state, terms, x_dd_ref, status, t0, result, build_time)
        # A free-swinging joint on its hard stop that the solution drives further in: the stop
        # holds it (q̈_i = 0), so solve again with that contact and those already held. Holding
        # one joint can drive another into its stop: repeat, adding contacts only (at most
        # one solve per failed joint).
        for _ in range(actuation.unactuated_idx.size):
            locked = self._stop_contacts(state, actuation, solved[0])
            if locked is not None and held is not None:
                locked[held != 0] = 0  # held already (its q̈_i is 0 up to round-off)
                locked = locked + held if locked.any() else None
            if locked is None:
                break
            problem = self.build(state, actuation, x_dd_ref, q_dd_null, locked)
            again = self._solve_problem(problem, actuation, t0, build_time)
            if again is None:
                break
            solved, held = again, locked
        self._held = held
        if held is not None:
            solved = (solved[0], solved[1] + ':stop_contact', *solved[2:])
        z, status, iterations, objective, solve_time, active_in, solver_name = solved
        (
            tau,
            predicted,
            error,
            residual,
            slack_norm,
            active_torque,
            active_position,
            active_velocity,
            slack,
        ) = _finish_kernel(
            z,
            problem.l,
            problem.u,
            state.A,
            state.h,
            actuation.unactuated,
            self.torque_lower,
            self.torque_upper,
            terms.a_inv_jt,
            state.jdot_qdot,
            x_dd_ref,
            active_in,
        )
        return DynamicsQpSolution(
            tau=tau,
            q_dd=z,
            x_dd_predicted=predicted,
            task_error=error,
            slack=slack,
            slack_norm=slack_norm,
            found=True,
            status=status,
            cost=objective / self.cost_scale,
            equality_residual=residual,
            solve_time=solve_time,
            build_time=build_time,
            iterations=iterations,
            active_torque=active_torque,
            active_position=active_position,
            active_velocity=active_velocity,
            fallback=False,
            solver=solver_name,
        )

    def _solve_problem(
        self, problem: QpProblem, actuation: Actuation, t0: float, build_time: float
    ) -> tuple[np.ndarray, str, int, float, float, np.ndarray, str] | None:
        """(z, status, iterations, objective, solve time, active rows, solver) or None."""
        # After the shortcut failed, it is tried again only every SHORTCUT_RETRY ticks: while
        # limits are active it rarely holds and would add its cost to the solver's.
        attempt = self.equality_shortcut and self._skip_shortcut == 0
        self._skip_shortcut = max(self._skip_shortcut - 1, 0)
        if attempt and _kernels_shortcut(problem, self._z_free):
            # No inequality active at the equality-constrained optimum: it is the optimum.
            elapsed = time.perf_counter() - t0 - build_time
            kkt = result_for(
                problem, self._z_free.copy(), True, 'solved:no_limit_active', elapsed, 0
            )
            return (kkt.x, kkt.status, 0, kkt.objective, elapsed, kkt.active_in, 'kkt')
        backend = self.slot(actuation).backend
        if attempt:
            self._skip_shortcut = SHORTCUT_RETRY - 1
        result = backend.solve(problem, check=False)  # the kernel checked the inputs
        self._last_result = result
        if not result.found:
            return None
        return (
            result.x,
            result.status,
            result.iterations,
            result.objective,
            result.solve_time,
            result.active_in,
            backend.name,
        )

    def _held_contacts(self, state: RobotState, actuation: Actuation) -> np.ndarray | None:
        """The last tick's stop contacts whose joints are still un-actuated and within
        STOP_TOL of that stop, or None."""
        if self._held is None:
            return None
        held = self._held.copy()
        if _still_held(held, actuation.unactuated, state.q, self.hard_lower, self.hard_upper):
            return held
        return None

    def _stop_pushes(self, state: RobotState, held: np.ndarray, z: np.ndarray) -> bool:
        """Whether in solution ``z`` every held stop pushes out of its limit: the torque
        (A q̈ + b + g)_i it must supply is below −STOP_FORCE_TOL (upper stop) or above
        +STOP_FORCE_TOL (lower stop). At zero the joint would rather leave the stop."""
        return bool(_stops_push(held, state.A, state.h, z))

    def _stop_contacts(
        self, state: RobotState, actuation: Actuation, z: np.ndarray
    ) -> np.ndarray | None:
        """+1/−1 for each un-actuated joint within STOP_TOL of its upper/lower hard stop
        whose q̈ in solution ``z`` points further into it; None when there is none."""
        locked = np.zeros(self.k, dtype=np.int8)
        if _driven_into_stops(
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
        t0: float,
        result: QpResult | None,
        build_time: float,
    ) -> DynamicsQpSolution:
        """The safe torque, with whatever can be predicted for it (zeros if nothing)."""
        from uosc_ros.controller import safe_torque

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
        predicted = np.zeros(N_TASK)
        q_dd = np.zeros(k)
        try:
            predicted = predict_task_acceleration(state, terms, tau)
            q_dd = np.linalg.solve(state.A, tau - state.h)
        except Exception:
            pass
        if not (np.all(np.isfinite(predicted)) and np.all(np.isfinite(q_dd))):
            predicted, q_dd = np.zeros(N_TASK), np.zeros(k)
        error = predicted - x_dd_ref if x_dd_ref.shape == (N_TASK,) else np.zeros(N_TASK)
        if not np.all(np.isfinite(error)):
            error = np.zeros(N_TASK)
        with np.errstate(invalid='ignore'):
            at_limit = (tau <= self.torque_lower) | (tau >= self.torque_upper)
        return DynamicsQpSolution(
            tau=tau,
            q_dd=q_dd,
            x_dd_predicted=predicted,
            task_error=error,
            slack=np.zeros(2 * k),
            slack_norm=0.0,
            found=False,
            status=reason,
            cost=float('inf'),
            equality_residual=0.0,
            solve_time=0.0 if result is None else result.solve_time,
            build_time=build_time if build_time else time.perf_counter() - t0,
            iterations=0 if result is None else result.iterations,
            active_torque=at_limit & ~una,
            active_position=np.zeros(k, dtype=bool),
            active_velocity=np.zeros(k, dtype=bool),
            fallback=True,
            solver=self.slot(terms.actuation).backend.name,
        )


@numba.njit(cache=True)
def _driven_into_stops(
    locked: np.ndarray,
    unactuated: np.ndarray,
    q: np.ndarray,
    q_dd: np.ndarray,
    hard_lower: np.ndarray,
    hard_upper: np.ndarray,
) -> bool:
    """Set ``locked`` to +1/−1 for each un-actuated joint (indices) within STOP_TOL of its
    upper/lower hard stop that ``q_dd`` drives further in; whether there is any."""
    found = False
    for e in range(unactuated.shape[0]):
        i = unactuated[e]
        if q[i] >= hard_upper[i] - STOP_TOL and q_dd[i] > 0.0:
            locked[i] = 1
            found = True
        elif q[i] <= hard_lower[i] + STOP_TOL and q_dd[i] < 0.0:
            locked[i] = -1
            found = True
    return found


@numba.njit(cache=True)
def _still_held(
    held: np.ndarray,
    unactuated: np.ndarray,
    q: np.ndarray,
    hard_lower: np.ndarray,
    hard_upper: np.ndarray,
) -> bool:
    """Clear the entries of ``held`` (+1 upper / −1 lower stop) whose joint is actuated again
    or has left that stop by more than STOP_TOL; whether any is left."""
    left = False
    for i in range(held.shape[0]):
        if held[i] > 0:
            on_stop = q[i] >= hard_upper[i] - STOP_TOL
        elif held[i] < 0:
            on_stop = q[i] <= hard_lower[i] + STOP_TOL
        else:
            continue
        if unactuated[i] and on_stop:
            left = True
        else:
            held[i] = 0
    return left


@numba.njit(cache=True)
def _stops_push(held: np.ndarray, A: np.ndarray, h: np.ndarray, q_dd: np.ndarray) -> bool:
    """Every held stop's torque (A q̈ + b + g)_i strictly out of its limit (see
    ``DynamicsQp._stop_pushes``)."""
    for i in range(held.shape[0]):
        if held[i] == 0:
            continue
        force = h[i]
        for j in range(q_dd.shape[0]):
            force += A[i, j] * q_dd[j]
        if force * held[i] > -STOP_FORCE_TOL:
            return False
    return True


def _kernels_shortcut(problem: QpProblem, z: np.ndarray) -> bool:
    return bool(
        _kernels.equality_qp_solve(
            problem.P, problem.q, problem.A_eq, problem.b_eq, problem.C, problem.l, problem.u, z
        )
    )


@numba.njit(cache=True)
def _build_kernel(
    q: np.ndarray,
    v: np.ndarray,
    A: np.ndarray,
    h: np.ndarray,
    J: np.ndarray,
    jdot_qdot: np.ndarray,
    x_dd_ref: np.ndarray,
    q_dd_null: np.ndarray,
    h_a: np.ndarray,
    w_p: float,
    w_r: float,
    horizon: float,
    velocity_horizon: float,
    passive_fraction: float,
    braking: float,
    scale: float,
    q_lower: np.ndarray,
    q_upper: np.ndarray,
    v_max: np.ndarray,
    tau_lower: np.ndarray,
    tau_upper: np.ndarray,
    unactuated: np.ndarray,
    locked: np.ndarray,
    P: np.ndarray,
    qvec: np.ndarray,
    C: np.ndarray,
    lo: np.ndarray,
    up: np.ndarray,
    A_eq: np.ndarray,
    b_eq: np.ndarray,
) -> tuple[bool, float]:
    """Write the tick's blocks of the QP of the module docstring in place.

    Objective ½zᵀPz + qᵀz + constant = scale × the cost: P_qq = 2s(JᵀHJ + (w_p + w_r) I),
    q_q = 2s(JᵀH c − w_p q̈₀), constant = s(cᵀHc + w_p‖q̈₀‖²), c = J̇q̇ − ẍ*, s = scale. The
    slack block of P and the ±I blocks of C are constant and not touched. Returns (all
    inputs finite, constant); on non-finite input nothing is guaranteed about the outputs.
    """
    k = q.shape[0]
    n = J.shape[0]
    for arr in (q, v, h, q_dd_null):
        for x in arr:
            if not np.isfinite(x):
                return False, np.inf
    for arr in (jdot_qdot, x_dd_ref):
        for x in arr:
            if not np.isfinite(x):
                return False, np.inf
    for i in range(k):
        for j in range(k):
            if not np.isfinite(A[i, j]):
                return False, np.inf
    for i in range(n):
        for j in range(k):
            if not np.isfinite(J[i, j]):
                return False, np.inf
    # Task and posture costs.
    constant = 0.0
    c = np.empty(n)
    for r in range(n):
        c[r] = jdot_qdot[r] - x_dd_ref[r]
        constant += h_a[r] * c[r] * c[r]
    two_s = 2.0 * scale
    for i in range(k):
        acc = 0.0
        for r in range(n):
            acc += J[r, i] * h_a[r] * c[r]
        qvec[i] = two_s * (acc - w_p * q_dd_null[i])
        constant += w_p * q_dd_null[i] * q_dd_null[i]
        for j in range(i, k):
            acc = 0.0
            for r in range(n):
                acc += J[r, i] * h_a[r] * J[r, j]
            P[i, j] = two_s * acc
            P[j, i] = two_s * acc
        P[i, i] += two_s * (w_p + w_r)
    # Joint-limit rows (position, velocity) and torque rows.
    to_acc = 2.0 / (horizon * horizon)
    for i in range(k):
        reach = q[i] + horizon * v[i]
        lo[i] = to_acc * (q_lower[i] - reach)
        up[i] = to_acc * (q_upper[i] - reach)
        # Braking (viability) bound: |q̇| towards a limit ≤ √(2 a d).
        v_up = np.sqrt(2.0 * braking * max(q_upper[i] - q[i], 0.0))
        v_lo = np.sqrt(2.0 * braking * max(q[i] - q_lower[i], 0.0))
        up[i] = min(up[i], (v_up - v[i]) / VIABILITY_STEP)
        lo[i] = max(lo[i], (-v_lo - v[i]) / VIABILITY_STEP)
        if lo[i] > up[i]:  # beyond a limit: only the nearer bound is meaningful
            if q[i] > q_upper[i]:
                lo[i] = up[i] - 1.0
            else:
                up[i] = lo[i] + 1.0
        lo[k + i] = -(v_max[i] + v[i]) / velocity_horizon
        up[k + i] = (v_max[i] - v[i]) / velocity_horizon
        lo[2 * k + i] = tau_lower[i] - h[i]
        up[2 * k + i] = tau_upper[i] - h[i]
        for j in range(k):
            C[2 * k + i, j] = A[i, j]
    # Un-actuated joints: (A q̈ + b + g)_i = 0 as equalities; their torque rows unbounded.
    # One resting on its hard stop (locked = +1 upper, −1 lower) is held by the stop instead:
    # q̈_i = 0, with the stop's torque (A q̈ + b + g)_i only pushing out of the limit.
    actuated = np.ones(k, dtype=np.bool_)
    for e in range(unactuated.shape[0]):
        actuated[unactuated[e]] = False
    for e in range(unactuated.shape[0]):
        i = unactuated[e]
        if passive_fraction > 0.0:
            # Speed cap: the hand motion J_i q̇_i of the passive joint must stay compensable
            # by the actuated joints within their velocity limits: with the least-squares
            # compensation q̇_a = −J_aᵀ(J_a J_aᵀ)⁻¹ J_i q̇_i, |q̇_i| ≤ β·min_j q̇_max,j/|c_j|.
            G = np.zeros((n, n))
            for r in range(n):
                for c2 in range(n):
                    acc = 0.0
                    for j in range(k):
                        if actuated[j]:
                            acc += J[r, j] * J[c2, j]
                    G[r, c2] = acc
                G[r, r] += 1e-9
            y = np.zeros(n)
            cap = v_max[i]
            solved = _kernels.spd_solve_small(G, J[:, i].copy(), y)
            for j in range(k):
                if solved and actuated[j]:
                    cj = 0.0
                    for r in range(n):
                        cj += J[r, j] * y[r]
                    if abs(cj) > 1e-12:
                        cap = min(cap, passive_fraction * v_max[j] / abs(cj))
            lo[k + i] = -(cap + v[i]) / velocity_horizon
            up[k + i] = (cap - v[i]) / velocity_horizon
        lo[2 * k + i] = -np.inf
        up[2 * k + i] = np.inf
        if locked[i] == 0:
            for j in range(k):
                A_eq[e, j] = A[i, j]
            b_eq[e] = -h[i]
        else:
            for j in range(k):
                A_eq[e, j] = 0.0
            A_eq[e, i] = 1.0
            b_eq[e] = 0.0
            if locked[i] > 0:
                up[2 * k + i] = -h[i]
            else:
                lo[2 * k + i] = -h[i]
    return True, scale * constant


@numba.njit(cache=True)
def _finish_kernel(
    q_dd: np.ndarray,
    lo: np.ndarray,
    up: np.ndarray,
    A: np.ndarray,
    h: np.ndarray,
    unactuated: np.ndarray,
    tau_lower: np.ndarray,
    tau_upper: np.ndarray,
    a_inv_jt: np.ndarray,
    jdot_qdot: np.ndarray,
    x_dd_ref: np.ndarray,
    active_rows: np.ndarray,
) -> tuple[
    np.ndarray,
    np.ndarray,
    np.ndarray,
    float,
    float,
    np.ndarray,
    np.ndarray,
    np.ndarray,
    np.ndarray,
]:
    """Γ = A q̈ + b + g (exactly 0 on un-actuated joints, clipped), its prediction, the slack.

    Returns (Γ, J A⁻¹(Γ − b − g) + J̇q̇, that minus ẍ*, max |Γ_i| over un-actuated i
    before zeroing, ‖s‖, per joint: torque row active (actuated only), position row active
    or slack > SLACK_TOL, velocity row likewise; and s = (s_p, s_v): each limit row's
    signed violation q̈_i − hi (above) or q̈_i − lo (below), which is the slack variable of
    the module docstring at the optimum).
    """
    k = A.shape[0]
    n = jdot_qdot.shape[0]
    tau = np.empty(k)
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
    return (
        tau,
        predicted,
        error,
        residual,
        np.sqrt(slack2),
        active_torque,
        active_position,
        active_velocity,
        slack,
    )
