"""Compiled kernels (numba) for the small dense algebra of the 1 kHz path.

The arm has k ≈ 7 joints and a 3-row task: every matrix is tiny, so NumPy's per-call
overhead (≈1 µs) would dominate. These kernels are the only implementation of the
equations they carry; ``uosc_ros.osc`` documents the conventions and wraps them.
Compiled on first use and cached on disk (``NUMBA_CACHE_DIR`` overrides where).

The kernels keep the GIL (no ``nogil``): each lasts a few µs, and releasing the GIL on entry
only to take it back on return costs a thread hand-over whenever another Python thread is
waiting for it. Measured with one other thread waking every 0.2 ms: an ``osc`` tick took
p50 145 µs with ``nogil=True`` kernels and 46 µs without.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

# A colcon or pip install may sit in a read-only prefix: cache compiled code per user.
os.environ.setdefault(
    'NUMBA_CACHE_DIR',
    str(Path(os.environ.get('XDG_CACHE_HOME', Path.home() / '.cache')) / 'uosc_ros' / 'numba')
    if os.access(Path.home(), os.W_OK)
    else str(Path(tempfile.gettempdir()) / 'uosc_ros_numba'),
)

import numba  # noqa: E402
import numpy as np  # noqa: E402


@numba.njit(cache=True)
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


@numba.njit(cache=True)
def osc_terms(
    A: np.ndarray,
    J: np.ndarray,
    h: np.ndarray,
    act: np.ndarray,
    una: np.ndarray,
    rcond: float,
    a_inv_jt: np.ndarray,
    a_inv_h: np.ndarray,
    lam: np.ndarray,
    jbar: np.ndarray,
    w_inv: np.ndarray,
    jhat: np.ndarray,
    jhat_pinv: np.ndarray,
    null_proj: np.ndarray,
    task_map: np.ndarray,
    bias_torque: np.ndarray,
    x_u2: np.ndarray,
    m_a: np.ndarray,
    m_u: np.ndarray,
) -> tuple[float, float, bool]:
    """All state-dependent matrices of eq. 4–14 and ẍ_u2 of eq. 25 (see ``uosc_ros.osc``),
    written into the given arrays; returns (cond Λ⁻¹, cond Ĵ W⁻¹ Ĵᵀ, damped).

    A is factorised once (Cholesky) and solved against [Jᵀ | b + g]; W⁻¹ = (S A⁻¹ Sᵀ)⁻¹ is
    the Schur complement A_aa − A_au A_uu⁻¹ A_ua, so no k×k inverse is ever formed.
    """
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


@numba.njit(cache=True)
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


@numba.njit(cache=True)
def all_finite(a: np.ndarray, b: np.ndarray) -> bool:
    """True when every entry of both vectors is finite."""
    for x in a:
        if not np.isfinite(x):
            return False
    for x in b:
        if not np.isfinite(x):
            return False
    return True


@numba.njit(cache=True)
def fill_dynamics(
    m_upper: np.ndarray,
    nle: np.ndarray,
    grav: np.ndarray,
    jac6: np.ndarray,
    v: np.ndarray,
    A: np.ndarray,
    b: np.ndarray,
    g: np.ndarray,
    h: np.ndarray,
    J: np.ndarray,
    xd: np.ndarray,
) -> None:
    """Copy Pinocchio's outputs into a state: A symmetric from CRBA's upper triangle,
    b = nle − g, J = the first n rows of the 6×k frame Jacobian, ẋ = J q̇."""
    k = A.shape[0]
    for i in range(k):
        for j in range(i, k):
            A[i, j] = m_upper[i, j]
            A[j, i] = m_upper[i, j]
        h[i] = nle[i]
        g[i] = grav[i]
        b[i] = nle[i] - grav[i]
    n = J.shape[0]
    for r in range(n):
        s = 0.0
        for c in range(k):
            J[r, c] = jac6[r, c]
            s += jac6[r, c] * v[c]
        xd[r] = s


@numba.njit(cache=True)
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


@numba.njit(cache=True)
def task_qp_build(
    m_a: np.ndarray,
    m_u: np.ndarray,
    sqrt_h_a: np.ndarray,
    sqrt_h_u: np.ndarray,
    r_a: np.ndarray,
    x_u2: np.ndarray,
    task_map: np.ndarray,
    tau0: np.ndarray,
    lower_eff: np.ndarray,
    upper_eff: np.ndarray,
    box_lb: np.ndarray,
    box_ub: np.ndarray,
    B: np.ndarray,
    d: np.ndarray,
    P: np.ndarray,
    q: np.ndarray,
    C: np.ndarray,
    lo: np.ndarray,
    up: np.ndarray,
    x_free: np.ndarray,
) -> tuple[float, bool]:
    """Fill the QP of eq. 28–31 (see ``uosc_ros.qp``) and test its unconstrained minimiser.

    ρ = Bẍ′ + d with B = [√H_a M_a; √H_u M_u], d = [−√H_a r_a; √H_u ẍ_u2]; P = BᵀB, q = Bᵀd.
    Rows: lo ≤ C ẍ′ ≤ up with C = T, lo/up = limits − τ₀. Returns (c = ½‖d‖², feasible):
    ``feasible`` is True when x_free = −P⁻¹q satisfies every row and the box, in which case
    it is the exact optimum of the convex QP (all multipliers zero).
    """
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


@numba.njit(cache=True)
def references(
    kp: float,
    kv: float,
    x: np.ndarray,
    xd: np.ndarray,
    x_des: np.ndarray,
    xd_des: np.ndarray,
    xdd_des: np.ndarray,
    kpj: float,
    kvj: float,
    q: np.ndarray,
    v: np.ndarray,
    posture: np.ndarray,
    x_dd_ref: np.ndarray,
    q_dd_null: np.ndarray,
) -> None:
    """ẍ* = k_p (x_d − x) + k_v (ẋ_d − ẋ) + ẍ_d (eq. 11) and q̈₀ = k_pj (q_p − q) − k_vj q̇."""
    for i in range(x_dd_ref.shape[0]):
        x_dd_ref[i] = kp * (x_des[i] - x[i]) + kv * (xd_des[i] - xd[i]) + xdd_des[i]
    for i in range(q.shape[0]):
        q_dd_null[i] = kpj * (posture[i] - q[i]) - kvj * v[i]


@numba.njit(cache=True)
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


@numba.njit(cache=True)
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


@numba.njit(cache=True)
def clip_torque(
    raw: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    unactuated: np.ndarray,
    tau: np.ndarray,
) -> tuple[bool, bool]:
    """tau = clip(raw, lower, upper), exactly 0 on un-actuated joints.

    Returns (finite, saturated); when ``raw`` is not finite ``tau`` is left for the caller.
    """
    for i in range(raw.shape[0]):
        if not np.isfinite(raw[i]):
            return False, False
    saturated = False
    for i in range(raw.shape[0]):
        value = raw[i]
        if value > upper[i]:
            value = upper[i]
            saturated = True
        elif value < lower[i]:
            value = lower[i]
            saturated = True
        tau[i] = 0.0 if unactuated[i] else value
    return True, saturated


@numba.njit(cache=True)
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


@numba.njit(cache=True)
def ramp_torque(
    target: np.ndarray,
    last: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    unactuated: np.ndarray,
    ramping: bool,
    max_step: float,
    out: np.ndarray,
) -> tuple[bool, bool]:
    """The supervisor's transition ramp and final guard (``ControllerSupervisor._finish``).

    out = clip(target) (zero if ``target`` is not finite); while ``ramping`` it moves from
    ``last`` by at most ``max_step`` per entry, and the ramp ends once every entry is within
    ``max_step``; then exactly 0 on un-actuated joints, clipped again; ``last`` = out.
    Returns (ramping, out differs from target in some entry).
    """
    n = target.shape[0]
    finite = True
    for i in range(n):
        if not np.isfinite(target[i]):
            finite = False
    for i in range(n):
        value = target[i] if finite else 0.0
        if value < lower[i]:
            value = lower[i]
        if value > upper[i]:
            value = upper[i]
        out[i] = value
    if ramping:
        caught_up = True
        for i in range(n):
            if not abs(out[i] - last[i]) <= max_step:
                caught_up = False
        if caught_up:
            ramping = False
        else:
            for i in range(n):
                delta = out[i] - last[i]
                if delta < -max_step:
                    delta = -max_step
                if delta > max_step:
                    delta = max_step
                out[i] = last[i] + delta
    for i in range(n):
        if unactuated[i]:
            out[i] = 0.0
    finite = True
    for i in range(n):
        if not np.isfinite(out[i]):
            finite = False
    changed = False
    for i in range(n):
        value = out[i] if finite else 0.0
        if value < lower[i]:
            value = lower[i]
        if value > upper[i]:
            value = upper[i]
        out[i] = value
        last[i] = value
        if value != target[i]:
            changed = True
    return ramping, changed


@numba.njit(cache=True)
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


@numba.njit(cache=True)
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


@numba.njit(cache=True)
def plan_reference(
    t: float,
    t0: float,
    dt: float,
    plan_q: np.ndarray,
    plan_v: np.ndarray,
    plan_a: np.ndarray,
    q: np.ndarray,
    v: np.ndarray,
    kp: float,
    kd: float,
    ref_q: np.ndarray,
    ref_v: np.ndarray,
    ref_a: np.ndarray,
    q_dd_null: np.ndarray,
) -> None:
    """A joint plan sampled at t (``fault_plan.JointPlan``) and the posture task tracking it.

    (q_k, q̇_k) linear between knots, q̈_k held over a step; before t0 the first knot, after
    the last the final posture at rest. q̈₀ = q̈_k + k_p(q_k − q) + k_d(q̇_k − q̇).
    """
    n = plan_a.shape[0]
    s = (t - t0) / dt
    if s >= n:
        for j in range(q.shape[0]):
            ref_q[j] = plan_q[n, j]
            ref_v[j] = 0.0
            ref_a[j] = 0.0
    else:
        if s < 0.0:
            s = 0.0
        i = int(s)
        f = s - i
        for j in range(q.shape[0]):
            ref_q[j] = (1.0 - f) * plan_q[i, j] + f * plan_q[i + 1, j]
            ref_v[j] = (1.0 - f) * plan_v[i, j] + f * plan_v[i + 1, j]
            ref_a[j] = plan_a[i, j]
    for j in range(q.shape[0]):
        q_dd_null[j] = ref_a[j] + kp * (ref_q[j] - q[j]) + kd * (ref_v[j] - v[j])
