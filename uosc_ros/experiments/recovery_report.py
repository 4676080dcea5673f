"""Tables of the recovery grid (``uosc-experiments recovery``), from its results."""

from __future__ import annotations

import argparse
import json
from collections.abc import Mapping, Sequence
from dataclasses import asdict
from pathlib import Path

import numpy as np

from uosc_ros.experiments.execution import GridRun
from uosc_ros.experiments.execution_cli import execution_options, plan_clock, provenance
from uosc_ros.experiments.provenance import Provenance
from uosc_ros.experiments.recovery import (
    TOLERANCE,
    RecoveryResult,
    load_recovery_spec,
    run_grid,
)

CM = 100.0


def _ms(values: Sequence[float], q: float) -> str:
    return f'{1e3 * np.percentile(values, q):.0f}' if len(values) else '–'


def summary(results: Sequence[RecoveryResult]) -> list[str]:
    """One line per row: share of cases recovered (final ≤ e* + 1 cm), mean and median RMS,
    cases with stop contacts, over-speed and clipped commands, re-plan times and rate."""
    lines = [
        f'| row | cases | final ≤ e* + {CM * TOLERANCE:.0f} cm | mean RMS [cm] | median RMS [cm] '
        '| mean final [cm] | cases with stops | over-speed cases | clipped cases '
        '| re-plan p50 / p99 [ms, wall] | re-plan rate [Hz] |',
        '| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |',
    ]
    for row in dict.fromkeys(r.row for r in results):
        rs = [r for r in results if r.row == row]
        ok = sum(r.recovered for r in rs)
        rms = np.array([r.rms for r in rs])
        solves = [s for r in rs for s in r.solves]
        rates = [r.rate for r in rs if r.replans]
        lines.append(
            f'| {row} | {len(rs)} | {ok} ({100 * ok / len(rs):.0f} %) | {CM * rms.mean():.2f} '
            f'| {CM * np.median(rms):.2f} | {CM * np.mean([r.final for r in rs]):.2f} '
            f'| {sum(r.contact_actuated > 0 for r in rs)} | {sum(r.overspeed > 0 for r in rs)} '
            f'| {sum(r.clipped > 0 for r in rs)} | {_ms(solves, 50)} / {_ms(solves, 99)} '
            f'| {np.mean(rates) if rates else 0.0:.1f} |'
        )
    return lines


def table(results: Sequence[RecoveryResult]) -> list[str]:
    """The summary, then one line per (case, row)."""
    lines = summary(results) + [
        '',
        '| case | row | e* [cm] | goal | RMS [cm] | peak [cm] | final [cm] | stop ticks '
        '| over-speed ticks | clipped ticks | first plan [s, wall] '
        '| re-plans p50 / p99 [ms, wall] | rate [Hz] |',
        '| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |',
    ]
    for r in results:
        e = '–' if not np.isfinite(r.e_star) else f'{CM * r.e_star:.2f}'
        lines.append(
            f'| {r.case} | {r.row} | {e} | {r.kind or "–"} | {CM * r.rms:.2f} '
            f'| {CM * r.peak:.2f} | {CM * r.final:.2f} | {r.contact_actuated} | {r.overspeed} '
            f'| {r.clipped} | {r.first_plan:.2f} | {_ms(r.solves, 50)} / {_ms(r.solves, 99)} '
            f'| {r.rate:.1f} |'
        )
    return lines


WALL_FIELDS = ('first_plan', 'solves')  # wall times: they differ from run to run


def without_wall(row: Mapping[str, object]) -> dict[str, object]:
    """A result's fields (as in ``results-*.json``) but its wall-time ones: what two runs of
    a grid must agree on."""
    return {k: v for k, v in row.items() if k not in WALL_FIELDS}


def comparable(result: RecoveryResult) -> dict[str, object]:
    """:func:`without_wall` of a result."""
    return without_wall(asdict(result))


def write_results(
    run: GridRun[RecoveryResult], out: Path, tag: str, provenance: Provenance | None = None
) -> Path:
    """``<out>/results-<tag>.json`` (the provenance, the tasks retried or failed, the
    results) and ``<out>/table-<tag>.md``; returns the table's path."""
    out.mkdir(parents=True, exist_ok=True)
    results = run.values()
    data = {
        'provenance': None if provenance is None else provenance.as_dict(),
        'wall_time': run.wall_time,
        'tasks': [{'name': o.name, 'attempts': o.attempts, 'error': o.error, 'worker': o.worker}
                  for o in run.outcomes if o.problem],
        'results': [asdict(r) for r in results],
    }  # fmt: skip
    (out / f'results-{tag}.json').write_text(json.dumps(data, indent=None))
    path = out / f'table-{tag}.md'
    lines = table(results)
    if run.problems():
        lines += ['', 'Tasks retried or failed:', ''] + [f'- {p}' for p in run.problems()]
    path.write_text('\n'.join(lines) + '\n')
    return path


def recovery_command(args: argparse.Namespace) -> int:
    """``uosc-experiments recovery``: run the grid (or some of it), write its tables; exits
    1 when a task failed (its error is in the results and the table)."""
    random = None if args.random is None else (args.random, args.seed)
    spec = load_recovery_spec(args.spec, random)
    if args.after is not None or args.cases:
        spec = spec.shortened(args.after if args.after is not None else 1e9, args.cases)
    rows = args.rows
    if rows is None or 'tsid' in rows:
        from uosc_ros.peers.tsid_client import tsid_python

        tsid_python()  # raises TsidUnavailableError (a UoscError) with the fix
    clock, timing = plan_clock(args)
    options = execution_options(args, 'recovery')
    run = run_grid(spec, rows, clock, options, args.mismatch, args.announce_delay)
    seed = args.seed if args.random is not None else args.mismatch
    timing = {**timing, 'announce_delay': args.announce_delay}
    path = write_results(run, args.out, args.tag, provenance(run.executor, timing, seed))
    print('\n'.join(summary(run.values())))
    print('\n'.join(run.problems()))
    n = len(run.outcomes)
    print(f'recovery: {n} runs in {run.wall_time:.1f} s ({n / run.wall_time:.2f} tasks/s, '
          f'{run.executor}, timing {timing["mode"]}) -> {path}')  # fmt: skip
    return 0 if run.ok else 1
