"""The under-actuated OSC of the paper in plain NumPy: the executable specification.

Eq. 2, 4, 6, 7, 11–16 and 25 exactly as they read, every inverse explicit, nothing reused
between calls. It is slow on purpose and never on the 1 kHz path: the compiled kernels of
:mod:`uosc_ros.osc.kernels` compute the same quantities by factorisations (Cholesky of A,
W⁻¹ as a Schur complement), and the tests hold every kernel against this module on random
states and fault masks. The conventions (the Λ̂ẍ* fix of eq. 16, q̈* = J̄ẍ* in eq. 25, the
acceleration-level null-space damping) are those of :mod:`uosc_ros.osc`.

Shapes: k joints, u of them un-actuated, n task rows; ``unactuated`` is a bool (k,) mask.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from uosc_ros.types import Decomposition, TaskTarget


def damped_inverse(m: np.ndarray, rcond: float) -> tuple[np.ndarray, float, bool]:
    """Inverse of symmetric PSD ``m`` with eigenvalues below ``rcond`` × the largest damped.

    Well conditioned: ``np.linalg.inv``. Otherwise eigenvalue e becomes e / (e² + λ²),
    λ² = (ε e_max)² (1 − (e_min / ε e_max)²) once e_min < ε e_max (ε = rcond): continuous
    at the threshold, finite when ``m`` is singular.
    Returns (inverse, condition number e_max/e_min, damped).
    """
    sym = 0.5 * (m + m.T)
    eigval, eigvec = np.linalg.eigh(sym)
    e_min, e_max = eigval[0], eigval[-1]
    condition = e_max / e_min if e_min > 0.0 else np.inf
    if e_max <= 0.0:
        return np.zeros_like(m), np.inf, True
    threshold = rcond * e_max
    if e_min >= threshold:
        return np.linalg.inv(sym), float(condition), False
    lam2 = threshold**2 * (1.0 - (max(e_min, 0.0) / threshold) ** 2)
    e = np.maximum(eigval, 0.0)
    return eigvec @ np.diag(e / (e * e + lam2)) @ eigvec.T, float(condition), True


@dataclass(frozen=True)
class ExplicitTerms:
    """The paper's matrices for one state and actuation, from explicit inverses."""

    S: np.ndarray  # eq. 2, actuated rows of the identity (k−u, k)
    a_inv: np.ndarray  # A⁻¹ (k, k)
    w: np.ndarray  # W = S A⁻¹ Sᵀ, eq. 12 (k−u, k−u)
    w_inv: np.ndarray  # W⁻¹
    sbar_t: np.ndarray  # S̄ᵀ = W⁻¹ S A⁻¹, eq. 4 (k−u, k)
    lam: np.ndarray  # Λ = (J A⁻¹ Jᵀ)⁻¹, eq. 6 (n, n)
    jbar_t: np.ndarray  # J̄ᵀ = Λ J A⁻¹, eq. 7 (n, k)
    jhat: np.ndarray  # Ĵ = J̄ᵀ Sᵀ (n, k−u)
    jhat_pinv: np.ndarray  # Ĵ⁺ = W⁻¹ Ĵᵀ (Ĵ W⁻¹ Ĵᵀ)⁻¹, eq. 13 (k−u, n)
    null_t: np.ndarray  # Nᵀ = I − Ĵ⁺ Ĵ, eq. 14 (k−u, k−u)
    p_a: np.ndarray  # P_a = Sᵀ S̄ᵀ, eq. 20 (k, k)
    lambda_condition: float  # of J A⁻¹ Jᵀ
    task_condition: float  # of Ĵ W⁻¹ Ĵᵀ

    @classmethod
    def of(
        cls, A: np.ndarray, J: np.ndarray, unactuated: np.ndarray, rcond: float = 1e-6
    ) -> ExplicitTerms:
        """Eq. 2–14 for inertia A (k, k), task Jacobian J (n, k) and a fault mask."""
        k, n = A.shape[0], J.shape[0]
        S = np.eye(k)[~np.asarray(unactuated, dtype=bool)]
        a_inv = np.linalg.inv(A)
        w = S @ a_inv @ S.T
        w_inv = np.linalg.inv(w) if w.size else w
        sbar_t = w_inv @ S @ a_inv
        lam, lam_cond, _ = damped_inverse(J @ a_inv @ J.T, rcond)
        jbar_t = lam @ J @ a_inv
        jhat = jbar_t @ S.T
        if S.shape[0]:
            m_inv, task_cond, _ = damped_inverse(jhat @ w_inv @ jhat.T, rcond)
            jhat_pinv = w_inv @ jhat.T @ m_inv
        else:
            task_cond, jhat_pinv = np.inf, np.zeros((0, n))
        null_t = np.eye(S.shape[0]) - jhat_pinv @ jhat
        return cls(
            S=S,
            a_inv=a_inv,
            w=w,
            w_inv=w_inv,
            sbar_t=sbar_t,
            lam=lam,
            jbar_t=jbar_t,
            jhat=jhat,
            jhat_pinv=jhat_pinv,
            null_t=null_t,
            p_a=S.T @ sbar_t,
            lambda_condition=lam_cond,
            task_condition=task_cond,
        )


def task_reference(
    kp: float, kv: float, x: np.ndarray, xd: np.ndarray, target: TaskTarget
) -> np.ndarray:
    """ẍ* = k_p (x_d − x) + k_v (ẋ_d − ẋ) + ẍ_d, eq. 11."""
    return kp * (target.x - x) + kv * (target.xd - xd) + target.xdd


def null_space_acceleration(
    kpj: float, kvj: float, q: np.ndarray, v: np.ndarray, posture: np.ndarray
) -> np.ndarray:
    """q̈₀ = k_pj (q_posture − q) − k_vj q̇, the lower-priority joint-space reference."""
    return kpj * (posture - q) - kvj * v


def bias_torque(terms: ExplicitTerms, h: np.ndarray) -> np.ndarray:
    """Sᵀ S̄ᵀ (b + g): the gravity/Coriolis compensation of eq. 16 (the ``gravity`` mode)."""
    return terms.S.T @ (terms.sbar_t @ h)


def osc_torque(
    terms: ExplicitTerms, A: np.ndarray, h: np.ndarray, x_dd: np.ndarray, q_dd_null: np.ndarray
) -> np.ndarray:
    """Γ of eq. 16, Sᵀ{Ĵ⁺ Λ ẍ* + Nᵀ Γ_a,0 + S̄ᵀ(b + g)}, with Γ_a,0 = S̄ᵀ A q̈₀ (k,)."""
    gamma_0 = terms.sbar_t @ A @ q_dd_null
    gamma_a = terms.jhat_pinv @ terms.lam @ x_dd + terms.null_t @ gamma_0 + terms.sbar_t @ h
    return terms.S.T @ gamma_a


def decompose(
    terms: ExplicitTerms,
    J: np.ndarray,
    h: np.ndarray,
    jdot_qdot: np.ndarray,
    x_dd: np.ndarray,
    tau: np.ndarray,
) -> Decomposition:
    """Eq. 25 for reference ẍ* with q̈* = J̄ẍ*, and the prediction for torque Γ:

    ẍ_a = J SᵀS J̄ ẍ*, ẍ_u1 = J (I − SᵀS) J̄ ẍ*, ẍ_u2 = −J A⁻¹ (I − P_a)(b + g), and
    ẍ = J A⁻¹ (Γ − b − g) + J̇q̇.
    """
    k = J.shape[1]
    sts = terms.S.T @ terms.S
    jbar = terms.jbar_t.T
    x_a = J @ sts @ jbar @ x_dd
    x_u1 = J @ (np.eye(k) - sts) @ jbar @ x_dd
    x_u2 = -J @ terms.a_inv @ (np.eye(k) - terms.p_a) @ h
    predicted = J @ terms.a_inv @ (tau - h) + jdot_qdot
    return Decomposition(x_a, x_u1, x_u2, jdot_qdot, x_a + x_u1 + x_u2 + jdot_qdot, predicted)


def predict_task_acceleration(
    A: np.ndarray, h: np.ndarray, J: np.ndarray, jdot_qdot: np.ndarray, tau: np.ndarray
) -> np.ndarray:
    """ẍ = J A⁻¹ (Γ − b − g) + J̇q̇, the model's task acceleration under torque Γ."""
    return J @ np.linalg.solve(A, tau - h) + jdot_qdot
