"""Delivered-torque fraction α and onset of a failure, from the raw disturbance history.

After a joint i starts to deliver α times its command τ_i, the disturbance of eq. (1) of
``momentum_observer`` is d_i,k = (α − 1) τ_i,k = β τ_i,k. Its running sum
S_k = Σ_{j<k} d_i,j is the momentum the joint did not get (noise ≈ A σ_v / dt, white: the
sum of differenced velocity noise does not grow), so with T_k = Σ_{j<k} τ_i,j and an onset
tick f, over a window of n ticks,

    S_k = γ + b k + β R_k(f),    R_k(f) = T_k − T_f for k ≥ f, 0 before,    k = 0 … n − 1,

where γ and b absorb whatever the joint carried before (a push, a model error). For every
candidate onset f the three coefficients are a linear least-squares fit; the onset is the f
with the smallest squared error (a change-point fit), and α = 1 + β. This uses the whole
history since the onset, so it does not carry the lag of the residual's filters. When the
onset is older than the window, S_k = γ + β T_k (no change point) fits as well — within
``NO_CHANGE_TOLERANCE`` of the change-point fit's squared error — and gives β.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

MIN_PRE_ONSET = 3  # [ticks] before the onset in the window: else γ, b and β are not separable
NO_CHANGE_TOLERANCE = 1.2  # the no-change fit is used when its SSE ≤ this × the change point's


@dataclass(frozen=True)
class FractionEstimate:
    """α [-] (clipped to [0, 1]), the fit's own value, and the onset [ticks before the
    window's last sample; n − 1 when it is older than the window]."""

    fraction: float
    raw: float  # 1 + β unclipped: < 0 lost more than commanded, > 1 got more than commanded
    onset_ago: int
    onset_in_window: bool


def estimate_fraction(disturbance: np.ndarray, command: np.ndarray) -> FractionEstimate:
    """Fit the models of the module docstring to one joint's history.

    :param disturbance: d_i,k [N·m], oldest first (n ≥ MIN_PRE_ONSET + 3,).
    :param command: τ_i,k [N·m] of the same ticks (n,).
    """
    n = disturbance.shape[0]
    s = np.concatenate(([0.0], np.cumsum(disturbance)))[:-1]  # S_k = Σ_{j<k} d_j
    t = np.concatenate(([0.0], np.cumsum(command)))[:-1]
    k = np.arange(n, dtype=float)
    no_change = np.column_stack((np.ones(n), t))
    coef0 = np.linalg.lstsq(no_change, s, rcond=None)[0]
    sse0 = float(np.sum((s - no_change @ coef0) ** 2))
    onsets = np.arange(MIN_PRE_ONSET + 1, n - 2)
    ramp = t[None, :] - t[onsets, None]  # R_k(f), one row per onset f, (m, n)
    ramp[k[None, :] < onsets[:, None]] = 0.0
    # Normal equations of [1, k, R(f)] for every onset at once, then each fit's error.
    cols = (np.ones(n), k)
    gram = np.empty((onsets.size, 3, 3))
    rhs = np.empty((onsets.size, 3))
    for a, col in enumerate(cols):
        for b, other in enumerate(cols):
            gram[:, a, b] = col @ other
        gram[:, a, 2] = gram[:, 2, a] = ramp @ col
        rhs[:, a] = col @ s
    gram[:, 2, 2] = np.einsum('mn,mn->m', ramp, ramp)
    rhs[:, 2] = ramp @ s
    scale = np.maximum(np.abs(gram).max(axis=(1, 2)), 1e-300)
    gram += (1e-12 * scale)[:, None, None] * np.eye(3)
    coef = np.linalg.solve(gram, rhs[:, :, None])[:, :, 0]
    fit = coef[:, 0, None] + coef[:, 1, None] * k[None, :] + coef[:, 2, None] * ramp
    sse = np.einsum('mn,mn->m', s[None, :] - fit, s[None, :] - fit)
    best = int(np.argmin(sse))
    if sse0 <= NO_CHANGE_TOLERANCE * sse[best] + 1e-18 * (1.0 + float(s @ s)):
        raw = 1.0 + float(coef0[1])
        return FractionEstimate(float(np.clip(raw, 0.0, 1.0)), raw, n - 1, False)
    raw = 1.0 + float(coef[best, 2])
    onset = int(onsets[best])
    return FractionEstimate(float(np.clip(raw, 0.0, 1.0)), raw, n - 1 - onset, True)
