"""Metrics and targets of the comparison (``uosc-experiments compare``).

Per (case, row), over the ticks from the failure on (the whole run of the triangle):

- position error e = x − x_d of the true hand: RMS and peak per axis, RMS and peak of ‖e‖;
- joint-limit contact ticks (the emulator's ``joint_limit_contacts`` after the step), of
  actuated joints and of the failed joint apart, and the joints that touched;
- over-speed ticks: some actuated joint faster than its URDF velocity limit (by more than
  ``SPEED_TOL``), and the largest |q̇_i|/q̇_max,i of an actuated joint;
- clipped ticks: some actuated joint's raw command beyond its limit by more than
  ``CLIP_TOL`` (see :mod:`uosc_ros.experiments.compare`), and the largest excess [N·m];
- slack ticks of the dynamics QP (some |s| > ``SLACK_TOL``), actuated and failed rows apart;
- ticks whose status is not ``ok`` (QP fallback, TSID's relaxed formulation...);
- compute time per tick, p50/p99/max [µs], over the whole run.

Targets (issue 8), checked on the candidate row (``dynamics_qp``): no actuated-joint limit
contact and no clipped command in any case; mean RMS ‖e‖ over the cases at least
``rms_ratio`` times below the reference (the paper's QP); RMS ‖e‖ no worse than the peer
(TSID) in any case; compute p99 within ``p99_budget`` in every case.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from uosc_ros.dynamics_qp.problem import SLACK_TOL
from uosc_ros.experiments.compare import CLIP_TOL, CaseLog
from uosc_ros.experiments.compare_spec import CompareSpec

SPEED_TOL = 1e-3  # [rad/s] beyond the velocity limit before a tick counts as over-speed
CM = 100.0  # [cm/m]
US = 1e6  # [µs/s]
DPI = 100
AXES = ('x', 'y', 'z')


@dataclass
class CaseMetrics:
    """The table row of one controller on one case (SI units)."""

    case: str
    row: str
    rms: np.ndarray  # per axis (3,) [m]
    peak: np.ndarray  # (3,) [m]
    rms_norm: float
    peak_norm: float
    final_norm: float
    contact_actuated: int  # ticks with some actuated joint at a stop
    contact_failed: int  # ticks with the failed joint at a stop
    contact_joints: tuple[str, ...]
    overspeed: int  # ticks with some actuated joint beyond its velocity limit
    max_speed_ratio: float  # max |q̇_i| / q̇_max,i over actuated joints and ticks
    clipped: int  # ticks with a raw command beyond a limit (actuated joints)
    max_excess: float  # [N·m]
    failed_torque: float  # max |τ| sent to the failed joint after the failure [N·m]
    slack_actuated: int
    slack_failed: int
    not_ok: int
    compute_p50: float  # [s]
    compute_p99: float
    compute_max: float
    replay_p50: float | None = None  # [s] of ``CaseLog.compute_replay``
    replay_p99: float | None = None
    reaction_time: float | None = None  # [s] the fault reaction's choice, one tick of compute
    reaction: str = ''


def case_metrics(log: CaseLog) -> CaseMetrics:
    """The metrics of the module docstring for one log."""
    after = log.t >= log.t_fail - 0.5 * log.dt
    err = (log.x - log.x_des)[after]
    norm = np.linalg.norm(err, axis=1)
    act = ~log.failed
    excess = np.maximum(log.raw - log.torque_upper, log.torque_lower - log.raw)[:, act]
    worst = excess.max(axis=1)
    rp = log.compute_replay
    touched = np.asarray(log.contact.any(axis=0)).tolist()
    speed = np.abs(log.v[:, act])
    v_max = log.velocity_limit[act]
    return CaseMetrics(
        case=log.case,
        row=log.row,
        rms=np.sqrt(np.mean(err**2, axis=0)),
        peak=np.max(np.abs(err), axis=0),
        rms_norm=float(np.sqrt(np.mean(norm**2))),
        peak_norm=float(norm.max()),
        final_norm=float(norm[-1]),
        contact_actuated=int(log.contact[:, act].any(axis=1).sum()),
        contact_failed=int(log.contact[:, log.failed].any(axis=1).sum()),
        contact_joints=tuple(j for j, c in zip(log.joints, touched, strict=True) if c),
        overspeed=int((speed > v_max + SPEED_TOL).any(axis=1).sum()),
        max_speed_ratio=float((speed / v_max).max(initial=0.0)),
        clipped=int((worst > CLIP_TOL).sum()),
        max_excess=float(max(worst.max(), 0.0)),
        failed_torque=float(np.abs(log.tau[after][:, log.failed]).max(initial=0.0)),
        slack_actuated=int((log.slack_actuated > SLACK_TOL).sum()),
        slack_failed=int((log.slack_failed > SLACK_TOL).sum()),
        not_ok=sum(s != 'ok' for s in log.status),
        compute_p50=float(np.percentile(log.compute, 50)),
        compute_p99=float(np.percentile(log.compute, 99)),
        compute_max=float(log.compute.max()),
        replay_p50=None if rp is None else float(np.percentile(rp, 50)),
        replay_p99=None if rp is None else float(np.percentile(rp, 99)),
        reaction_time=log.reaction_time,
        reaction=log.reaction,
    )


@dataclass
class Target:
    """One of the issue's targets and whether the candidate meets it."""

    name: str
    met: bool
    detail: str


def all_metrics(
    spec: CompareSpec, logs: dict[tuple[str, str], CaseLog]
) -> dict[tuple[str, str], CaseMetrics]:
    """``case_metrics`` of every log, in the spec's order."""
    return {
        (c.name, r.label): case_metrics(logs[c.name, r.label])
        for c in spec.cases
        for r in spec.rows
        if (c.name, r.label) in logs
    }


def row_labels(spec: CompareSpec, m: dict[tuple[str, str], CaseMetrics]) -> list[str]:
    return [r.label for r in spec.rows if any(key[1] == r.label for key in m)]


def mean_rms(spec: CompareSpec, m: dict[tuple[str, str], CaseMetrics], row: str) -> float:
    """Mean over the cases of the row's RMS ‖e‖ [m]."""
    return float(np.mean([m[c.name, row].rms_norm for c in spec.cases]))


def tick_p99(r: CaseMetrics) -> float:
    return r.compute_p99 if r.replay_p99 is None else r.replay_p99


def targets(spec: CompareSpec, m: dict[tuple[str, str], CaseMetrics]) -> list[Target]:
    """The issue's targets for the candidate row (see the module docstring)."""
    cand = spec.candidate
    cases = [c.name for c in spec.cases]
    out = []
    bad = [
        f'{c} ({m[c, cand].contact_actuated} ticks)' for c in cases if m[c, cand].contact_actuated
    ]
    out.append(
        Target(
            'zero actuated-joint limit contacts in every case',
            not bad,
            'contacts in ' + ', '.join(bad) if bad else 'none in any case',
        )
    )
    bad = [f'{c} ({m[c, cand].clipped} ticks)' for c in cases if m[c, cand].clipped]
    worst = max(m[c, cand].max_excess for c in cases)
    out.append(
        Target(
            'zero torque commands outside the limits in every case',
            not bad,
            ('clipped in ' + ', '.join(bad) if bad else 'none')
            + (
                f'; largest excess of the raw command {worst:.1e} N·m'
                if worst > 0.0
                else '; every raw command inside its limits'
            ),
        )
    )
    ref, mine = mean_rms(spec, m, spec.reference), mean_rms(spec, m, cand)
    ratio = ref / max(mine, 1e-12)
    out.append(
        Target(
            f'mean RMS ‖e‖ at least {spec.rms_ratio:g}× below `{spec.reference}`',
            ratio >= spec.rms_ratio,
            f'{CM * mine:.2f} cm vs {CM * ref:.2f} cm: {ratio:.2f}×',
        )
    )
    if any(key[1] == spec.peer for key in m):
        worse = [
            f'{c} ({CM * m[c, cand].rms_norm:.2f} vs {CM * m[c, spec.peer].rms_norm:.2f} cm)'
            for c in cases
            if m[c, cand].rms_norm > m[c, spec.peer].rms_norm
        ]
        out.append(
            Target(
                f'RMS ‖e‖ no worse than `{spec.peer}` in any case',
                not worse,
                ('worse in ' + '; '.join(worse)) if worse else 'not worse in any case',
            )
        )
    replayed = all(m[c, cand].replay_p99 is not None for c in cases)
    p99 = {c: tick_p99(m[c, cand]) for c in cases}
    loop = max(m[c, cand].compute_p99 for c in cases)
    over = [f'{c} ({US * v:.0f} µs)' for c, v in p99.items() if v > spec.p99_budget]
    what = 'replayed, per-tick minimum of the repeats' if replayed else 'in the loop'
    out.append(
        Target(
            f'compute p99 ≤ {US * spec.p99_budget:.0f} µs in every case',
            not over,
            f'worst p99 {US * max(p99.values()):.0f} µs ({what})'
            + ('; over in ' + ', '.join(over) if over else '')
            + (f'; in the loop (shared machine) {US * loop:.0f} µs' if replayed else ''),
        )
    )
    return out
