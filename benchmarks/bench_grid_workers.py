"""The recovery grid on one worker and on a local Dask cluster: identical results, and the
wall-time ratio (the speed-up the cluster brings, measured in the same run).

    python benchmarks/bench_grid_workers.py [--random 20] [--seed 1] [--workers 2]
        [--rows recovery dynamics_qp-1step] [--after 3.0] [--scheduler tcp://HOST:PORT]

Runs ``uosc-experiments recovery --random N --seed S`` twice, with ``--workers 1`` (in
process, no Dask) and with ``--workers W`` (or ``--scheduler``), both in the default
``modelled`` timing, each as a fresh process; prints both wall times (the commands' own,
cluster start-up included), their ratio, the tasks per second, and whether every result
agrees to the last bit (the wall-time fields aside). Exits 1 when they do not.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
if __package__ in (None, ''):  # run as a script from a source checkout
    sys.path.insert(0, str(REPO))

from uosc_ros.experiments.recovery_report import without_wall  # noqa: E402


def grid(
    args: argparse.Namespace, out: Path, where: list[str], check: bool = True
) -> tuple[float, int, dict[str, Any]]:
    """One run of the grid: (wall time of the command [s], its exit code, its results
    file); ``check``: a failed command raises."""
    cmd = [sys.executable, '-m', 'uosc_ros.experiments', 'recovery', '--random',
           str(args.random), '--seed', str(args.seed), '--rows', *args.rows, '--after',
           str(args.after), '--out', str(out), '--no-progress', *where]  # fmt: skip
    print('$', ' '.join(cmd[2:]), flush=True)
    t0 = time.perf_counter()
    code = subprocess.run(cmd, check=check, stdout=subprocess.DEVNULL).returncode
    wall = time.perf_counter() - t0
    return wall, code, json.loads((out / 'results-grid.json').read_text())


def identical(a: dict[str, Any], b: dict[str, Any]) -> bool:
    """Two results files agree on every result but the wall-time fields."""
    return [without_wall(r) for r in a['results']] == [without_wall(r) for r in b['results']]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--random', type=int, default=20, help='random cases')
    parser.add_argument('--seed', type=int, default=1)
    parser.add_argument('--rows', nargs='+', default=['recovery', 'dynamics_qp-1step'])
    parser.add_argument('--after', type=float, default=3.0)
    parser.add_argument('--workers', type=int, default=2)
    parser.add_argument('--scheduler', default=None)
    args = parser.parse_args(argv)
    parallel = ['--workers', str(args.workers)]
    if args.scheduler:
        parallel = ['--scheduler', args.scheduler]
    with tempfile.TemporaryDirectory() as tmp:
        t1, _, one = grid(args, Path(tmp) / 'one', ['--workers', '1'])
        tn, _, many = grid(args, Path(tmp) / 'many', parallel)
    same = identical(one, many)
    n = len(one['results'])
    prov = many['provenance']
    print(
        f'tasks: {n} ({args.random} cases x {len(args.rows)} rows), timing '
        f'{prov["timing"]["mode"]}, code {prov["code_version"]}, {prov["machine"]}'
    )
    print(f'--workers 1: {t1:.1f} s ({n / t1:.2f} tasks/s)')
    print(f'{" ".join(parallel)}: {tn:.1f} s ({n / tn:.2f} tasks/s, {prov["executor"]})')
    print(f'ratio: {t1 / tn:.2f}x')
    print(f'results identical: {same}' + ('' if same else ' (differences!)'))
    return 0 if same else 1


if __name__ == '__main__':
    sys.exit(main())
