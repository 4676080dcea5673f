"""The dynamics QP's objective: the hand task and the posture task (:mod:`uosc_ros.dynamics_qp`).

With s = ``scale`` and c = J̇q̇ − ẍ*, the cost ‖H^{1/2}(J q̈ + c)‖² + w_p‖q̈ − q̈₀‖² + w_r‖q̈‖²
times s is ½q̈ᵀPq̈ + qᵀq̈ + constant with

    P = 2s(JᵀHJ + (w_p + w_r) I),   q = 2s(JᵀHc − w_p q̈₀),   constant = s(cᵀHc + w_p‖q̈₀‖²).
"""

from __future__ import annotations

import numpy as np

from uosc_ros.jit import kernel

K, N = 7, 3  # sizes of the warm-up example


def _cost_example() -> tuple[object, ...]:
    return (np.zeros((N, K)), np.zeros(N), np.zeros(N), np.zeros(K),
            (np.ones(N), 1e-4, 1e-6, 0.01), np.zeros((K, K)), np.zeros(K))  # fmt: skip


@kernel(example=_cost_example)
def task_posture_cost(
    J: np.ndarray,
    jdot_qdot: np.ndarray,
    x_dd_ref: np.ndarray,
    q_dd_null: np.ndarray,
    weights: tuple[np.ndarray, float, float, float],
    P: np.ndarray,
    qvec: np.ndarray,
) -> float:
    """Write the k×k block P and q of the objective (module docstring); return its constant.

    ``weights`` = (diag(H), w_p, w_r, s).
    """
    h_a, w_p, w_r, scale = weights
    k = J.shape[1]
    n = J.shape[0]
    constant = 0.0
    c = np.empty(n)
    for r in range(n):
        c[r] = jdot_qdot[r] - x_dd_ref[r]
        constant += h_a[r] * c[r] * c[r]
    two_s = 2.0 * scale
    for i in range(k):
        acc = 0.0
        for r in range(n):
            acc += J[r, i] * h_a[r] * c[r]
        qvec[i] = two_s * (acc - w_p * q_dd_null[i])
        constant += w_p * q_dd_null[i] * q_dd_null[i]
        for j in range(i, k):
            acc = 0.0
            for r in range(n):
                acc += J[r, i] * h_a[r] * J[r, j]
            P[i, j] = two_s * acc
            P[j, i] = two_s * acc
        P[i, i] += two_s * (w_p + w_r)
    return scale * constant
