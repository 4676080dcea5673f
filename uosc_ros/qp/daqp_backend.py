"""DAQP (dual active-set, soft rows native) as a QP backend."""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from uosc_ros.jit import kernel
from uosc_ros.qp.backend import QpSolverBackend
from uosc_ros.qp.problem import ACTIVE_TOL, QpProblem, QpResult, result_for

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
            daqp_fill(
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


def _fill_example() -> tuple[object, ...]:
    n, n_eq, m = 7, 1, 21
    return (np.zeros((n_eq, n)), np.zeros(n_eq), np.zeros((m, n)), np.zeros(m), np.zeros(m),
            np.zeros(n), np.zeros(n), DAQP_INF, np.zeros((n_eq + m, n)),
            np.zeros(n + n_eq + m), np.zeros(n + n_eq + m))  # fmt: skip


@kernel(example=_fill_example)
def daqp_fill(
    A_eq: np.ndarray,
    b_eq: np.ndarray,
    C: np.ndarray,
    lo: np.ndarray,
    up: np.ndarray,
    lb: np.ndarray,
    ub: np.ndarray,
    inf: float,
    A_out: np.ndarray,
    bu: np.ndarray,
    bl: np.ndarray,
) -> bool:
    """DAQP's constraint data of a QP (``uosc_ros.qp_backend.DaqpBackend``): rows
    [A_eq; C], bounds [box, b_eq, C's], ±inf clipped to ±``inf``; a zero row of C gets
    infinite bounds. False when a zero row's bounds exclude 0 (infeasible)."""
    n = lb.shape[0]
    n_eq = b_eq.shape[0]
    for i in range(n):
        bu[i] = min(max(ub[i], -inf), inf)
        bl[i] = min(max(lb[i], -inf), inf)
    for e in range(n_eq):
        for j in range(n):
            A_out[e, j] = A_eq[e, j]
        bu[n + e] = b_eq[e]
        bl[n + e] = b_eq[e]
    feasible = True
    for r in range(C.shape[0]):
        zero = True
        for j in range(n):
            A_out[n_eq + r, j] = C[r, j]
            if C[r, j] != 0.0:
                zero = False
        k = n + n_eq + r
        if zero:
            if lo[r] > 0.0 or up[r] < 0.0:
                feasible = False
            bu[k] = inf
            bl[k] = -inf
        else:
            bu[k] = min(max(up[r], -inf), inf)
            bl[k] = min(max(lo[r], -inf), inf)
    return feasible
