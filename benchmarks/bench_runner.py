"""Speed of the offline experiment runner: simulated seconds per wall-clock second.

For each experiment (``config/scenarios/<name>.yaml``) every run of the scenario (all its
control laws, with its default mismatch setting) is simulated three ways:

* ``sim``: :func:`uosc_ros.experiments.runner.run` alone, no snapshots (the 1 kHz loop:
  core tick, pybullet step, logging);
* ``sim+snapshots``: the same with the scenario's arm pictures rendered;
* ``full``: :func:`uosc_ros.experiments.suite.run_experiment` (snapshots, CSVs, figures,
  Markdown) into a temporary directory.

``--compare OLD_RUNNER.py`` also runs another version of ``runner.py`` (e.g.
``git show HEAD~1:uosc_ros/experiments/runner.py > /tmp/runner_old.py``) on the same core,
reports its ``sim`` speed and checks that both give bit-identical logs.

    python benchmarks/bench_runner.py [--only regulation] [--duration 1.0]
        [--skip-full] [--compare /tmp/runner_old.py]

Target (issue 6): ≥ 10× real time for the regulation experiment (``sim``).
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import sys
import tempfile
import time
from pathlib import Path
from types import ModuleType

import numpy as np

if __package__ in (None, ''):  # run as a script from a source checkout
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from uosc_ros.experiments import runner
from uosc_ros.experiments.scenarios import Scenario, load_scenario
from uosc_ros.experiments.suite import run_experiment

EXPERIMENTS = ('free-swing', 'regulation', 'tracking', 'weightings', 'robustness')
LOG_FIELDS = (
    't', 'q', 'v', 'tau', 'x', 'x_des', 'x_dd_ref', 'x_dd_cmd', 'x_dd_meas', 'x_dd_pred',
    'x_dd_eq25', 'x_u2', 'jdot_qdot', 'x_a', 'x_u1', 'qp_cost', 'force', 'limits', 'saturated',
    'status',
)  # fmt: skip


def load_runner(path: Path) -> ModuleType:
    """Import another version of ``runner.py`` as a module of its own."""
    spec = importlib.util.spec_from_file_location('runner_under_comparison', path)
    if spec is None or spec.loader is None:
        raise ImportError(path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


def simulate(module: ModuleType, scenario: Scenario, snapshots: bool) -> tuple[float, list]:
    """Every run of the scenario with ``module.run``; (simulated seconds, logs)."""
    logs = []
    for flag in scenario.mismatch_settings(None):
        for spec in scenario.runs:
            logs.append(module.run(scenario, spec, flag, progress=False, snapshots=snapshots))
    return sum(len(log.t) * log.dt for log in logs), logs


def identical(a: list, b: list) -> list[str]:
    """Names of the log fields where two lists of runs differ (bit for bit)."""
    bad = []
    for la, lb in zip(a, b, strict=True):
        for name in LOG_FIELDS:
            x, y = getattr(la, name), getattr(lb, name)
            same = x == y if isinstance(x, list) else np.array_equal(x, y)
            if not same:
                bad.append(f'{la.name}.{name}')
    return bad


CPU_TIMES: list[float] = []  # CPU seconds of this process for each ``timed`` call


def timed(fn, *args, **kwargs):  # type: ignore[no-untyped-def]
    """(wall seconds, result) of one call; its CPU seconds are appended to CPU_TIMES.

    On a loaded machine the wall figure includes the time other processes held the CPU;
    simulated seconds per CPU second do not.
    """
    t0, c0 = time.perf_counter(), time.process_time()
    result = fn(*args, **kwargs)
    CPU_TIMES.append(time.process_time() - c0)
    return time.perf_counter() - t0, result


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--only', nargs='*', default=list(EXPERIMENTS), choices=EXPERIMENTS)
    parser.add_argument('--duration', type=float, help='shorten every scenario to this [s]')
    parser.add_argument('--skip-full', action='store_true', help='no run_experiment pass')
    parser.add_argument('--compare', type=Path, help='another runner.py to time and compare')
    args = parser.parse_args(argv)
    other = load_runner(args.compare) if args.compare else None
    load = ', '.join(f'{x:.2f}' for x in os.getloadavg())
    print(f'load average {load} on {os.cpu_count()} CPUs; figures are simulated s per wall s\n')
    header = '| experiment | runs | simulated [s] | sim (per CPU s) | sim+snapshots | full |'
    if other is not None:
        header += ' sim, compared runner (per CPU s) | identical |'
    print(header)
    print('|' + ' --- |' * (header.count('|') - 1))
    # Warm-up: numba kernels and pybullet loaded outside the timings.
    warm = load_scenario('regulation').with_overrides(duration=0.05)
    simulate(runner, warm, False)
    for name in args.only:
        scenario = load_scenario(name)
        if args.duration is not None:
            scenario = scenario.with_overrides(duration=args.duration)
        wall, (sim, logs) = timed(simulate, runner, scenario, False)
        cpu = CPU_TIMES[-1]
        wall_snap, _ = timed(simulate, runner, scenario, True)
        row = (
            f'| {name} | {len(logs)} | {sim:.1f} | {sim / wall:.1f}× ({sim / cpu:.1f}×) '
            f'| {sim / wall_snap:.1f}× |'
        )
        if args.skip_full:
            row += ' – |'
        else:
            with tempfile.TemporaryDirectory() as tmp:
                wall_full, _ = timed(run_experiment, scenario, Path(tmp), progress=False)
            row += f' {sim / wall_full:.1f}× |'
        if other is not None:
            wall_other, (_, logs_other) = timed(simulate, other, scenario, False)
            cpu_other = CPU_TIMES[-1]
            diff = identical(logs, logs_other)
            same = 'yes' if not diff else 'NO: ' + ', '.join(diff)
            row += f' {sim / wall_other:.1f}× ({sim / cpu_other:.1f}×) | {same} |'
        print(row, flush=True)
    load = ', '.join(f'{x:.2f}' for x in os.getloadavg())
    print(f'\nload average after: {load}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
