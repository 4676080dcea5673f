"""Compiled kernels (numba) of the isolation: the per-tick thresholds and evidence, and the
least squares of rules 2–5 — the only implementation of the equations of
``uosc_ros.detection.isolation`` (see there for the math). The weighted normal equations of
a hand force are shared with the steady hand load's kernels (``load_kernels``).

Everything is k ≈ 7 joints and 3 × 3 normal equations, where NumPy's per-call overhead would
dominate (≈ 90 µs per tick with a push at the hand in NumPy, a few µs here).
"""

from __future__ import annotations

import numpy as np

from uosc_ros.jit import kernel

QUIET, EXTERNAL_FORCE, JOINT_FAILURE, FAILURE_AND_FORCE, UNEXPLAINED = range(5)
RIDGE = 1e-12  # keeps the normal equations solvable when J loses rank
K = 7  # joints of the warm-up examples (the types, not the sizes, select the code)


def _screen_example() -> tuple[object, ...]:
    z, lower, upper = np.zeros(K), np.full(K, -1.0), np.full(K, 1.0)
    flags = np.zeros(K, dtype=np.bool_)
    signals = (z, z.copy(), np.eye(K), z.copy(), z.copy())
    thresholds = (np.full(K, 0.4), 0.1, 0.05, 0.1)
    return signals, thresholds, (lower, upper, np.ones(K)), (flags, flags.copy()), (
        np.zeros(K), flags.copy())  # fmt: skip


def isolate_example() -> tuple[object, ...]:
    z = np.zeros(K)
    z[0] = 2.0
    jac = np.arange(3.0 * K).reshape(3, K) / K
    evidence = np.ones(K, dtype=np.bool_)
    c = np.full(K, -5.0)
    margins = (0.1, 0.5, 0.5, 0.2, 0.2, 5.0)
    return z, c, np.ones(K), jac, evidence, 36.0, margins, np.zeros(K), np.zeros(3)


@kernel(example=_screen_example)
def screen(
    signals: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray],
    thresholds: tuple[np.ndarray, float, float, float],
    bounds: tuple[np.ndarray, np.ndarray, np.ndarray],
    flags: tuple[np.ndarray, np.ndarray],
    out: tuple[np.ndarray, np.ndarray],
) -> bool:
    """Thresholds θ (written), the blocked joints (updated) and the evidence rows (written);
    whether an evidence row is over its threshold.

    θ_i = noise ‖A_i,:‖ + floor_i + relative |c_i| + viscous |v_i|; a joint is blocked on a
    stop (outside [lower, upper]) and stays so until its |z_i| ≤ θ_i; all are blocked while
    one is faster than its ``speed``; evidence = not excluded (latched, announced), not
    blocked.

    :param signals: z, c [N·m] (k,), inertia A (k, k), q [rad], v [rad/s] (k,).
    :param thresholds: floor [N·m] (k,), noise = κ σ_v G [1/s · rad/s], relative [-],
        viscous [N·m·s/rad].
    :param bounds: lower, upper [rad] (limits with the margin), speed [rad/s] (k,).
    :param flags: excluded (read), blocked (updated), bool (k,).
    :param out: theta [N·m] (k,), evidence bool (k,), written.
    """
    z, c, inertia, q, v = signals
    floor, noise, relative, viscous = thresholds
    lower, upper, speed = bounds
    excluded, blocked = flags
    theta, evidence = out
    k = z.shape[0]
    fast = False
    for i in range(k):
        if abs(v[i]) > speed[i]:
            fast = True
    any_over = False
    for i in range(k):
        row = 0.0
        for j in range(k):
            row += inertia[i, j] * inertia[i, j]
        theta[i] = np.sqrt(row) * noise + floor[i] + relative * abs(c[i]) + viscous * abs(v[i])
        outside = abs(z[i]) > theta[i]
        blocked[i] = (blocked[i] and outside) or q[i] <= lower[i] or q[i] >= upper[i] or fast
        evidence[i] = not (excluded[i] or blocked[i])
        any_over = any_over or (evidence[i] and outside)
    return any_over


@kernel(example=lambda: (np.eye(3), np.ones(3), np.zeros(3)))
def solve3(m: np.ndarray, b: np.ndarray, out: np.ndarray) -> bool:
    """Solve the symmetric positive definite 3 × 3 system m x = b by Cholesky; False if not
    positive definite."""
    l00 = m[0, 0]
    if l00 <= 0.0:
        return False
    l00 = np.sqrt(l00)
    l10 = m[1, 0] / l00
    l20 = m[2, 0] / l00
    d11 = m[1, 1] - l10 * l10
    if d11 <= 0.0:
        return False
    l11 = np.sqrt(d11)
    l21 = (m[2, 1] - l20 * l10) / l11
    d22 = m[2, 2] - l20 * l20 - l21 * l21
    if d22 <= 0.0:
        return False
    l22 = np.sqrt(d22)
    y0 = b[0] / l00
    y1 = (b[1] - l10 * y0) / l11
    y2 = (b[2] - l20 * y0 - l21 * y1) / l22
    out[2] = y2 / l22
    out[1] = (y1 - l21 * out[2]) / l11
    out[0] = (y0 - l10 * out[1] - l20 * out[2]) / l00
    return True


@kernel(example=lambda: (np.eye(3), np.full(3, 40.0), 36.0, np.zeros(3)))
def bounded_force(gram: np.ndarray, rhs: np.ndarray, max_force: float, out: np.ndarray) -> None:
    """The least-squares hand force of the normal equations gram F = rhs within the ball
    |F| ≤ ``max_force`` [N]: the unconstrained solution where it lies inside, else the
    ridge solution (gram + μ I) F = rhs whose norm is ``max_force`` (|F(μ)| decreases in
    μ; bisection on μ ∈ [0, |rhs| / max_force], where |F| ≤ |rhs| / μ). Where the evidence
    rows barely see one direction of a force, the unconstrained fit swings far along it
    from tick to tick; whether some push that could happen explains z is this fit's
    question."""
    solve3(gram, rhs, out)
    norm = np.sqrt(out[0] * out[0] + out[1] * out[1] + out[2] * out[2])
    if norm <= max_force:
        return
    shifted = gram.copy()
    lo, hi = 0.0, np.sqrt(rhs[0] * rhs[0] + rhs[1] * rhs[1] + rhs[2] * rhs[2]) / max_force
    for _ in range(50):  # relative width 1e-15 of the bracket
        mu = 0.5 * (lo + hi)
        for a in range(3):
            shifted[a, a] = gram[a, a] + mu
        solve3(shifted, rhs, out)
        if out[0] * out[0] + out[1] * out[1] + out[2] * out[2] > max_force * max_force:
            lo = mu
        else:
            hi = mu
    for a in range(3):
        shifted[a, a] = gram[a, a] + hi
    solve3(shifted, rhs, out)


def _normal_example() -> tuple[object, ...]:
    z, _, theta, jac, _ = isolate_example()[:5]
    rows = np.arange(K)  # every row evidence
    return z, theta, jac, rows, (np.empty(K), np.empty((3, K)), np.zeros((3, 3)), np.zeros(3))


@kernel(example=_normal_example)
def normal_equations(
    z: np.ndarray,
    theta: np.ndarray,
    jac: np.ndarray,
    rows: np.ndarray,
    out: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
) -> None:
    """The weighted least squares of a hand force F on the rows ``rows``: each row scaled by
    1/θ_i, ζ = z/θ and W Jᵀ written to ``out[0]``, ``out[1]``; the normal equations
    (J W² Jᵀ + ridge) F = J W ζ added into ``out[2]`` (gram) and ``out[3]`` (rhs), which
    the caller zeroes."""
    zr, jw, gram, rhs = out
    n = rows.size
    for col in range(n):
        i = rows[col]
        zr[col] = z[i] / theta[i]
        for a in range(3):
            jw[a, col] = jac[a, i] / theta[i]
    for a in range(3):
        for col in range(n):
            rhs[a] += jw[a, col] * zr[col]
            for b in range(3):
                gram[a, b] += jw[a, col] * jw[b, col]
        gram[a, a] += RIDGE


@kernel(example=lambda: (-1.0, 2.0, 0.4, 0.2))
def _lost_torque(missing: float, command: float, theta: float, overload: float) -> bool:
    return missing * command < 0.0 and abs(missing) <= (1.0 + overload) * abs(command) + theta


@kernel(example=isolate_example)
def isolate(
    z: np.ndarray,
    c: np.ndarray,
    theta: np.ndarray,
    jac: np.ndarray,
    evidence: np.ndarray,
    max_force: float,
    margins: tuple[float, float, float, float, float, float],
    lead: np.ndarray,
    force_out: np.ndarray,
) -> tuple[int, int, float]:
    """Rules 2–5 for a tick with at least one evidence row over its threshold.

    Rule 2 against a push that fits too is a sequential test: joint i's lead over the push,
    L_i ← max(0, L_i + (misfit_F − misfit_i) − isolation_margin) over consecutive ticks
    naming it (``lead``, (k,), updated; the other joints' set to 0), must exceed
    ``isolation_lead`` before the failure is preferred: a difference that noise keeps
    flipping around the margin gathers no lead, a failure that fits better tick after tick
    does within ticks.

    Rule 4 leaves a row out of the force fit: it needs more than ``min_evidence_rows``
    rows, so that the force is fitted on at least that many, as every other rule's is (on
    four rows a 3-component force explains almost any residual).

    :param margins: isolation_margin, isolation_lead, combined_margin, min_separation,
        overload, min_evidence_rows (``DetectionConfig``).
    :returns: (pattern code, joint or −1, missing torque [N·m]); the force [N] in
        ``force_out`` (zero unless the pattern has one).
    """
    isolation_margin, isolation_lead, combined_margin, min_separation, overload, min_rows = margins
    k = z.shape[0]
    rows = np.flatnonzero(evidence)
    n = rows.size
    zr = np.empty(n)
    jw = np.empty((3, n))
    gram = np.zeros((3, 3))
    rhs = np.zeros(3)
    normal_equations(z, theta, jac, rows, (zr, jw, gram, rhs))
    force = np.zeros(3)
    bounded_force(gram, rhs, max_force, force)
    misfit = 0.0
    for col in range(n):
        misfit = max(misfit, abs(zr[col] - (jw[0, col] * force[0] + jw[1, col] * force[1]
                                            + jw[2, col] * force[2])))  # fmt: skip
    push = misfit <= 1.0
    # 2. One joint alone over its threshold, with the signature of lost torque.
    over = -1
    count = 0
    for i in range(k):
        if evidence[i] and abs(z[i]) > theta[i]:
            over = i
            count += 1
    named = -1
    if count == 1 and _lost_torque(z[over], c[over], theta[over], overload):
        named = over
    for i in range(k):
        if i != named:
            lead[i] = 0.0
    if named >= 0:
        misfit_i = 0.0
        for col in range(n):
            if rows[col] != over:
                misfit_i = max(misfit_i, abs(zr[col]))
        if push:
            lead[over] = max(lead[over] + misfit - misfit_i - isolation_margin, 0.0)
        if not push or lead[over] > isolation_lead:
            force_out[:] = 0.0
            return JOINT_FAILURE, over, z[over]
    # 4. A force and joint i: row i left out of the normal equations (rank-one downdate).
    best_joint, best_misfit, best_missing = -1, np.inf, 0.0
    best_force = np.zeros(3)
    if n > min_rows:
        m_inv_j = np.empty(3)
        gram_i = np.empty((3, 3))
        rhs_i = np.empty(3)
        force_i = np.empty(3)
        j = np.empty(3)
        for col in range(n):
            j[:] = jw[:, col]
            if not solve3(gram, j, m_inv_j):
                continue
            leverage = j[0] * m_inv_j[0] + j[1] * m_inv_j[1] + j[2] * m_inv_j[2]
            if np.sqrt(max(1.0 - leverage, 0.0)) < min_separation:
                continue
            for a in range(3):
                rhs_i[a] = rhs[a] - j[a] * zr[col]
                for b in range(3):
                    gram_i[a, b] = gram[a, b] - j[a] * j[b]
            if not solve3(gram_i, rhs_i, force_i):
                continue
            misfit_i = 0.0
            for other in range(n):
                if other != col:
                    fitted = jw[0, other] * force_i[0] + jw[1, other] * force_i[1]
                    fitted += jw[2, other] * force_i[2]
                    misfit_i = max(misfit_i, abs(zr[other] - fitted))
            if misfit_i > 1.0 or misfit_i >= best_misfit:
                continue
            i = rows[col]
            missing = zr[col] - (j[0] * force_i[0] + j[1] * force_i[1] + j[2] * force_i[2])
            missing *= theta[i]
            if (
                abs(missing) > theta[i]
                and np.sqrt(np.sum(force_i * force_i)) <= max_force
                and _lost_torque(missing, c[i], theta[i], overload)
            ):
                best_joint, best_misfit, best_missing = i, misfit_i, missing
                best_force[:] = force_i
    if best_joint >= 0 and (not push or misfit - best_misfit > combined_margin):
        force_out[:] = best_force
        return FAILURE_AND_FORCE, best_joint, best_missing
    if push:
        force_out[:] = force
        return EXTERNAL_FORCE, -1, 0.0
    force_out[:] = 0.0
    return UNEXPLAINED, -1, 0.0
