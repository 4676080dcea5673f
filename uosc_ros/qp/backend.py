"""The interface of every QP backend (one preallocated problem size, warm-start state)."""

from __future__ import annotations

from uosc_ros.qp.problem import ACTIVE_TOL, QpProblem, QpResult, result_for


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
