"""A small QP layer shared by the task QP (eq. 28–31) and the dynamics QP.

The problem, for a fixed size (n variables, n_eq equalities, n_in two-sided inequalities)::

    min_x  ½ xᵀ P x + qᵀ x
    s.t.   A_eq x = b_eq,   l ≤ C x ≤ u,   lb ≤ x ≤ ub

Bounds may be ±inf. Rows of C may be soft: ``soft[r] > 0`` replaces the hard row r by the
penalty ½·soft[r]·dist(C_r x, [l_r, u_r])² in the objective (a slack of that quadratic
weight, without the slack variable). DAQP handles soft rows natively; for the other
solvers :func:`make_backend` with ``soft_rows`` wraps the backend in
:class:`SoftRowsExpansion`, which adds one slack variable per soft row. A row of C that is
exactly zero is allowed (the task QP keeps a fixed
row per joint and zeroes the rows of failed joints); it is feasible iff l ≤ 0 ≤ u.

Three backends:

- ``proxsuite``: ``proxsuite.proxqp.dense.QP`` allocated once for the size, with native box
  constraints. The first solve calls ``init``, later ones ``update`` + ``solve``, warm
  started from the previous solution (``InitialGuess.WARM_START_WITH_PREVIOUS_RESULT``).
  After a failed solve the next one re-initialises (cold start), so a bad iterate is never
  used as a warm start.
- ``daqp``: DAQP's dual active-set solver through its own ``daqp.Model`` (workspace
  allocated once, data updated in place, the previous working set kept as the warm start);
  for small dense problems whose active set changes little from tick to tick it is the
  fastest here (the dynamics QP: p99 ≈ 30 µs against proxsuite's 130–480 µs, see
  benchmarks/bench_dynamics_qp.py) and exact on the active rows.
- any other name: ``qpsolvers.solve_problem`` (osqp, quadprog, daqp, clarabel, proxqp, ...).
  Zero rows and infinite bounds are removed before the call; quadprog needs P positive
  definite.

Active-set flags are computed the same way for every solver, from the primal solution:
a bound counts as active when the constraint value is within ``active_tol`` (absolute,
in the units of the row) of it, or beyond it. Duals are reported where the solver gives
them, in proxsuite's sign convention (> 0: upper bound active, < 0: lower bound active).
No backend raises from :meth:`QpSolverBackend.solve`: failures come back as
``found=False`` with the reason in ``status``.
"""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from uosc_ros import _kernels
from uosc_ros.errors import ConfigError

ACTIVE_TOL = 1e-6  # absolute tolerance of the active-set flags (units of each row)
_NO_SOFT = np.zeros(0)  # ``soft`` of a problem without soft rows, for the result kernel
QPSOLVERS_DEFAULTS: dict[str, dict[str, Any]] = {
    # Tight enough that every backend agrees with proxsuite to 1e-6 (see test_qp.py).
    'osqp': {
        'eps_abs': 1e-9,
        'eps_rel': 1e-9,
        'polishing': True,
        'max_iter': 200000,
        'verbose': False,
    },
    'clarabel': {'tol_gap_abs': 1e-9, 'tol_gap_rel': 1e-9, 'tol_feas': 1e-9},
    'proxqp': {'eps_abs': 1e-10, 'eps_rel': 0.0},
}


@dataclass
class QpProblem:
    """min ½xᵀPx + qᵀx s.t. A_eq x = b_eq, l ≤ Cx ≤ u, lb ≤ x ≤ ub (arrays, ±inf allowed)."""

    P: np.ndarray  # (n, n) symmetric positive semi-definite
    q: np.ndarray  # (n,)
    A_eq: np.ndarray  # (n_eq, n)
    b_eq: np.ndarray  # (n_eq,)
    C: np.ndarray  # (n_in, n)
    l: np.ndarray  # (n_in,)
    u: np.ndarray  # (n_in,)
    lb: np.ndarray  # (n,)
    ub: np.ndarray  # (n,)
    constant: float = 0.0  # added to the objective value only (not seen by the solver)
    soft: np.ndarray | None = None  # (n_in,) quadratic weight of soft rows, 0 = hard row

    @classmethod
    def allocate(cls, n: int, n_eq: int = 0, n_in: int = 0) -> QpProblem:
        """A problem of the given size: P = 0, all bounds infinite."""
        return cls(
            P=np.zeros((n, n)),
            q=np.zeros(n),
            A_eq=np.zeros((n_eq, n)),
            b_eq=np.zeros(n_eq),
            C=np.zeros((n_in, n)),
            l=np.full(n_in, -np.inf),
            u=np.full(n_in, np.inf),
            lb=np.full(n, -np.inf),
            ub=np.full(n, np.inf),
        )

    @property
    def n(self) -> int:
        return int(self.q.shape[0])

    @property
    def n_eq(self) -> int:
        return int(self.b_eq.shape[0])

    @property
    def n_in(self) -> int:
        return int(self.l.shape[0])

    def copy(self) -> QpProblem:
        """A deep copy (a builder may overwrite its problem on the next tick)."""
        return QpProblem(
            self.P.copy(),
            self.q.copy(),
            self.A_eq.copy(),
            self.b_eq.copy(),
            self.C.copy(),
            self.l.copy(),
            self.u.copy(),
            self.lb.copy(),
            self.ub.copy(),
            self.constant,
            None if self.soft is None else self.soft.copy(),
        )

    def objective(self, x: np.ndarray) -> float:
        """½xᵀPx + qᵀx + constant + ½ Σ soft_r dist(C_r x, [l_r, u_r])²."""
        value = float(x.dot(0.5 * self.P.dot(x) + self.q)) + self.constant
        if self.soft is not None:
            cx = self.C.dot(x)
            violation = np.maximum(cx - self.u, 0.0) + np.maximum(self.l - cx, 0.0)
            value += 0.5 * float(self.soft.dot(violation * violation))
        return value

    @property
    def has_soft_rows(self) -> bool:
        return self.soft is not None and bool(np.any(self.soft > 0.0))

    def is_well_formed(self) -> str:
        """'' when the data can be given to a solver, else the reason it cannot."""
        for name in ('P', 'q', 'A_eq', 'b_eq', 'C'):
            if not np.all(np.isfinite(getattr(self, name))):
                return f'non_finite_{name}'
        for name in ('l', 'u', 'lb', 'ub'):
            if np.any(np.isnan(getattr(self, name))):
                return f'nan_{name}'
        if np.any(self.l > self.u) or np.any(self.lb > self.ub):
            return 'crossed_bounds'
        soft = self.soft
        if soft is not None and (
            soft.shape != self.l.shape or not np.all(np.isfinite(soft) & (soft >= 0.0))
        ):
            return 'bad_soft_weights'
        return ''


@dataclass
class QpResult:
    """What a backend returns; ``x`` is finite (zeros when nothing was found).

    ``x`` is projected onto [lb, ub] (solvers may overshoot a bound by their tolerance);
    ``constraint_values`` is C x for that x.
    """

    x: np.ndarray
    found: bool
    status: str
    objective: float  # ½xᵀPx + qᵀx + constant at x (inf when not found)
    solve_time: float  # [s] wall time of the solver call (including data conversion)
    iterations: int = 0
    y: np.ndarray | None = None  # equality duals
    z: np.ndarray | None = None  # inequality duals (n_in,)
    z_box: np.ndarray | None = None  # box duals (n,)
    constraint_values: np.ndarray = field(default_factory=lambda: np.zeros(0))  # C x (n_in,)
    active_in: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))
    active_box: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))


def result_for(
    problem: QpProblem,
    x: np.ndarray | None,
    found: bool,
    status: str,
    solve_time: float,
    iterations: int,
    tol: float = ACTIVE_TOL,
    y: np.ndarray | None = None,
    z: np.ndarray | None = None,
    z_box: np.ndarray | None = None,
) -> QpResult:
    """The result for primal ``x``: projected onto the box (it may overshoot a bound by
    the solver's tolerance), constraint values, active flags and objective (soft rows'
    penalties included). Every backend builds its result here, and so does a caller that
    found x by other means (the dynamics QP's equality shortcut). A missing or non-finite
    x gives ``found=False`` with zeros."""
    if x is not None and x.shape == problem.q.shape:
        x, cx, active_in, active_box, objective = _kernels.qp_result(
            np.ascontiguousarray(x, dtype=float),
            problem.P,
            problem.q,
            problem.C,
            problem.l,
            problem.u,
            problem.lb,
            problem.ub,
            _NO_SOFT if problem.soft is None else problem.soft,
            tol,
        )
        if math.isfinite(objective):  # also: x finite (the kernel sums it in)
            return QpResult(
                x=x,
                found=found,
                status=status,
                objective=objective + problem.constant if found else float('inf'),
                solve_time=solve_time,
                iterations=iterations,
                y=y,
                z=z,
                z_box=z_box,
                constraint_values=cx,
                active_in=active_in,
                active_box=active_box,
            )
    if found:
        status = 'non_finite_solution'
    return QpResult(
        x=np.zeros(problem.n),
        found=False,
        status=status,
        objective=float('inf'),
        solve_time=solve_time,
        iterations=iterations,
        constraint_values=np.zeros(problem.n_in),
        active_in=np.zeros(problem.n_in, dtype=bool),
        active_box=np.zeros(problem.n, dtype=bool),
    )


class QpSolverBackend:
    """Solves :class:`QpProblem` of one fixed size; subclasses keep warm-start state."""

    name = 'base'
    native_soft = False  # handles QpProblem.soft itself

    def __init__(self, n: int, n_eq: int = 0, n_in: int = 0, active_tol: float = ACTIVE_TOL):
        self.n, self.n_eq, self.n_in = n, n_eq, n_in
        self.active_tol = active_tol

    def solve(self, problem: QpProblem, check: bool = True) -> QpResult:
        """Solve ``problem``; never raises.

        :param check: verify sizes, finiteness and bounds first (a caller that guarantees
            them, like the 1 kHz task QP, may skip it).
        """
        reason = problem.is_well_formed() if check else ''
        if check and (problem.n, problem.n_eq, problem.n_in) != (self.n, self.n_eq, self.n_in):
            reason = 'wrong_size'
        if not self.native_soft and problem.has_soft_rows:
            reason = 'soft_rows_unsupported'  # make_backend(..., soft_rows=...) expands them
        if reason:
            self.reset()
            return result_for(problem, None, False, reason, 0.0, 0, self.active_tol)
        try:
            return self._solve(problem)
        except Exception as exc:  # a solver failure must not take the controller down
            self.reset()
            return result_for(
                problem, None, False, f'solver_error:{type(exc).__name__}', 0.0, 0, self.active_tol
            )

    def _solve(self, problem: QpProblem) -> QpResult:
        raise NotImplementedError

    def reset(self) -> None:
        """Forget any warm-start state."""


_PROXSUITE_STATUS = {
    'PROXQP_SOLVED': 'solved',
    'PROXQP_MAX_ITER_REACHED': 'max_iter_reached',
    'PROXQP_PRIMAL_INFEASIBLE': 'primal_infeasible',
    'PROXQP_SOLVED_CLOSEST_PRIMAL_FEASIBLE': 'closest_primal_feasible',
    'PROXQP_DUAL_INFEASIBLE': 'dual_infeasible',
    'PROXQP_NOT_RUN': 'not_run',
}


class ProxsuiteBackend(QpSolverBackend):
    """proxsuite's dense ProxQP, allocated once, warm started from the previous result.

    After the first ``init``, each tick calls ``update`` + ``solve``. A solve after an
    update that fails is repeated at once from a cold start (``init``, which also recomputes
    the preconditioner), since ProxQP warm started from an unrelated problem can stall or
    wrongly report infeasibility (see benchmarks/bench_qp.py); a failed cold solve is
    reported.

    :param eps_abs: absolute accuracy of the primal and dual residuals.
    :param max_iter: cap on ProxQP's outer iterations, ``max_iter_in`` on the inner ones
        per outer iteration: together they bound the time of an infeasible problem.
    :param initial_guess: ``'warm'`` (WARM_START_WITH_PREVIOUS_RESULT), ``'cold_previous'``
        (COLD_START_WITH_PREVIOUS_RESULT: previous iterate, default proximal parameters) or
        ``'none'`` (EQUALITY_CONSTRAINED_INITIAL_GUESS every time).
    :param update_preconditioner: recompute the Ruiz scaling on every update (slower).
    :param retry_cold: repeat a failed warm-started solve from a cold start.
    :param reset_proximal: shorthand for ``initial_guess='cold_previous'`` (keep the previous
        iterate and the first Ruiz scaling, reset the adapted proximal parameters).
    :param rho: ProxQP's primal proximal parameter (``None``: proxsuite's default 1e-6); a
        smaller one (1e-8) converges in far fewer iterations when P has eigenvalues far
        below 1e-6 next to large ones (the dynamics QP's small regularisation and large
        slack weight).
    """

    name = 'proxsuite'
    GUESSES = {
        'warm': 'WARM_START_WITH_PREVIOUS_RESULT',
        'cold_previous': 'COLD_START_WITH_PREVIOUS_RESULT',
        'none': 'EQUALITY_CONSTRAINED_INITIAL_GUESS',
    }

    def __init__(
        self,
        n: int,
        n_eq: int = 0,
        n_in: int = 0,
        eps_abs: float = 1e-9,
        max_iter: int = 20,
        max_iter_in: int = 20,
        initial_guess: str = 'warm',
        update_preconditioner: bool = False,
        retry_cold: bool = True,
        reset_proximal: bool = False,
        active_tol: float = ACTIVE_TOL,
        rho: float | None = None,
    ) -> None:
        super().__init__(n, n_eq, n_in, active_tol)
        from proxsuite import proxqp

        if reset_proximal:
            initial_guess = 'cold_previous'
        if initial_guess not in self.GUESSES:
            raise ConfigError(f'initial_guess must be one of {sorted(self.GUESSES)}')
        self.qp = proxqp.dense.QP(n, n_eq, n_in, True)
        settings = self.qp.settings
        settings.eps_abs = eps_abs
        settings.eps_rel = 0.0
        settings.max_iter = max_iter
        settings.max_iter_in = max_iter_in
        if rho is not None:
            settings.default_rho = rho
        settings.verbose = False
        settings.compute_timings = False
        self._guess = getattr(proxqp.InitialGuess, self.GUESSES[initial_guess])
        self._cold_guess = proxqp.InitialGuess.EQUALITY_CONSTRAINED_INITIAL_GUESS
        settings.initial_guess = self._guess
        self.update_preconditioner = update_preconditioner
        self.retry_cold = retry_cold
        self.cold_solves = 0  # how many solves started cold (init), for diagnostics
        self._initialised = False
        self._empty_eq = n_eq == 0

    @property
    def initial_guess(self) -> str:
        """The name of proxsuite's initial-guess mode for the next warm solve."""
        return str(self._guess.name)

    def reset(self) -> None:
        self._initialised = False

    def _cold_solve(self, problem: QpProblem, A: Any, b: Any) -> None:
        qp = self.qp
        qp.settings.initial_guess = self._cold_guess
        qp.init(
            problem.P, problem.q, A, b, problem.C, problem.l, problem.u, problem.lb, problem.ub
        )
        qp.solve()
        qp.settings.initial_guess = self._guess
        self.cold_solves += 1
        self._initialised = True

    def _solve(self, problem: QpProblem) -> QpResult:
        qp = self.qp
        A = None if self._empty_eq else problem.A_eq
        b = None if self._empty_eq else problem.b_eq
        t0 = time.perf_counter()
        iterations = 0
        if self._initialised:
            qp.update(
                problem.P,
                problem.q,
                A,
                b,
                problem.C,
                problem.l,
                problem.u,
                problem.lb,
                problem.ub,
                update_preconditioner=self.update_preconditioner,
            )
            qp.solve()
            if qp.results.info.status.name != 'PROXQP_SOLVED' and self.retry_cold:
                iterations = int(qp.results.info.iter)
                self._cold_solve(problem, A, b)
        else:
            self._cold_solve(problem, A, b)
        elapsed = time.perf_counter() - t0
        res = qp.results
        status_name = res.info.status.name
        found = status_name == 'PROXQP_SOLVED'
        if not found:
            self._initialised = False  # cold start next time
        z = res.z.copy()
        return result_for(
            problem,
            res.x,
            found,
            _PROXSUITE_STATUS.get(status_name, status_name.lower()),
            elapsed,
            iterations + int(res.info.iter),
            self.active_tol,
            y=res.y.copy() if self.n_eq else None,
            z=z[: self.n_in],
            z_box=z[self.n_in :],
        )


class QpsolversBackend(QpSolverBackend):
    """Any solver of ``qpsolvers.solve_problem``; options override ``QPSOLVERS_DEFAULTS``."""

    def __init__(
        self,
        name: str,
        n: int,
        n_eq: int = 0,
        n_in: int = 0,
        active_tol: float = ACTIVE_TOL,
        **options: Any,
    ) -> None:
        super().__init__(n, n_eq, n_in, active_tol)
        import qpsolvers

        if name not in qpsolvers.available_solvers:
            raise ConfigError(
                f'QP solver {name!r} is not available; have proxsuite and '
                f'{sorted(qpsolvers.available_solvers)}'
            )
        self._qpsolvers = qpsolvers
        self.name = name
        self.options = {**QPSOLVERS_DEFAULTS.get(name, {}), **options}

    def to_qpsolvers(self, problem: QpProblem) -> tuple[Any, _RowMap] | None:
        """``qpsolvers.Problem`` with zero rows and infinite bounds removed.

        :returns: the problem and the map of its one-sided rows back to C and the box, or
            None when a zero row excludes 0 (then the problem is infeasible).
        """
        C, l, u = problem.C, problem.l, problem.u
        nonzero = np.any(C != 0.0, axis=1)
        if np.any(~nonzero & ((l > 0.0) | (u < 0.0))):
            return None
        rows = _RowMap(
            up=np.flatnonzero(nonzero & np.isfinite(u)),
            lo=np.flatnonzero(nonzero & np.isfinite(l)),
        )
        G_rows = [C[rows.up], -C[rows.lo]]
        h_rows = [u[rows.up], -l[rows.lo]]
        lb, ub = problem.lb, problem.ub
        box_lb: np.ndarray | None = lb
        box_ub: np.ndarray | None = ub
        if not (np.all(np.isfinite(lb)) and np.all(np.isfinite(ub))):
            eye = np.eye(problem.n)
            rows.box_up = np.flatnonzero(np.isfinite(ub))
            rows.box_lo = np.flatnonzero(np.isfinite(lb))
            G_rows += [eye[rows.box_up], -eye[rows.box_lo]]
            h_rows += [ub[rows.box_up], -lb[rows.box_lo]]
            box_lb = box_ub = None
        G = np.vstack(G_rows)
        h = np.concatenate(h_rows)
        qp = self._qpsolvers.Problem(
            problem.P,
            problem.q,
            G if G.shape[0] else None,
            h if G.shape[0] else None,
            problem.A_eq if problem.n_eq else None,
            problem.b_eq if problem.n_eq else None,
            box_lb,
            box_ub,
        )
        return qp, rows

    def _solve(self, problem: QpProblem) -> QpResult:
        t0 = time.perf_counter()
        converted = self.to_qpsolvers(problem)
        if converted is None:
            return result_for(problem, None, False, 'primal_infeasible', 0.0, 0, self.active_tol)
        qp, rows = converted
        with warnings.catch_warnings():
            warnings.simplefilter('ignore')
            sol = self._qpsolvers.solve_problem(qp, solver=self.name, **self.options)
        elapsed = time.perf_counter() - t0
        found = bool(sol.found)
        status = 'solved' if found else 'not_found'
        extra = _extra_status(sol.extras)
        if extra and not found:
            status = f'not_found:{extra}'
        z, z_box = rows.duals(problem, sol.z, sol.z_box)
        return result_for(
            problem,
            None if sol.x is None else np.asarray(sol.x, dtype=float),
            found,
            status,
            elapsed,
            _extra_iterations(sol.extras),
            self.active_tol,
            y=None if sol.y is None else np.asarray(sol.y, dtype=float),
            z=z,
            z_box=z_box,
        )


@dataclass
class _RowMap:
    """Where the one-sided rows G x ≤ h given to qpsolvers came from."""

    up: np.ndarray  # rows of C with a finite upper bound
    lo: np.ndarray  # rows of C with a finite lower bound
    box_up: np.ndarray | None = None  # box bounds moved into G (when some were infinite)
    box_lo: np.ndarray | None = None

    def duals(
        self, problem: QpProblem, z: np.ndarray | None, z_box: np.ndarray | None
    ) -> tuple[np.ndarray | None, np.ndarray | None]:
        """Duals in proxsuite's convention: > 0 upper bound active, < 0 lower bound active."""
        if z is None and z_box is None:
            return None, None
        z_in = np.zeros(problem.n_in)
        z_bx = np.zeros(problem.n)
        if z_box is not None and np.shape(z_box) == (problem.n,):
            z_bx[:] = z_box
        if z is not None:
            z = np.asarray(z, dtype=float)
            n_up, n_lo = self.up.size, self.lo.size
            z_in[self.up] += z[:n_up]
            z_in[self.lo] -= z[n_up : n_up + n_lo]
            if self.box_up is not None and self.box_lo is not None:
                k = n_up + n_lo
                z_bx[self.box_up] += z[k : k + self.box_up.size]
                k += self.box_up.size
                z_bx[self.box_lo] -= z[k : k + self.box_lo.size]
        return z_in, z_bx


def _extra_status(extras: dict[str, Any]) -> str:
    info = extras.get('info')
    for obj in (info, extras):
        status = getattr(obj, 'status', None) if obj is not extras else extras.get('status')
        if status is not None:
            return str(status)
    return ''


def _extra_iterations(extras: dict[str, Any]) -> int:
    info = extras.get('info')
    for key in ('iter', 'iterations'):
        value = getattr(info, key, None) if info is not None else None
        if value is None:
            value = extras.get(key)
        if value is not None:
            return int(np.sum(np.atleast_1d(value)[:1]))
    return 0


_DAQP_STATUS = {
    1: 'solved',
    2: 'solved_soft',
    -1: 'primal_infeasible',
    -2: 'cycling',
    -3: 'unbounded',
    -4: 'iteration_limit',
    -5: 'nonconvex',
    -6: 'overdetermined_initial_active_set',
}
DAQP_INF = 1e30  # DAQP's "no bound" (its default DAQP_INF)


class DaqpBackend(QpSolverBackend):
    """DAQP (dual active-set) through ``daqp.Model``: allocated once, warm started.

    Rows given to DAQP: the box (as its simple bounds), then A_eq (sense EQUALITY), then C;
    soft rows of C (``QpProblem.soft``) get sense SOFT and DAQP's reciprocal weight
    1/soft[r], which is exactly the penalty ½·soft[r]·violation².
    Infinite bounds become ±``DAQP_INF``; a zero row of C is kept with infinite bounds when
    0 lies within them (it can never be active) and makes the problem infeasible otherwise.
    The first solve calls ``setup``; later ones ``update`` the same buffers and ``solve``,
    which starts from the previous working set. A failed solve resets the workspace (the
    next one starts cold with ``setup``).

    :param primal_tol: how far a row may be violated and still count as satisfied.
    :param iter_limit: cap on active-set iterations (each adds or removes one row).
    :param eps_prox: DAQP's proximal regularisation; 0 (default) solves the problem as given
        and needs P positive definite. DAQP's own default (−1e-6: regularise when P looks
        singular) moved the dynamics QP's optimum by ~1e-3 relative, whose Hessian has
        eigenvalues down to 1e-8 by design.
    :param settings: further DAQP settings by name (``daqp.Model().settings``).
    """

    name = 'daqp'
    native_soft = True
    EQUALITY = 5  # DAQP's sense flags ACTIVE | IMMUTABLE
    SOFT = 8

    def __init__(
        self,
        n: int,
        n_eq: int = 0,
        n_in: int = 0,
        primal_tol: float = 1e-9,
        iter_limit: int = 1000,
        eps_prox: float = 0.0,
        active_tol: float = ACTIVE_TOL,
        **settings: float,
    ) -> None:
        super().__init__(n, n_eq, n_in, active_tol)
        import daqp

        self._daqp = daqp
        self._settings = {
            'primal_tol': primal_tol,
            'iter_limit': iter_limit,
            'eps_prox': eps_prox,
            **settings,
        }
        m = n_eq + n_in
        self._A = np.zeros((m, n))
        self._bu = np.zeros(n + m)
        self._bl = np.zeros(n + m)
        self._sense = np.zeros(n + m, dtype=np.int32)
        self._sense[n : n + n_eq] = self.EQUALITY
        self._P = np.zeros((n, n))
        self._q = np.zeros(n)
        self._soft = np.zeros(n_in)  # the soft weights the workspace was set up with
        self._rho = np.zeros(n + m)
        self._soft_source: np.ndarray | None = None
        self._model: Any = None

    def reset(self) -> None:
        self._model = None

    def _set_soft(self, problem: QpProblem) -> bool:
        """Copy the soft weights into sense and rho; True when they changed. The weights
        are compared only when ``problem.soft`` is another array than last time: a caller
        that changes them in place must assign a new array."""
        if problem.soft is self._soft_source and self._model is not None:
            return False
        self._soft_source = problem.soft
        soft = problem.soft if problem.soft is not None else self._soft * 0.0
        if np.array_equal(soft, self._soft):
            return False
        self._soft[...] = soft
        start = self.n + self.n_eq
        self._sense[start:] = np.where(soft > 0.0, self.SOFT, 0)
        self._rho[start:] = np.where(soft > 0.0, 1.0 / np.where(soft > 0.0, soft, 1.0), 0.0)
        return True

    def _fill(self, problem: QpProblem) -> bool:
        """Copy the problem into DAQP's buffers; False when a zero row excludes 0."""
        self._P[...] = problem.P
        self._q[...] = problem.q
        return bool(
            _kernels.daqp_fill(
                problem.A_eq,
                problem.b_eq,
                problem.C,
                problem.l,
                problem.u,
                problem.lb,
                problem.ub,
                DAQP_INF,
                self._A,
                self._bu,
                self._bl,
            )
        )

    def _solve(self, problem: QpProblem) -> QpResult:
        t0 = time.perf_counter()
        if not self._fill(problem):
            self.reset()
            return result_for(problem, None, False, 'primal_infeasible', 0.0, 0, self.active_tol)
        soft_changed = self._set_soft(problem)
        if self._model is None or soft_changed:
            model = self._daqp.Model()
            settings = model.settings  # before setup, which factorises P with eps_prox
            settings.update(self._settings)
            model.settings = settings
            flag, _ = model.setup(self._P, self._q, self._A, self._bu, self._bl, self._sense)
            if flag < 0:
                self.reset()
                reason = f'setup_failed:{flag}'
                return result_for(problem, None, False, reason, 0.0, 0, self.active_tol)
            if self._soft.any():
                model.soft_weights(rho_l=self._rho, rho_u=self._rho)
            self._model = model
        else:
            self._model.update(H=self._P, f=self._q, A=self._A, bupper=self._bu, blower=self._bl)
        x, _, flag, info = self._model.solve()
        elapsed = time.perf_counter() - t0
        found = flag in (1, 2)
        if not found:
            self.reset()
        lam = info.get('lam')
        if lam is None:
            lam = np.zeros(self.n + self.n_eq + self.n_in)
        n, n_eq = self.n, self.n_eq
        return result_for(
            problem,
            np.asarray(x, dtype=float) if found else None,
            found,
            _DAQP_STATUS.get(int(flag), f'exitflag_{flag}'),
            elapsed,
            int(info.get('iterations', 0)),
            self.active_tol,
            y=lam[n : n + n_eq] if n_eq else None,  # views of DAQP's fresh array
            z=lam[n + n_eq :],
            z_box=lam[:n],
        )


class SoftRowsExpansion(QpSolverBackend):
    """Soft rows for a backend without them: one slack variable s_j per soft row r_j.

    The inner backend solves, over (x, s), ½xᵀPx + qᵀx + ½ Σ soft_r s_j² with the soft rows
    as l_r ≤ C_r x − s_j ≤ u_r (all else unchanged); its minimiser in x is the soft
    problem's, and s_j is the row's violation. The expanded problem is preallocated for
    the ``soft_rows`` given at construction; a problem whose soft rows differ is refused.
    """

    native_soft = True

    def __init__(self, inner: QpSolverBackend, n: int, n_eq: int, n_in: int, soft_rows: Any):
        super().__init__(n, n_eq, n_in, inner.active_tol)
        self.inner = inner
        self.name = inner.name
        self.rows = np.asarray(soft_rows, dtype=np.int64)
        ns = self.rows.size
        if inner.n != n + ns or inner.n_eq != n_eq or inner.n_in != n_in:
            raise ConfigError('inner backend of the wrong size for the soft-row expansion')
        big = QpProblem.allocate(n + ns, n_eq, n_in)
        self._slack = n + np.arange(ns)  # the slack variables' indices in the expanded x
        big.C[self.rows, self._slack] = -1.0
        self.expanded = big
        self._is_soft = np.zeros(n_in, dtype=bool)
        self._is_soft[self.rows] = True

    def reset(self) -> None:
        self.inner.reset()

    def _solve(self, problem: QpProblem) -> QpResult:
        n, rows = self.n, self.rows
        soft = problem.soft if problem.soft is not None else np.zeros(self.n_in)
        if np.any((soft > 0.0) != self._is_soft):
            return result_for(problem, None, False, 'soft_rows_changed', 0.0, 0, self.active_tol)
        big = self.expanded
        big.P[:n, :n] = problem.P
        big.P[self._slack, self._slack] = soft[rows]
        big.q[:n] = problem.q
        big.A_eq[:, :n] = problem.A_eq
        big.b_eq[:] = problem.b_eq
        big.C[:, :n] = problem.C
        big.l[:] = problem.l
        big.u[:] = problem.u
        big.lb[:n] = problem.lb
        big.ub[:n] = problem.ub
        result = self.inner.solve(big, check=False)
        x = result.x[:n].copy() if result.found else None
        return result_for(
            problem,
            x,
            result.found,
            result.status,
            result.solve_time,
            result.iterations,
            self.active_tol,
            y=result.y,
            z=result.z,
            z_box=None if result.z_box is None else result.z_box[:n].copy(),
        )


def make_backend(
    name: str,
    n: int,
    n_eq: int = 0,
    n_in: int = 0,
    soft_rows: Any = None,
    **options: Any,
) -> QpSolverBackend:
    """The backend called ``name`` for a problem of the given size.

    :param name: ``'proxsuite'`` or ``'daqp'`` (preallocated, warm started), or another
        qpsolvers solver name.
    :param soft_rows: indices of the rows of C that the problems will have soft (DAQP takes
        them natively; other solvers are wrapped in :class:`SoftRowsExpansion`).
    :param options: passed to the backend (solver settings).
    :raises ConfigError: unknown solver.
    """
    if name == 'daqp':
        return DaqpBackend(n, n_eq, n_in, **options)
    ns = 0 if soft_rows is None else len(soft_rows)
    if name == 'proxsuite':
        inner: QpSolverBackend = ProxsuiteBackend(n + ns, n_eq, n_in, **options)
    else:
        inner = QpsolversBackend(name, n + ns, n_eq, n_in, **options)
    return inner if not ns else SoftRowsExpansion(inner, n, n_eq, n_in, soft_rows)
