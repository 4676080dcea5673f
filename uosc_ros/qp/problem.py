"""The QP every backend solves: :class:`QpProblem` in, :class:`QpResult` out."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from uosc_ros.jit import kernel

ACTIVE_TOL = 1e-6  # absolute tolerance of the active-set flags (units of each row)
_NO_SOFT = np.zeros(0)  # ``soft`` of a problem without soft rows, for the result kernel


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
        x, cx, active_in, active_box, objective = qp_result(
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


def _result_example() -> tuple[object, ...]:
    n, m = 3, 7
    return (np.zeros(n), np.eye(n), np.zeros(n), np.zeros((m, n)), np.zeros(m), np.zeros(m),
            np.zeros(n), np.zeros(n), np.zeros(0), 1e-6)  # fmt: skip


@kernel(example=_result_example)
def qp_result(
    x: np.ndarray,
    P: np.ndarray,
    q: np.ndarray,
    C: np.ndarray,
    lo: np.ndarray,
    up: np.ndarray,
    lb: np.ndarray,
    ub: np.ndarray,
    soft: np.ndarray,
    tol: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float]:
    """A QP solver's primal x projected onto [lb, ub], C x, the active flags of C x and of
    the box (within ``tol`` of a finite bound or beyond it), and ½xᵀPx + qᵀx + the soft
    rows' ½·soft_r·violation² (``soft`` empty: none) at the projected x
    (``uosc_ros.qp_backend``). The objective is NaN when x is not finite."""
    n = x.shape[0]
    m = C.shape[0]
    xp = np.empty(n)
    active_box = np.zeros(n, dtype=np.bool_)
    finite = True
    for i in range(n):
        if not np.isfinite(x[i]):
            finite = False
        xp[i] = min(max(x[i], lb[i]), ub[i])
        active_box[i] = ub[i] - xp[i] <= tol or xp[i] - lb[i] <= tol
    cx = np.empty(m)
    active_in = np.zeros(m, dtype=np.bool_)
    for r in range(m):
        acc = 0.0
        for j in range(n):
            acc += C[r, j] * xp[j]
        cx[r] = acc
        active_in[r] = up[r] - acc <= tol or acc - lo[r] <= tol
    objective = 0.0
    if soft.shape[0] == m:
        for r in range(m):
            violation = max(cx[r] - up[r], 0.0) + max(lo[r] - cx[r], 0.0)
            objective += 0.5 * soft[r] * violation * violation
    for i in range(n):
        acc = 0.5 * P[i, i] * xp[i]
        for j in range(i + 1, n):
            acc += P[i, j] * xp[j]  # P symmetric: the upper triangle counts twice
        objective += xp[i] * (acc + q[i])
    if not finite:
        objective = np.nan
    return xp, cx, active_in, active_box, objective
