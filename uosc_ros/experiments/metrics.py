"""Figures of merit of one run, the numbers set beside the paper's.

- Position error e = x − x_d over the window t_f ≤ t ≤ t_f + 1.3 s after the failure (the
  paper's "t = 0–1.3 s"): RMS and peak per axis, and the RMS of ‖e‖ (our reading of the
  paper's "rms of the average control error").
- Prediction residual r_k = ‖ẍ_meas,k − ẍ_pred,k‖ of the model's prediction (eq. 25 /
  J A⁻¹(Γ − b − g) + J̇q̇) after the failure, on the ticks where it is meant to hold: no
  joint at a position stop (at k or k+1, and only before the first stop) and no external
  push. Relative: r_k / max(‖ẍ_meas,k‖, ``ACC_FLOOR``).
- Torque peak per joint against its limit, joints that reached a position limit (first
  time), QP cost (eq. 28) statistics, and the share of ticks with a fallback status.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from uosc_ros.experiments.runner import RunLog

ACC_FLOOR = 1e-2  # [m/s²] floor of the relative residual's denominator
AXES = ('x', 'y', 'z')


@dataclass
class ResidualStats:
    """Statistics of a prediction residual [m/s²] and its relative size [-]."""

    ticks: int
    median: float
    p99: float
    max: float
    rel_median: float
    rel_p99: float
    rel_max: float


@dataclass
class RunMetrics:
    """The table row of one run (lengths [m], accelerations [m/s²], torques [N·m])."""

    name: str
    window: tuple[float, float]  # [s]
    rms: np.ndarray  # per axis (3,)
    peak: np.ndarray  # per axis (3,)
    rms_norm: float
    peak_norm: float
    t_peak: float  # [s] time of the peak of ‖e‖
    final_error: float  # ‖e‖ at the end of the run
    error_rises_then_falls: bool  # peak inside the window and ‖e‖ at its end below half of it
    residual: ResidualStats | None  # prediction J A⁻¹(Γ − h) + J̇q̇ vs measured
    residual_eq25: ResidualStats | None  # ẍ_a + ẍ_u1 + ẍ_u2 + J̇q̇ vs measured
    residual_swing: ResidualStats | None  # ẍ_u2 + J̇q̇ vs measured (Fig. 2)
    torque_peak: np.ndarray  # max |Γ| per joint (k,)
    torque_limit: np.ndarray  # (k,)
    limit_first: dict[str, float] = field(default_factory=dict)  # joint → first contact [s]
    cost_mean: float = 0.0
    cost_median: float = 0.0
    cost_max: float = 0.0
    fallback_share: float = 0.0
    saturated_share: float = 0.0
    status_counts: dict[str, int] = field(default_factory=dict)


def residual_stats(
    measured: np.ndarray, predicted: np.ndarray, mask: np.ndarray
) -> ResidualStats | None:
    """Norm of measured − predicted on the ticks in ``mask`` (None when there are none)."""
    if not np.any(mask):
        return None
    r = np.linalg.norm(measured[mask] - predicted[mask], axis=1)
    rel = r / np.maximum(np.linalg.norm(measured[mask], axis=1), ACC_FLOOR)
    return ResidualStats(
        ticks=int(mask.sum()),
        median=float(np.median(r)),
        p99=float(np.percentile(r, 99)),
        max=float(r.max()),
        rel_median=float(np.median(rel)),
        rel_p99=float(np.percentile(rel, 99)),
        rel_max=float(rel.max()),
    )


def prediction_mask(log: RunLog) -> np.ndarray:
    """Ticks after the failure, before the first joint-limit contact, with no push."""
    t_fail = log.t_fail if log.t_fail is not None else 0.0
    mask = log.t >= t_fail - 0.5 * log.dt
    contact = log.limits.any(axis=1)
    if contact.any():
        first = int(np.argmax(contact))
        mask[max(first - 1, 0) :] = False
    pushed = np.any(log.force != 0.0, axis=1)
    mask &= ~pushed
    return mask


def compute(log: RunLog, window: float = 1.3) -> RunMetrics:
    """All metrics of one run; the window starts at the failure (or t = 0)."""
    t0 = log.t_fail if log.t_fail is not None else 0.0
    t1 = t0 + window
    in_window = (log.t >= t0 - 0.5 * log.dt) & (log.t <= t1 + 0.5 * log.dt)
    if not in_window.any():  # the run ended before the failure: use all of it
        in_window[:] = True
    err = log.x - log.x_des
    e_w = err[in_window]
    norm_w = np.linalg.norm(e_w, axis=1)
    i_peak = int(np.argmax(norm_w))
    norm_all = np.linalg.norm(err, axis=1)
    mask = prediction_mask(log)
    swing_pred = log.x_u2 + log.jdot_qdot
    contact = np.asarray(log.limits.any(axis=0))
    limit_first = {
        j: float(log.t[int(np.argmax(log.limits[:, i]))])
        for i, j in enumerate(log.joints)
        if contact[i]
    }
    cost = log.qp_cost[in_window]
    statuses, counts = np.unique(np.array(log.status), return_counts=True)
    status_counts = {str(s): int(c) for s, c in zip(statuses, counts, strict=True)}
    fallback = sum(c for s, c in status_counts.items() if s != 'ok')
    return RunMetrics(
        name=log.name,
        window=(t0, t1),
        rms=np.sqrt(np.mean(e_w**2, axis=0)),
        peak=np.max(np.abs(e_w), axis=0),
        rms_norm=float(np.sqrt(np.mean(norm_w**2))),
        peak_norm=float(norm_w[i_peak]),
        t_peak=float(log.t[in_window][i_peak]),
        final_error=float(norm_all[-1]),
        error_rises_then_falls=bool(
            i_peak < norm_w.shape[0] - 1 and norm_w[-1] < 0.5 * norm_w[i_peak]
        ),
        residual=residual_stats(log.x_dd_meas, log.x_dd_pred, mask),
        residual_eq25=residual_stats(log.x_dd_meas, log.x_dd_eq25, mask),
        residual_swing=residual_stats(log.x_dd_meas, swing_pred, mask),
        torque_peak=np.max(np.abs(log.tau), axis=0),
        torque_limit=log.effort.copy(),
        limit_first=limit_first,
        cost_mean=float(np.mean(cost)) if cost.size else 0.0,
        cost_median=float(np.median(cost)) if cost.size else 0.0,
        cost_max=float(np.max(cost)) if cost.size else 0.0,
        fallback_share=fallback / max(len(log.status), 1),
        saturated_share=float(np.mean(log.saturated)),
        status_counts=status_counts,
    )
