"""Limit rows of the dynamics QP as bounds on q̈ (see :mod:`uosc_ros.dynamics_qp`).

Each function writes one block of rows lo ≤ (row) ≤ up in place, for every joint: position
rows 0..k−1, velocity rows k..2k−1, torque rows 2k..3k−1 (the caller passes the block).
"""

from __future__ import annotations

import numpy as np

from uosc_ros.jit import kernel
from uosc_ros.qp.kernels import spd_solve_small

VIABILITY_STEP = 0.002  # [s] time within which the braking bound restores the velocity
K, N = 7, 3  # sizes of the warm-up examples


def _position_example() -> tuple[object, ...]:
    return (np.zeros(K), np.zeros(K), (np.full(K, -1.0), np.full(K, 1.0)), 0.05, 30.0,
            np.zeros(K), np.zeros(K))  # fmt: skip


@kernel(example=_position_example)
def position_rows(
    q: np.ndarray,
    v: np.ndarray,
    bounds: tuple[np.ndarray, np.ndarray],
    horizon: float,
    braking: float,
    lo: np.ndarray,
    up: np.ndarray,
) -> None:
    """q + h q̇ + ½h² q̈ ∈ [q_lo, q_up] ⇔ q̈ ∈ [2(q_lo − q − h q̇)/h², 2(q_up − q − h q̇)/h²],
    tightened by the braking bound q̈ ≤ (√(2 a d_up) − q̇)/Δ, q̈ ≥ (−√(2 a d_lo) − q̇)/Δ
    (a = ``braking``, Δ = VIABILITY_STEP). Beyond a limit only the nearer bound is kept
    (the other is put 1 rad/s² away, so the row stays feasible). ``bounds`` = (q_lo, q_up).
    """
    q_lower, q_upper = bounds
    to_acc = 2.0 / (horizon * horizon)
    for i in range(q.shape[0]):
        reach = q[i] + horizon * v[i]
        lo[i] = to_acc * (q_lower[i] - reach)
        up[i] = to_acc * (q_upper[i] - reach)
        v_up = np.sqrt(2.0 * braking * max(q_upper[i] - q[i], 0.0))
        v_lo = np.sqrt(2.0 * braking * max(q[i] - q_lower[i], 0.0))
        up[i] = min(up[i], (v_up - v[i]) / VIABILITY_STEP)
        lo[i] = max(lo[i], (-v_lo - v[i]) / VIABILITY_STEP)
        if lo[i] > up[i]:  # beyond a limit: only the nearer bound is meaningful
            if q[i] > q_upper[i]:
                lo[i] = up[i] - 1.0
            else:
                up[i] = lo[i] + 1.0


@kernel(example=lambda: (np.zeros(K), np.ones(K), 0.01, np.zeros(K), np.zeros(K)))
def velocity_rows(
    v: np.ndarray, v_max: np.ndarray, horizon: float, lo: np.ndarray, up: np.ndarray
) -> None:
    """|q̇ + h_v q̈| ≤ q̇_max ⇔ q̈ ∈ [(−q̇_max − q̇)/h_v, (q̇_max − q̇)/h_v]."""
    for i in range(v.shape[0]):
        lo[i] = -(v_max[i] + v[i]) / horizon
        up[i] = (v_max[i] - v[i]) / horizon


def _speed_cap_example() -> tuple[object, ...]:
    return np.eye(N, K), np.ones(K), np.array([K - 1]), 0.8


@kernel(example=_speed_cap_example)
def passive_speed_cap(
    J: np.ndarray, v_max: np.ndarray, unactuated: np.ndarray, fraction: float
) -> np.ndarray:
    """The speed cap of each un-actuated joint i (indices ``unactuated``) [rad/s].

    With the least-squares compensation q̇_a = −J_aᵀ(J_a J_aᵀ)⁻¹ J_i q̇_i of the hand motion
    J_i q̇_i by the actuated joints, the cap is min(q̇_max,i, β·min_j q̇_max,j/|c_j|) with
    c = J_aᵀ(J_a J_aᵀ)⁻¹ J_i (β = ``fraction``; J_a J_aᵀ regularised by 1e-9).
    """
    k = J.shape[1]
    n = J.shape[0]
    actuated = np.ones(k, dtype=np.bool_)
    for e in range(unactuated.shape[0]):
        actuated[unactuated[e]] = False
    caps = np.empty(unactuated.shape[0])
    for e in range(unactuated.shape[0]):
        i = unactuated[e]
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
        solved = spd_solve_small(G, J[:, i].copy(), y)
        for j in range(k):
            if solved and actuated[j]:
                cj = 0.0
                for r in range(n):
                    cj += J[r, j] * y[r]
                if abs(cj) > 1e-12:
                    cap = min(cap, fraction * v_max[j] / abs(cj))
        caps[e] = cap
    return caps


def _torque_example() -> tuple[object, ...]:
    return (np.eye(K), np.zeros(K), (np.full(K, -1.0), np.full(K, 1.0)), np.zeros((K, K)),
            np.zeros(K), np.zeros(K))  # fmt: skip


@kernel(example=_torque_example)
def torque_rows(
    A: np.ndarray,
    h: np.ndarray,
    limits: tuple[np.ndarray, np.ndarray],
    C: np.ndarray,
    lo: np.ndarray,
    up: np.ndarray,
) -> None:
    """τ_lb − (b + g) ≤ (A q̈)_i ≤ τ_ub − (b + g): the rows C = A. ``limits`` = (τ_lb, τ_ub)."""
    tau_lower, tau_upper = limits
    k = A.shape[0]
    for i in range(k):
        lo[i] = tau_lower[i] - h[i]
        up[i] = tau_upper[i] - h[i]
        for j in range(k):
            C[i, j] = A[i, j]
