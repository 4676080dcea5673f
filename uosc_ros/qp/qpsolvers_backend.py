"""Any solver of qpsolvers (osqp, quadprog, clarabel, ...) as a QP backend."""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np

from uosc_ros.errors import ConfigError
from uosc_ros.qp.backend import QpSolverBackend
from uosc_ros.qp.problem import ACTIVE_TOL, QpProblem, QpResult, result_for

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
