"""Reproducible grids: the modelled plan clock (uosc_ros.reactions.plan_clock), its
calibration (uosc_ros.experiments.timing_calibration), and the recovery grid's results
identical on one worker and on a two-worker Dask cluster."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from dataclasses import asdict
from pathlib import Path

import numpy as np
import pytest

from uosc_ros.experiments.provenance import code_version, machine
from uosc_ros.experiments.recovery import load_recovery_spec, run
from uosc_ros.experiments.recovery_report import comparable, without_wall
from uosc_ros.experiments.robots import arm_model
from uosc_ros.experiments.timing_calibration import RecordingClock, fit
from uosc_ros.reactions.plan_clock import METER, ModelledLatency, Work

# Coefficients of the order this machine measures (docs/experiments-cluster.md), fixed here
# so that the tests do not depend on a calibration.
MODEL = ModelledLatency(base=5e-3, per_ddp=1.1e-4, per_evaluation=3.7e-5, per_rollout=1.2e-4)
CASES = ['triangle-RElbj', 'q0-RElbj+RWrj1']  # a failure while moving, two joints at once

pytestmark = pytest.mark.timeout(600)


def test_the_fit_recovers_the_coefficients_of_a_linear_cost() -> None:
    """Wall times made by a known model from varied work are fitted back to it."""
    rng = np.random.default_rng(3)
    works = [Work(int(rng.integers(0, 5000)), int(rng.integers(0, 400)),
                  int(rng.integers(0, 3000))) for _ in range(30)]  # fmt: skip
    model, error = fit([(MODEL.delay(0.0, w), w) for w in works])
    got = np.array([model.base, model.per_ddp, model.per_evaluation, model.per_rollout])
    want = np.array([MODEL.base, MODEL.per_ddp, MODEL.per_evaluation, MODEL.per_rollout])
    np.testing.assert_allclose(got, want, rtol=1e-6)
    assert error < 1e-6


def test_the_modelled_delay_is_the_work_s_not_the_wall_time_s() -> None:
    w = Work(ddp=1200, evaluations=50, rollout=0)
    assert MODEL.delay(0.001, w) == MODEL.delay(5.0, w) == pytest.approx(5e-3 + 0.132 + 1.85e-3)
    assert MODEL.delay(0.0, Work(ddp=2400)) > MODEL.delay(0.0, Work(ddp=1200))


def test_the_planners_count_their_work() -> None:
    """A run whose first plan is delayed (two joints failing) counts box-FDDP iterations ×
    knots and search evaluations; every delayed plan's work is positive."""
    spec = load_recovery_spec().shortened(0.5, ['q0-RElbj+RWrj1'])
    row = next(r for r in spec.rows if r.label == 'recovery')
    clock = RecordingClock()
    before = METER.read()
    run(spec.cases[0], row, arm_model('coman'), clock)
    done = METER.read() - before
    assert done.ddp > 0 and done.evaluations > 0
    assert clock.samples and all(w.ddp > 0 for _, w in clock.samples)


def test_a_loaded_machine_gives_the_same_results_under_the_modelled_clock() -> None:
    """The same two cases, alone and with both cores kept busy by other processes: every
    result equal to the last bit (the wall-time fields aside), while the measured solve
    times are not what decides the arrival of the plans."""
    spec = load_recovery_spec().shortened(0.8, CASES)
    row = next(r for r in spec.rows if r.label == 'recovery')
    quiet = [run(c, row, arm_model('coman'), MODEL) for c in spec.cases]
    hogs = [subprocess.Popen([sys.executable, '-c', 'while True: pass']) for _ in range(2)]
    try:
        busy = [run(c, row, arm_model('coman'), MODEL) for c in spec.cases]
    finally:
        for h in hogs:
            h.kill()
            h.wait()
    assert [comparable(r) for r in quiet] == [comparable(r) for r in busy]
    assert any(r.replans for r in quiet)  # re-plans were timed, so the clock mattered


def _grid(tmp_path: Path, workers: int) -> dict[str, object]:
    cache = tmp_path / 'cache'
    (cache / 'uosc_ros').mkdir(parents=True, exist_ok=True)
    entry = {'model': asdict(MODEL), 'machine': machine(), 'code_version': code_version(),
             'samples': 0, 'median_relative_error': 0.0, 'date': 'test'}  # fmt: skip
    (cache / 'uosc_ros' / 'plan-timing.json').write_text(json.dumps({machine(): entry}))
    out = tmp_path / f'w{workers}'
    cmd = [sys.executable, '-m', 'uosc_ros.experiments', 'recovery', '--cases', *CASES,
           'q0-RShSag', '--rows', 'recovery', 'dynamics_qp-1step', '--after', '0.8',
           '--workers', str(workers), '--out', str(out), '--no-progress']  # fmt: skip
    env = {**os.environ, 'XDG_CACHE_HOME': str(cache)}
    done = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=500)
    assert done.returncode == 0, done.stderr[-3000:]
    data: dict[str, object] = json.loads((out / 'results-grid.json').read_text())
    data['table'] = (out / 'table-grid.md').read_text()
    return data


def _without_wall_columns(table: str) -> list[str]:
    """The table's lines without the wall-time cells: the per-case rows' first plan and
    re-plan times (cells 11 and 12 of 15), the summary's re-plan times (cell 10 of 13)."""
    rows = []
    for line in table.splitlines():
        cells = line.split('|')
        if len(cells) == 15:
            cells = cells[:11] + cells[13:]
        elif len(cells) == 13:
            cells = cells[:10] + cells[11:]
        rows.append('|'.join(cells))
    return rows


def test_the_grid_is_identical_on_one_worker_and_on_two(tmp_path: Path) -> None:
    """``--workers 1`` (in-process, no Dask) and ``--workers 2`` (a local Dask cluster),
    modelled timing: the same results and tables but for the wall-time columns, and the
    provenance of each (code version, machine, timing and its coefficients, executor)."""
    one, two = _grid(tmp_path, 1), _grid(tmp_path, 2)
    r1, r2 = one['results'], two['results']
    assert isinstance(r1, list) and isinstance(r2, list) and len(r1) == len(r2) == 6
    assert [without_wall(r) for r in r1] == [without_wall(r) for r in r2]
    order = [c.name for c in load_recovery_spec().shortened(0.8, [*CASES, 'q0-RShSag']).cases]
    assert [(r['case'], r['row']) for r in r1] == [
        (c, row) for c in order for row in ('dynamics_qp-1step', 'recovery')
    ]  # the spec's order of cases and rows
    assert _without_wall_columns(str(one['table'])) == _without_wall_columns(str(two['table']))
    p1, p2 = one['provenance'], two['provenance']
    assert isinstance(p1, dict) and isinstance(p2, dict)
    assert p1['executor'] == 'serial' and p2['executor'] == 'local cluster of 2 workers'
    for p in (p1, p2):
        assert p['code_version'] == code_version() and p['machine'] == machine()
        timing = p['timing']
        assert isinstance(timing, dict) and timing['mode'] == 'modelled'
        assert timing['model'] == asdict(MODEL)
        assert p['threads'] == {'OMP_NUM_THREADS': '1', 'OPENBLAS_NUM_THREADS': '1',
                                'MKL_NUM_THREADS': '1'}  # fmt: skip


SERIAL_CHECK = """
import sys
from uosc_ros.experiments.threads import pin_thread_environment
pin_thread_environment()
from uosc_ros.experiments.execution import ExecutionOptions
from uosc_ros.experiments.recovery import load_recovery_spec, run, run_grid
from uosc_ros.experiments.recovery_report import comparable, without_wall
from uosc_ros.experiments.robots import arm_model
from uosc_ros.reactions.plan_clock import FixedLatency
spec = load_recovery_spec().shortened(0.6, ['q0-RElbj', 'q0-RElbj+RWrj1'])
rows = ['recovery', 'dynamics_qp-1step']
clock = FixedLatency(0.05)
direct = [comparable(run(c, r, arm_model(c.scenario.robot), clock))
          for c in spec.cases for r in spec.rows if r.label in rows]
grid = run_grid(spec, rows, clock, ExecutionOptions(workers=1, progress=False))
assert [comparable(v) for v in grid.values()] == direct, 'serial grid != direct loop'
assert grid.executor == 'serial' and 'distributed' not in sys.modules, 'Dask was loaded'
print('ok', len(direct))
"""


def test_the_serial_path_is_the_plain_loop_and_loads_no_dask() -> None:
    """``--workers 1``: the execution layer's serial path gives, case by case and row by
    row, exactly the results of calling the grid's run in a loop (what the grid did before
    the layer existed), and never imports Dask (a fresh process, threads pinned)."""
    done = subprocess.run([sys.executable, '-c', SERIAL_CHECK], capture_output=True,
                          text=True, timeout=500)  # fmt: skip
    assert done.returncode == 0, done.stderr[-3000:]
    assert done.stdout.split()[-2:] == ['ok', '4']
