"""The recovery grid on a hand-started Dask cluster, one of whose workers is killed mid-grid.

    python benchmarks/bench_grid_cluster.py [--random 20] [--seed 1] [--kill-after 20]

Starts what a user starts on a cluster (README, "Grids on a cluster"), here on this machine:
``dask scheduler`` and two ``dask worker --nthreads 1`` processes, each in its own process
group. Runs ``uosc-experiments recovery --random N --seed S --scheduler tcp://…`` and, after
``--kill-after`` seconds, kills one worker's whole process tree (SIGKILL: nanny and worker,
as a machine that disappears); the grid must complete on the other worker. Then runs the
same grid with ``--workers 1`` and prints: the wall times, whether every result agrees to
the last bit (the wall-time fields aside), and the tasks the results name as retried.
Exits 1 when the results differ or the grid did not complete.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
if __package__ in (None, ''):  # run as a script from a source checkout
    sys.path.insert(0, str(REPO))

from bench_grid_workers import grid, identical  # noqa: E402 (the same grid command)

from uosc_ros.nodes.processes import stop_process_group  # noqa: E402


def dask(*args: str) -> subprocess.Popen[bytes]:
    """A ``dask`` command of this venv in its own process group (allowed-failures 1: a
    task is rescheduled once after its worker dies, as the README's commands set it)."""
    env = {**os.environ, 'DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES': '1'}
    exe = Path(sys.executable).with_name('dask')
    return subprocess.Popen([str(exe), *args], env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--random', type=int, default=20)
    parser.add_argument('--seed', type=int, default=1)
    parser.add_argument('--rows', nargs='+', default=['recovery', 'dynamics_qp-1step'])
    parser.add_argument('--after', type=float, default=3.0)
    parser.add_argument('--kill-after', type=float, default=20.0, help='[s] into the grid')
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        address_file = Path(tmp) / 'scheduler.json'
        procs = [dask('scheduler', '--host', '127.0.0.1', '--port', '0', '--no-dashboard',
                      '--scheduler-file', str(address_file))]  # fmt: skip
        try:
            while not address_file.exists():
                time.sleep(0.2)
            address = json.loads(address_file.read_text())['address']
            procs += [dask('worker', address, '--nthreads', '1', '--no-dashboard')
                      for _ in range(2)]  # fmt: skip
            time.sleep(5.0)  # the workers register
            victim = procs[1]

            def kill() -> None:
                time.sleep(args.kill_after)
                os.killpg(victim.pid, signal.SIGKILL)
                print(f'killed worker process group {victim.pid} at {args.kill_after:.0f} s',
                      flush=True)  # fmt: skip

            import threading

            killer = threading.Thread(target=kill, daemon=True)
            killer.start()
            where = ['--scheduler', address]
            tc, code, cluster = grid(args, Path(tmp) / 'cluster', where, check=False)
            killer.join()
        finally:
            for p in procs:
                stop_process_group(p)
        t1, _, serial = grid(args, Path(tmp) / 'serial', ['--workers', '1'])
    same = identical(serial, cluster)
    n = len(serial['results'])
    print(f'cluster ({address}, one of 2 workers killed): {tc:.1f} s, exit {code}, '
          f'{len(cluster["results"])}/{n} results')  # fmt: skip
    print(f'--workers 1: {t1:.1f} s')
    for task in cluster['tasks']:
        print(f'retried or failed: {task}')
    print(f'results identical: {same}')
    return 0 if same and code == 0 else 1


if __name__ == '__main__':
    sys.exit(main())
