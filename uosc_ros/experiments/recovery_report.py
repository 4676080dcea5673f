"""Tables of the recovery grid (``uosc-experiments recovery``), from its results."""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Sequence
from dataclasses import asdict
from pathlib import Path

import numpy as np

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
        '| re-plan p50 / p99 [ms] | re-plan rate [Hz] |',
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
        '| over-speed ticks | clipped ticks | first plan [s] | re-plans p50 / p99 [ms] '
        '| rate [Hz] |',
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


def write_results(results: Sequence[RecoveryResult], out: Path, tag: str) -> Path:
    """``<out>/results-<tag>.json`` and ``<out>/table-<tag>.md``; returns the table's path."""
    out.mkdir(parents=True, exist_ok=True)
    (out / f'results-{tag}.json').write_text(json.dumps([asdict(r) for r in results]))
    path = out / f'table-{tag}.md'
    path.write_text('\n'.join(table(results)) + '\n')
    return path


def recovery_command(args: argparse.Namespace) -> int:
    """``uosc-experiments recovery``: run the grid (or some of it), write its tables."""
    random = None if args.random is None else (args.random, args.seed)
    spec = load_recovery_spec(args.spec, random)
    if args.after is not None or args.cases:
        spec = spec.shortened(args.after if args.after is not None else 1e9, args.cases)
    rows = args.rows
    if rows is None or 'tsid' in rows:
        from uosc_ros.peers.tsid_client import tsid_python

        tsid_python()  # raises TsidUnavailableError (a UoscError) with the fix
    t0 = time.perf_counter()
    results = run_grid(spec, rows, args.latency, not args.no_progress, args.mismatch)
    path = write_results(results, args.out, args.tag)
    print('\n'.join(summary(results)))
    print(f'recovery: {len(results)} runs in {time.perf_counter() - t0:.1f} s -> {path}')
    return 0
