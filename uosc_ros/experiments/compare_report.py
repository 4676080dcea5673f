"""Markdown and figures of the comparison, and the ``uosc-experiments compare`` command.

Metrics and targets: :mod:`uosc_ros.experiments.compare_metrics`.
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from uosc_ros.experiments.compare import CLIP_TOL, CaseLog, run_compare
from uosc_ros.experiments.compare_metrics import (
    CM,
    DPI,
    US,
    CaseMetrics,
    all_metrics,
    mean_rms,
    row_labels,
    targets,
)
from uosc_ros.experiments.compare_spec import CompareSpec, load_compare_spec
from uosc_ros.experiments.execution_cli import execution_options, plan_clock, provenance
from uosc_ros.experiments.provenance import Provenance

# --------------------------------------------------------------------------- Markdown


def _replay(r: CaseMetrics) -> str:
    if r.replay_p50 is None or r.replay_p99 is None:
        return '–'
    return f'{US * r.replay_p50:.0f} / {US * r.replay_p99:.0f}'


def _reaction(r: CaseMetrics) -> str:
    if r.reaction_time is None:
        return '–'
    return f'{r.reaction}, {1e3 * r.reaction_time:.0f}'


def case_table(spec: CompareSpec, m: dict[tuple[str, str], CaseMetrics], case: str) -> list[str]:
    """The Markdown table of one case (one line per row)."""
    lines = [
        '| row | RMS x | RMS y | RMS z | RMS ‖e‖ | peak x | peak y | peak z | peak ‖e‖ '
        '| final ‖e‖ | contacts actuated | contacts failed | joints at a stop '
        '| over q̇_max [ticks] | max q̇/q̇_max | clipped '
        '| slack act./failed | not ok | compute p50 / p99 / max [µs] | replayed p50 / p99 [µs] '
        '| fault reaction [ms] |',
        '| --- |'
        + ' ---: |' * 12
        + ' --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |',
    ]
    for row in row_labels(spec, m):
        r = m[case, row]
        slack = f'{r.slack_actuated} / {r.slack_failed}' if row.startswith('dynamics') else '–'
        lines.append(
            f'| {row} | '
            + ' | '.join(f'{CM * v:.2f}' for v in r.rms)
            + f' | {CM * r.rms_norm:.2f} | '
            + ' | '.join(f'{CM * v:.2f}' for v in r.peak)
            + f' | {CM * r.peak_norm:.2f} | {CM * r.final_norm:.2f} | {r.contact_actuated} '
            f'| {r.contact_failed} | {", ".join(r.contact_joints) or "none"} | {r.overspeed} '
            f'| {r.max_speed_ratio:.2f} | {r.clipped} '
            f'| {slack} | {r.not_ok} | {US * r.compute_p50:.0f} / {US * r.compute_p99:.0f} / '
            f'{US * r.compute_max:.0f} | {_replay(r)} '
            f'| {_reaction(r)} |'
        )
    return lines


def _worst_replay(rs: Sequence[CaseMetrics]) -> str:
    values = [r.replay_p99 for r in rs if r.replay_p99 is not None]
    return f'{US * max(values):.0f}' if len(values) == len(rs) else '–'


def summary_table(spec: CompareSpec, m: dict[tuple[str, str], CaseMetrics]) -> list[str]:
    """Per row: mean RMS, ratio to the reference, worst contacts, clipping, compute."""
    ref = mean_rms(spec, m, spec.reference)
    lines = [
        f'| row | mean RMS ‖e‖ [cm] | ratio to `{spec.reference}` | cases best | worst actuated '
        'contacts [ticks] | cases with actuated contact | worst failed-joint contacts [ticks] '
        '| over-speed ticks (all cases) | worst max q̇/q̇_max '
        '| clipped ticks (all cases) | worst p99 in the loop [µs] | worst p99 replayed [µs] |',
        '| --- | ---: | ---: | ---: | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |',
    ]
    rows = row_labels(spec, m)
    cases = [c.name for c in spec.cases]
    best = {c: min(rows, key=lambda r: m[c, r].rms_norm) for c in cases}
    for row in rows:
        rs = [m[c, row] for c in cases]
        worst = max(rs, key=lambda r: r.contact_actuated)
        mean = mean_rms(spec, m, row)
        lines.append(
            f'| {row} | {CM * mean:.2f} | {mean / ref:.2f} '
            f'| {sum(b == row for b in best.values())} '
            f'| {worst.contact_actuated} ({worst.case if worst.contact_actuated else "-"}) '
            f'| {sum(r.contact_actuated > 0 for r in rs)} | {max(r.contact_failed for r in rs)} '
            f'| {sum(r.overspeed for r in rs)} | {max(r.max_speed_ratio for r in rs):.2f} '
            f'| {sum(r.clipped for r in rs)} | {US * max(r.compute_p99 for r in rs):.0f} '
            f'| {_worst_replay(rs)} |'
        )
    return lines


def rms_matrix(spec: CompareSpec, m: dict[tuple[str, str], CaseMetrics]) -> list[str]:
    """RMS ‖e‖ [cm] of every row (columns) on every case (lines)."""
    rows = row_labels(spec, m)
    lines = ['| case | ' + ' | '.join(rows) + ' |', '| --- |' + ' ---: |' * len(rows)]
    for c in spec.cases:
        lines.append(
            f'| {c.name} | ' + ' | '.join(f'{CM * m[c.name, r].rms_norm:.2f}' for r in rows) + ' |'
        )
    return lines


def write_report(
    spec: CompareSpec,
    logs: dict[tuple[str, str], CaseLog],
    out_dir: Path,
    wall_time: float,
    provenance: Provenance | None = None,
) -> Path:
    """``<out>/compare.md`` with the figures beside it (and ``provenance.json``); returns
    the Markdown path."""
    out_dir.mkdir(parents=True, exist_ok=True)
    m = all_metrics(spec, logs)
    figures = [plot_case(spec, logs, c.name, out_dir) for c in spec.cases]
    bars = plot_summary(spec, m, out_dir)
    lines = [f'# {spec.title}', '', spec.description, '']
    if provenance is not None:
        (out_dir / 'provenance.json').write_text(json.dumps(provenance.as_dict(), indent=1))
        lines += [f'Code {provenance.code_version} ({provenance.git or "no git"}), '
                  f'{provenance.machine}, {provenance.executor}, plan timing '
                  f'{provenance.timing["mode"]} (provenance.json).', '']  # fmt: skip
    lines += [
        f'Generated by `uosc-experiments compare` from `{Path(spec.source).name}` in '
        f'{wall_time:.0f} s. Errors are taken from the failure to the end of the run (the '
        'whole triangle for `triangle`), from the true hand position. "contacts" count the '
        'ticks with a joint within 1 mrad of its stop (pybullet), actuated joints and the '
        f'failed joint apart; "clipped" the ticks whose raw command (before any clipping, '
        f"the QPs' own included) left a limit by more than {CLIP_TOL:g} N·m on an actuated "
        'joint; "slack" the dynamics QP\'s ticks with limit slack on rows of actuated / '
        'failed joints; "not ok" the ticks with a fallback (QP) or TSID\'s relaxed '
        'formulation. Compute time: the whole `ControllerCore.step`, or, for TSID, the '
        'time its server measures around computeProblemData, solve and getActuatorForces '
        '(no pipe), in the loop; "replayed": the logged states sent again through a fresh '
        'controller (or TSID server) several times, whole sequence each time, keeping the '
        'per-tick minimum, which takes out the preemptions of a shared 2-core machine (the '
        'in-loop p99 there is mostly other processes). "fault reaction": what the '
        'dynamics QP does after the failure, tracking the fault plan ("plan") or alone '
        '("QP"), as chosen by rollouts on its model, and the wall time of the plan and the '
        'rollouts [ms], which the simulated clock waits for (as if they had been ready at '
        'the failure; one tick of the compute time, its max, not of its p99). Trajectories '
        'are deterministic, compute times are not.',
        '',
        '## Rows',
        '',
    ]
    lines += [f'- `{r.label}` ({r.mode}): {r.note}' for r in spec.rows]
    lines += ['', '## Cases', '']
    for c in spec.cases:
        sc = c.scenario
        lines.append(
            f'- `{c.name}` ({c.group}): {sc.failure_text} fails at t = {sc.fail_time:g} s, '
            f'{sc.duration - sc.fail_time:g} s after it; q₀ = {list(sc.start_q)} rad; {c.note}'
        )
    lines += ['', '## Summary', '', f'![summary]({bars.name})', '']
    lines += summary_table(spec, m) + ['', '### RMS ‖e‖ per case [cm]', '']
    lines += rms_matrix(spec, m) + ['', f'### Targets for `{spec.candidate}`', '']
    lines += ['| target | met | detail |', '| --- | --- | --- |']
    lines += [
        f'| {t.name} | {"yes" if t.met else "**no**"} | {t.detail} |' for t in targets(spec, m)
    ]
    lines += ['']
    lines += [f'## Where `{spec.candidate}` loses', ''] + losses(spec, m) + ['']
    for c, fig in zip(spec.cases, figures, strict=True):
        lines += [f'## {c.name}', '', c.note, '', f'![{c.name}]({fig.name})', '']
        lines += ['Lengths [cm], contacts and clipping [ticks].', '']
        lines += case_table(spec, m, c.name) + ['']
    path = out_dir / 'compare.md'
    path.write_text('\n'.join(lines))
    return path


# --------------------------------------------------------------------------- figures


def plot_case(
    spec: CompareSpec, logs: dict[tuple[str, str], CaseLog], case: str, out_dir: Path
) -> Path:
    """‖e‖ against time for every row (log scale), first actuated contact marked."""
    fig = Figure(figsize=(8, 3.6), dpi=DPI)
    ax = fig.subplots()
    for row in spec.rows:
        log = logs.get((case, row.label))
        if log is None:
            continue
        e = CM * np.linalg.norm(log.x - log.x_des, axis=1)
        (line,) = ax.semilogy(log.t, np.maximum(e, 1e-4), lw=1.1, label=row.label)
        hit = np.flatnonzero(log.contact[:, ~log.failed].any(axis=1))
        if hit.size:
            ax.plot(log.t[hit[0]], max(e[hit[0]], 1e-4), 'x', color=line.get_color(), ms=8)
    t_fail = next(c.scenario.fail_time for c in spec.cases if c.name == case)
    if t_fail > 0.0:
        ax.axvline(t_fail, color='grey', lw=0.8, ls=':')
    ax.set_xlabel('t [s]')
    ax.set_ylabel('‖e‖ [cm]')
    ax.set_title(f'{case}: end-effector error (x: first actuated-joint limit contact)', fontsize=9)
    ax.legend(fontsize=7, ncol=3)
    ax.grid(True, which='both', lw=0.3, alpha=0.5)
    fig.tight_layout()
    path = out_dir / f'{case}.png'
    fig.savefig(path)
    return path


def plot_summary(spec: CompareSpec, m: dict[tuple[str, str], CaseMetrics], out_dir: Path) -> Path:
    """Grouped bars of RMS ‖e‖ per case and row (log scale), with the mean over cases."""
    rows = row_labels(spec, m)
    names = [c.name for c in spec.cases] + ['mean']
    fig = Figure(figsize=(12, 4.2), dpi=DPI)
    ax = fig.subplots()
    width = 0.8 / max(len(rows), 1)
    x = np.arange(len(names))
    for i, row in enumerate(rows):
        values = [CM * m[c.name, row].rms_norm for c in spec.cases]
        values.append(float(np.mean(values)))
        ax.bar(x + (i - (len(rows) - 1) / 2) * width, values, width, label=row, log=True)
    ax.set_xticks(x)
    ax.set_xticklabels(names, rotation=20, fontsize=8)
    ax.set_ylabel('RMS ‖e‖ after the failure [cm]')
    ax.set_title('RMS end-effector error per case and controller', fontsize=10)
    ax.legend(fontsize=7, ncol=len(rows))
    ax.grid(True, axis='y', which='both', lw=0.3, alpha=0.5)
    fig.tight_layout()
    path = out_dir / 'summary.png'
    fig.savefig(path)
    return path


def losses(spec: CompareSpec, m: dict[tuple[str, str], CaseMetrics]) -> list[str]:
    """One bullet per case where the candidate's RMS is above the peer's or the reference's,
    with the measured facts that tell why (limit rows, stops, slack)."""
    cand, ref, peer = spec.candidate, spec.reference, spec.peer
    has_peer = any(key[1] == peer for key in m)
    lines = []
    for c in spec.cases:
        a, r = m[c.name, cand], m[c.name, ref]
        p = m[c.name, peer] if has_peer else None
        rivals = [(ref, r)] + ([(peer, p)] if p is not None else [])
        beaten = [(label, x) for label, x in rivals if x.rms_norm < a.rms_norm]
        if not beaten:
            continue
        facts = [
            f'{label} {CM * x.rms_norm:.2f} cm (actuated contacts {x.contact_actuated}, '
            f'failed-joint contacts {x.contact_failed}, over-speed ticks {x.overspeed}, '
            f'not ok {x.not_ok})'
            for label, x in beaten
        ]
        why = []
        fast = [(label, x) for label, x in beaten if x.overspeed > a.overspeed]
        if fast:
            why.append(
                '; '.join(
                    f'{label} drives actuated joints past their velocity limits in '
                    f'{x.overspeed} ticks (up to {x.max_speed_ratio:.1f}× q̇_max)'
                    for label, x in fast
                )
                + f', the dynamics QP in {a.overspeed} (its velocity rows are part of its '
                'limit rows)'
            )
        if a.slack_failed and any(x.contact_failed for _, x in beaten):
            why.append(
                'the others let the failed joint fall onto its stop, while the dynamics QP '
                f"spends some task accuracy on the failed joint's soft limit rows "
                f'({a.slack_failed} ticks with slack, weight passive_limit_weight) to brake it'
            )
        if not a.contact_actuated and any(x.contact_actuated for _, x in beaten):
            why.append(
                'the others lean actuated joints on their stops (the stop supplies torque '
                'the failed joint lacks); the dynamics QP keeps them off'
            )
        if a.contact_actuated:
            why.append(
                f'{cand} itself touches a stop ({", ".join(a.contact_joints)}, '
                f'{a.contact_actuated} ticks): its limit rows hold q + hq̇ + ½h²q̈ inside '
                'the 0.02 rad margin one horizon ahead only, and re-solved every tick that is '
                'a spring-damper with ζ = 1/√2 that overshoots the margin when a light joint '
                'arrives fast'
            )
        relaxed = [(label, x) for label, x in beaten if label == peer and x.not_ok]
        if a.slack_actuated and relaxed:
            why.append(
                f'{peer} found its joint bounds infeasible in {relaxed[0][1].not_ok} ticks and '
                'answered with its relaxed formulation (no joint bounds), while the dynamics '
                f'QP kept its limit rows (slack in {a.slack_actuated} ticks)'
            )
        if a.slack_actuated and not why:
            why.append(f'limit slack on actuated joints in {a.slack_actuated} ticks')
        lines.append(
            f'- `{c.name}`: {cand} {CM * a.rms_norm:.2f} cm, worse than '
            + '; '.join(facts)
            + ('. ' + '; '.join(why) + '.' if why else '.')
        )
    return lines or [f'- nowhere: `{cand}` has the lowest RMS of these rows in every case.']


def compare_command(args: argparse.Namespace) -> int:
    """``uosc-experiments compare``: run, write ``<out>/compare.md``, print the targets."""
    spec = load_compare_spec(args.spec)
    if args.after is not None or args.cases:
        spec = spec.shortened(args.after if args.after is not None else 1e9, args.cases)
    if args.no_tsid:
        spec = spec.without_peer()
    else:
        from uosc_ros.peers.tsid_client import tsid_python

        tsid_python()  # raises TsidUnavailableError (a UoscError) with the fix
    t0 = time.perf_counter()
    replay = [r.label for r in spec.rows if r.label in (spec.candidate, spec.peer)]
    repeats = args.timing_repeats
    clock, timing = plan_clock(args)
    options = execution_options(args, 'compare')
    logs = run_compare(
        spec, not args.no_progress, replay=replay if repeats else (), repeats=repeats,
        options=options, clock=clock,
    )  # fmt: skip
    wall = time.perf_counter() - t0
    path = write_report(spec, logs, args.out, wall, provenance(options.executor, timing, None))
    m = all_metrics(spec, logs)
    print('\n'.join(summary_table(spec, m)))
    for t in targets(spec, m):
        print(f'{"met" if t.met else "NOT MET"}: {t.name}: {t.detail}')
    print(f'compare: {len(logs)} runs in {wall:.1f} s -> {path}')
    return 0
