"""The QP of eq. 28–31 as data, built in one compiled pass (see :mod:`uosc_ros.task_qp`).

ρ = Bẍ′ + d with B = [√H_a M_a; √H_u M_u], d = [−√H_a r_a; √H_u ẍ_u2]; P = BᵀB, q = Bᵀd,
c = ½‖d‖². Rows lo ≤ C ẍ′ ≤ up with C = T (the task map of eq. 29), lo/up = limits − τ₀.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from uosc_ros.jit import kernel
from uosc_ros.qp.kernels import spd_solve_small
from uosc_ros.qp.problem import QpProblem

N_TASK = 3  # the paper's 3-D position task


@dataclass
class TaskQpBuffers:
    """The per-tick arrays of the build: the residual's B and d, and −P⁻¹q."""

    B: np.ndarray  # (2n, n)
    d: np.ndarray  # (2n,)
    x_free: np.ndarray  # (n,) the unconstrained minimiser of the last build
    problem: QpProblem
    kernel_out: tuple[np.ndarray, ...] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        p = self.problem
        self.kernel_out = (self.B, self.d, p.P, p.q, p.C, p.l, p.u, self.x_free)

    @classmethod
    def allocate(cls, k: int, n: int = N_TASK) -> TaskQpBuffers:
        """Buffers for k joints and an n-row task (k two-sided torque rows, a box)."""
        return cls(np.zeros((2 * n, n)), np.zeros(2 * n), np.zeros(n), QpProblem.allocate(n, 0, k))


def _build_example() -> tuple[object, ...]:
    k, n = 7, N_TASK
    terms = (np.eye(n), np.zeros((n, n)), np.zeros(n), np.zeros((k, n)))
    weights = (np.ones(n), np.ones(n))
    bounds = (np.full(k, -1.0), np.full(k, 1.0), np.full(n, -1.0), np.full(n, 1.0))
    out = TaskQpBuffers.allocate(k).kernel_out
    return terms, weights, np.zeros(n), np.zeros(k), bounds, out


@kernel(example=_build_example)
def build_task_qp(
    terms: tuple[np.ndarray, ...],
    weights: tuple[np.ndarray, np.ndarray],
    r_a: np.ndarray,
    tau0: np.ndarray,
    bounds: tuple[np.ndarray, ...],
    out: tuple[np.ndarray, ...],
) -> tuple[float, bool]:
    """Fill the QP of eq. 28–31 and test its unconstrained minimiser.

    ``terms`` = (M_a, M_u, ẍ_u2, T), ``weights`` = (√H_a, √H_u), r_a = ẍ* − J̇q̇,
    ``tau0`` = τ₀ of eq. 29, ``bounds`` = (torque lower, upper, box lower, upper), ``out`` =
    :attr:`TaskQpBuffers.kernel_out`. Returns (c = ½‖d‖², feasible): ``feasible`` is True
    when x_free = −P⁻¹q satisfies every row and the box, in which case it is the exact
    optimum of the convex QP (all multipliers zero).
    """
    m_a, m_u, x_u2, task_map = terms
    sqrt_h_a, sqrt_h_u = weights
    lower_eff, upper_eff, box_lb, box_ub = bounds
    B, d, P, q, C, lo, up, x_free = out
    n = P.shape[0]
    k = C.shape[0]
    for i in range(n):
        for j in range(n):
            B[i, j] = sqrt_h_a[i] * m_a[i, j]
            B[n + i, j] = sqrt_h_u[i] * m_u[i, j]
        d[i] = -sqrt_h_a[i] * r_a[i]
        d[n + i] = sqrt_h_u[i] * x_u2[i]
    for i in range(n):
        for j in range(n):
            s = 0.0
            for r in range(2 * n):
                s += B[r, i] * B[r, j]
            P[i, j] = s
        s = 0.0
        for r in range(2 * n):
            s += B[r, i] * d[r]
        q[i] = s
    c = 0.0
    for r in range(2 * n):
        c += 0.5 * d[r] * d[r]
    for i in range(k):
        for j in range(n):
            C[i, j] = task_map[i, j]
        lo[i] = lower_eff[i] - tau0[i]
        up[i] = upper_eff[i] - tau0[i]
    neg_q = -q
    if not spd_solve_small(P, neg_q, x_free):
        return c, False
    for j in range(n):
        if not (box_lb[j] <= x_free[j] <= box_ub[j]):
            return c, False
    for i in range(k):
        s = 0.0
        for j in range(n):
            s += C[i, j] * x_free[j]
        if not (lo[i] <= s <= up[i]):
            return c, False
    return c, True
