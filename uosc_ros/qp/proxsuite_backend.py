"""proxsuite's dense ProxQP as a :class:`~uosc_ros.qp.backend.QpSolverBackend`."""

from __future__ import annotations

import time
from typing import Any

from uosc_ros.errors import ConfigError
from uosc_ros.qp.backend import QpSolverBackend
from uosc_ros.qp.problem import ACTIVE_TOL, QpProblem, QpResult, result_for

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
