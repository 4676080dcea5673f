"""Soft rows for a backend without them, by explicit slack variables."""

from __future__ import annotations

from typing import Any

import numpy as np

from uosc_ros.errors import ConfigError
from uosc_ros.qp.backend import QpSolverBackend
from uosc_ros.qp.problem import QpProblem, QpResult, result_for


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
