"""Small dense solves shared by the task QP and the dynamics QP (compiled)."""

from __future__ import annotations

import numpy as np

from uosc_ros.jit import kernel


def _spd_example() -> tuple[np.ndarray, ...]:
    return np.eye(3), np.zeros(3), np.zeros(3)


@kernel(example=_spd_example)
def spd_solve_small(P: np.ndarray, rhs: np.ndarray, x: np.ndarray) -> bool:
    """Solve P x = rhs for a small symmetric positive definite P by Cholesky, in place.

    Returns False (x untouched) when P is not numerically positive definite.
    """
    n = P.shape[0]
    L = np.zeros((n, n))
    for i in range(n):
        for j in range(i + 1):
            s = P[i, j]
            for m in range(j):
                s -= L[i, m] * L[j, m]
            if i == j:
                if not s > 1e-300 * max(1.0, abs(P[i, i])) or not np.isfinite(s):
                    return False
                L[i, i] = np.sqrt(s)
            else:
                L[i, j] = s / L[j, j]
    y = np.empty(n)
    for i in range(n):
        s = rhs[i]
        for m in range(i):
            s -= L[i, m] * y[m]
        y[i] = s / L[i, i]
    for i in range(n - 1, -1, -1):
        s = y[i]
        for m in range(i + 1, n):
            s -= L[m, i] * x[m]
        x[i] = s / L[i, i]
    return True


def _equality_example() -> tuple[np.ndarray, ...]:
    n, m, r = 7, 1, 21
    return (np.eye(n), np.zeros(n), np.eye(m, n), np.zeros(m), np.zeros((r, n)),
            np.full(r, -1.0), np.full(r, 1.0), np.zeros(n))  # fmt: skip


@kernel(example=_equality_example)
def equality_qp_solve(
    P: np.ndarray,
    q: np.ndarray,
    A_eq: np.ndarray,
    b_eq: np.ndarray,
    C: np.ndarray,
    lo: np.ndarray,
    up: np.ndarray,
    z: np.ndarray,
) -> bool:
    """Minimise ½zᵀPz + qᵀz s.t. A_eq z = b_eq (KKT system), then test lo ≤ C z ≤ up.

    Returns True when that minimiser satisfies every inequality: it is then the exact optimum
    of the full convex QP (inequality multipliers zero) and is written into ``z``.
    """
    n = P.shape[0]
    m = A_eq.shape[0]
    kkt = np.zeros((n + m, n + m))
    rhs = np.empty(n + m)
    for i in range(n):
        for j in range(n):
            kkt[i, j] = P[i, j]
        rhs[i] = -q[i]
    for e in range(m):
        for j in range(n):
            kkt[n + e, j] = A_eq[e, j]
            kkt[j, n + e] = A_eq[e, j]
        rhs[n + e] = b_eq[e]
    sol = np.linalg.solve(kkt, rhs)
    for i in range(n + m):
        if not np.isfinite(sol[i]):
            return False
    for r in range(C.shape[0]):
        s = 0.0
        for j in range(n):
            s += C[r, j] * sol[j]
        if not (lo[r] <= s <= up[r]):
            return False
    for j in range(n):
        z[j] = sol[j]
    return True
