"""Compiled kernels of eq. 4–16 and 25 (see :mod:`uosc_ros.osc` for the conventions).

The readable specification of every quantity here is :mod:`uosc_ros.osc.spec`; these
compute the same by factorisations: A is factorised once (Cholesky) and solved against
[Jᵀ | b + g], and W⁻¹ = (S A⁻¹ Sᵀ)⁻¹ is the Schur complement A_aa − A_au A_uu⁻¹ A_ua, so no
k×k inverse is ever formed. Grouped arguments are plain tuples of arrays (numba unboxes
them as fast as separate arguments), unpacked by name at the top of each kernel.
"""

from __future__ import annotations

import numpy as np

from uosc_ros.jit import kernel

K, N = 7, 3  # sizes of the warm-up examples (the types, not the sizes, select the code)


def _terms_example() -> tuple[object, ...]:
    inputs = (np.eye(K), np.eye(N, K), np.zeros(K), np.arange(K - 1), np.array([K - 1]))
    na = K - 1
    out = (
        np.zeros((K, N)), np.zeros(K), np.zeros((N, N)), np.zeros((K, N)), np.zeros((na, na)),
        np.zeros((N, na)), np.zeros((na, N)), np.zeros((na, na)), np.zeros((K, N)), np.zeros(K),
        np.zeros(N), np.zeros((N, N)), np.zeros((N, N)),
    )  # fmt: skip
    return inputs, 1e-6, out


@kernel(example=lambda: (np.eye(N), 1e-6))
def damped_spd_inverse(m: np.ndarray, rcond: float) -> tuple[np.ndarray, float, bool]:
    """Inverse of symmetric PSD ``m`` damped below ``rcond`` × its largest eigenvalue.

    Eigenvalue e becomes e / (e² + λ²), λ² = (ε e_max)² (1 − (e_min / ε e_max)²) once
    e_min < ε e_max: continuous at the threshold, finite when ``m`` is singular.
    Returns (inverse, condition number, damped).
    """
    n = m.shape[0]
    sym = 0.5 * (m + m.T)
    if not np.all(np.isfinite(sym)):
        return np.zeros((n, n)), np.inf, True
    eigval, eigvec = np.linalg.eigh(sym)
    e_max = eigval[-1]
    e_min = eigval[0]
    condition = e_max / e_min if e_min > 0.0 else np.inf
    if e_max <= 0.0:
        return np.zeros((n, n)), np.inf, True
    threshold = rcond * e_max
    scaled = np.empty(n)
    damped = e_min < threshold
    if not damped:
        for i in range(n):
            scaled[i] = 1.0 / eigval[i]
    else:
        ratio = max(e_min, 0.0) / threshold
        lam2 = threshold * threshold * (1.0 - ratio * ratio)
        for i in range(n):
            e = max(eigval[i], 0.0)
            scaled[i] = e / (e * e + lam2)
    inv = (eigvec * scaled) @ eigvec.T
    return inv, condition, damped


@kernel(example=_terms_example)
def osc_terms(
    inputs: tuple[np.ndarray, ...], rcond: float, out: tuple[np.ndarray, ...]
) -> tuple[float, float, bool]:
    """All state-dependent matrices of eq. 4–14 and ẍ_u2 of eq. 25, written into ``out``.

    ``inputs`` = (A, J, b + g, actuated indices, un-actuated indices); ``out`` = the arrays
    of :class:`uosc_ros.osc.terms.OscTerms` in field order (A⁻¹Jᵀ, A⁻¹(b + g), Λ, J̄, W⁻¹,
    Ĵ, Ĵ⁺, Nᵀ, SᵀĴ⁺Λ, SᵀS̄ᵀ(b + g), ẍ_u2, M_a, M_u). Returns (cond Λ⁻¹, cond Ĵ W⁻¹ Ĵᵀ, damped).
    """
    A, J, h, act, una = inputs
    (a_inv_jt, a_inv_h, lam, jbar, w_inv, jhat, jhat_pinv, null_proj, task_map, bias_torque,
     x_u2, m_a, m_u) = out  # fmt: skip
    k = A.shape[0]
    n = J.shape[0]
    na = act.shape[0]
    nu = una.shape[0]
    chol = np.linalg.cholesky(A)
    # Forward and back substitution with the lower-triangular factor, columns [Jᵀ | h].
    y = np.empty((k, n + 1))
    for i in range(k):
        for c in range(n + 1):
            s = J[c, i] if c < n else h[i]
            for j in range(i):
                s -= chol[i, j] * y[j, c]
            y[i, c] = s / chol[i, i]
    for i in range(k - 1, -1, -1):
        for c in range(n + 1):
            s = y[i, c]
            for j in range(i + 1, k):
                s -= chol[j, i] * (a_inv_jt[j, c] if c < n else a_inv_h[j])
            if c < n:
                a_inv_jt[i, c] = s / chol[i, i]
            else:
                a_inv_h[i] = s / chol[i, i]
    lam_inv = J @ a_inv_jt
    lam_new, lam_cond, lam_damped = damped_spd_inverse(lam_inv, rcond)
    lam[:, :] = lam_new
    jbar[:, :] = a_inv_jt @ lam
    # W⁻¹ as a Schur complement (eq. 12).
    for i in range(na):
        for j in range(na):
            w_inv[i, j] = A[act[i], act[j]]
    if nu > 0:
        a_au = np.empty((na, nu))
        a_uu = np.empty((nu, nu))
        for i in range(na):
            for j in range(nu):
                a_au[i, j] = A[act[i], una[j]]
        for i in range(nu):
            for j in range(nu):
                a_uu[i, j] = A[una[i], una[j]]
        w_inv -= a_au @ np.linalg.solve(a_uu, a_au.T)
    task_map[:, :] = 0.0
    bias_torque[:] = 0.0
    a_inv_jt_act = np.empty((na, n))
    for i in range(na):
        a_inv_jt_act[i] = a_inv_jt[act[i]]
    jhat[:, :] = lam @ a_inv_jt_act.T  # Ĵ = Λ J A⁻¹ Sᵀ
    task_cond = np.inf
    task_damped = True
    if na > 0:
        m = jhat @ w_inv @ jhat.T
        m_inv, task_cond, task_damped = damped_spd_inverse(m, rcond)
        jhat_pinv[:, :] = w_inv @ jhat.T @ m_inv  # eq. 13
        null_proj[:, :] = np.eye(na) - jhat_pinv @ jhat  # eq. 14
        tm = jhat_pinv @ lam
        a_inv_h_act = np.empty(na)
        for i in range(na):
            a_inv_h_act[i] = a_inv_h[act[i]]
        sbar_h = w_inv @ a_inv_h_act  # S̄ᵀ(b + g), eq. 4
        for i in range(na):
            task_map[act[i]] = tm[i]
            bias_torque[act[i]] = sbar_h[i]
    # ẍ_u2 = −J A⁻¹ (I − P_a)(b + g), with P_a (b + g) = Sᵀ S̄ᵀ (b + g).
    x_u2[:] = -(a_inv_jt.T @ (h - bias_torque))
    m_a[:, :] = 0.0
    m_u[:, :] = 0.0
    for i in range(na):
        m_a += np.outer(J[:, act[i]], jbar[act[i]])
    for i in range(nu):
        m_u += np.outer(J[:, una[i]], jbar[una[i]])
    return lam_cond, task_cond, lam_damped or task_damped


@kernel(example=lambda: (np.eye(K - 1), np.eye(K - 1), np.arange(K - 1), np.zeros(K), K))
def null_space_torque(
    null_proj: np.ndarray, w_inv: np.ndarray, act: np.ndarray, q_dd_null: np.ndarray, k: int
) -> np.ndarray:
    """Sᵀ Nᵀ Γ_a,0 with Γ_a,0 = S̄ᵀ A q̈₀ = W⁻¹ q̈₀[actuated] (k,)."""
    na = act.shape[0]
    out = np.zeros(k)
    if na == 0:
        return out
    qa = np.empty(na)
    for i in range(na):
        qa[i] = q_dd_null[act[i]]
    ta = null_proj @ (w_inv @ qa)
    for i in range(na):
        out[act[i]] = ta[i]
    return out


def _task_accelerations_example() -> tuple[object, ...]:
    three, seven = np.zeros(N), np.zeros(K)
    gains = (np.full(6, 400.0), np.full(6, 40.0), 0.0, 40.0)
    return gains, (three, three, seven, seven), (three, three, three), seven, (three, seven)


@kernel(example=_task_accelerations_example)
def task_accelerations(
    gains: tuple[np.ndarray, np.ndarray, float, float],
    measured: tuple[np.ndarray, ...],
    target: tuple[np.ndarray, ...],
    posture: np.ndarray,
    out: tuple[np.ndarray, np.ndarray],
) -> None:
    """ẍ* = k_p (x_d − x) + k_v (ẋ_d − ẋ) + ẍ_d (eq. 11) and q̈₀ = k_pj (q_p − q) − k_vj q̇.

    ``gains`` = (k_p per row, k_v per row, k_pj, k_vj) (the rows' gain arrays may be longer
    than the task: the first n entries are used), ``measured`` = (x, ẋ, q, q̇), ``target`` =
    (x_d, ẋ_d, ẍ_d), ``out`` = (ẍ*, q̈₀).
    """
    kp, kv, kpj, kvj = gains
    x, xd, q, v = measured
    x_des, xd_des, xdd_des = target
    x_dd_ref, q_dd_null = out
    for i in range(x_dd_ref.shape[0]):
        x_dd_ref[i] = kp[i] * (x_des[i] - x[i]) + kv[i] * (xd_des[i] - xd[i]) + xdd_des[i]
    for i in range(q.shape[0]):
        q_dd_null[i] = kpj * (posture[i] - q[i]) - kvj * v[i]


def _torque_example() -> tuple[object, ...]:
    return (np.zeros((K, N)), np.eye(K - 1), np.eye(K - 1), np.arange(K - 1), np.zeros(K),
            np.zeros(N), np.zeros(K), np.zeros(K))  # fmt: skip


@kernel(example=_torque_example)
def osc_torque(
    task_map: np.ndarray,
    null_proj: np.ndarray,
    w_inv: np.ndarray,
    act: np.ndarray,
    bias_torque: np.ndarray,
    x_dd: np.ndarray,
    q_dd_null: np.ndarray,
    tau: np.ndarray,
) -> None:
    """Γ of eq. 16: Sᵀ{Ĵ⁺Λ ẍ + Nᵀ W⁻¹ q̈₀[act] + S̄ᵀ(b + g)} written into ``tau``."""
    k = tau.shape[0]
    na = act.shape[0]
    for i in range(k):
        s = bias_torque[i]
        for j in range(x_dd.shape[0]):
            s += task_map[i, j] * x_dd[j]
        tau[i] = s
    if na == 0:
        return
    w_q = np.empty(na)
    for i in range(na):
        s = 0.0
        for j in range(na):
            s += w_inv[i, j] * q_dd_null[act[j]]
        w_q[i] = s
    for i in range(na):
        s = 0.0
        for j in range(na):
            s += null_proj[i, j] * w_q[j]
        tau[act[i]] += s


def _decompose_example() -> tuple[object, ...]:
    return (np.zeros((N, N)), np.zeros((N, N)), np.zeros(N), np.zeros(N), np.zeros((K, N)),
            np.zeros(K), np.zeros(N), np.zeros(K), np.zeros((6, N)))  # fmt: skip


@kernel(example=_decompose_example)
def decompose(
    m_a: np.ndarray,
    m_u: np.ndarray,
    x_u2: np.ndarray,
    jdot_qdot: np.ndarray,
    a_inv_jt: np.ndarray,
    h: np.ndarray,
    x_dd: np.ndarray,
    tau: np.ndarray,
    out: np.ndarray,
) -> None:
    """Rows of ``out``: ẍ_a, ẍ_u1, ẍ_u2, J̇q̇, their sum (eq. 25), and J A⁻¹(Γ − h) + J̇q̇."""
    n = x_dd.shape[0]
    k = tau.shape[0]
    for i in range(n):
        xa = 0.0
        xu1 = 0.0
        for j in range(n):
            xa += m_a[i, j] * x_dd[j]
            xu1 += m_u[i, j] * x_dd[j]
        pred = jdot_qdot[i]
        for j in range(k):
            pred += a_inv_jt[j, i] * (tau[j] - h[j])
        out[0, i] = xa
        out[1, i] = xu1
        out[2, i] = x_u2[i]
        out[3, i] = jdot_qdot[i]
        out[4, i] = xa + xu1 + x_u2[i] + jdot_qdot[i]
        out[5, i] = pred
