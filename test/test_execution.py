"""The execution layer of the grids (uosc_ros.experiments.execution, .cluster): order,
retries, failures, refused workers, on the serial path and on real Dask clusters (a
LocalCluster, and a scheduler with workers started as separate processes, as on a cluster).

The task functions live in this module; Dask's workers import it by reference (the worker
processes inherit this process's ``sys.path``).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import psutil
import pytest

distributed = pytest.importorskip('distributed')  # requirements-dev.txt installs it

from uosc_ros.experiments import provenance  # noqa: E402
from uosc_ros.experiments.execution import (  # noqa: E402
    ClusterUnavailableError,
    CodeVersionError,
    ExecutionOptions,
    GridTask,
    execute,
    run_tasks,
)
from uosc_ros.nodes.processes import stop_process_group  # noqa: E402

pytestmark = pytest.mark.timeout(300)


def square_after(x: int, pause: float) -> int:
    """x², after ``pause`` seconds (later tasks finish first when their pause is shorter)."""
    time.sleep(pause)
    return x * x


def fail_once(flag: str, x: int) -> int:
    """Raises on its first attempt (no ``flag`` file yet), returns x on the next."""
    if not os.path.exists(flag):
        Path(flag).write_text('failed once')
        raise RuntimeError('first attempt fails')
    return x


def always_fail(x: int) -> int:
    raise ValueError(f'task {x} always fails')


def die_once(flag: str, x: int) -> int:
    """Kills its own worker process 0.5 s into its first attempt (as a crash would)."""
    if not os.path.exists(flag):
        Path(flag).write_text('died once')
        time.sleep(0.5)
        os._exit(1)
    return x


def worker_pid() -> int:
    return os.getpid()


def other_version() -> None:
    """Make this worker report another code version (as if it ran other code)."""
    from uosc_ros.experiments import tasks

    provenance.code_version = lambda: 'another-version'  # type: ignore[assignment]
    tasks.code_version = provenance.code_version  # type: ignore[attr-defined]


def tasks_squares(n: int = 8) -> list[GridTask[int]]:
    # decreasing pauses: on two workers the last tasks finish before the first ones
    return [GridTask(f't{i}', square_after, (i, 0.05 * (n - i))) for i in range(n)]


@pytest.fixture(scope='module')
def cluster() -> Iterator[object]:
    """A LocalCluster of two single-thread worker processes, shared by the module's tests."""
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=':0'
    ) as c:
        yield c


def options(cluster: object, **kw: object) -> ExecutionOptions:
    return ExecutionOptions(scheduler=cluster.scheduler_address, progress=False, **kw)  # type: ignore[attr-defined,arg-type]


@pytest.mark.parametrize('where', ['serial', 'cluster'])
def test_results_come_back_in_the_order_of_the_grid(where: str, cluster: object) -> None:
    """Tasks that finish in reverse order on two workers are returned in the grid's order,
    with the same values as in-process."""
    opts = ExecutionOptions(workers=1, progress=False) if where == 'serial' else options(cluster)
    seen: list[str] = []
    run = run_tasks(tasks_squares(), opts, lambda o: seen.append(o.name))
    assert [o.name for o in run.outcomes] == [f't{i}' for i in range(8)]
    assert run.values() == [i * i for i in range(8)]
    assert sorted(seen) == sorted(o.name for o in run.outcomes)  # each reported once
    if where == 'cluster':
        assert seen != [o.name for o in run.outcomes]  # they did finish out of order
        assert len({o.worker for o in run.outcomes}) == 2  # both workers ran tasks


@pytest.mark.parametrize('where', ['serial', 'cluster'])
def test_a_task_that_raises_is_retried_once_then_reported(
    where: str, cluster: object, tmp_path: Path
) -> None:
    """A task failing once succeeds on its retry (named as retried); one failing always is
    in the outcomes with its error after two attempts, the others are unaffected."""
    tasks = [
        GridTask('ok', square_after, (3, 0.0)),
        GridTask('flaky', fail_once, (str(tmp_path / f'flag-{where}'), 7)),
        GridTask('broken', always_fail, (5,)),
    ]
    opts = ExecutionOptions(workers=1, progress=False) if where == 'serial' else options(cluster)
    run = run_tasks(tasks, opts)
    ok, flaky, broken = run.outcomes
    assert (ok.value, ok.attempts, ok.ok) == (9, 1, True)
    assert (flaky.value, flaky.attempts, flaky.ok) == (7, 2, True)
    assert not broken.ok and broken.attempts == 2 and broken.value is None
    assert 'ValueError: task 5 always fails' in broken.error
    assert run.values() == [9, 7]
    problems = run.problems()
    assert any(p.startswith('retried: flaky') for p in problems)
    assert any(p.startswith('failed after 2 attempts: broken') for p in problems)


def test_a_task_whose_worker_dies_is_rescheduled_and_named(tmp_path: Path) -> None:
    """The worker under a task exits (its nanny starts a new one); the scheduler reruns the
    task once (allowed-failures = retries), the grid completes, and the task is named."""
    tasks = [GridTask('dies', die_once, (str(tmp_path / 'died'), 11))]
    tasks += [GridTask(f'p{i}', square_after, (i, 0.1)) for i in range(4)]
    run = run_tasks(tasks, ExecutionOptions(workers=2, progress=False))
    assert run.executor == 'local cluster of 2 workers'
    assert run.values() == [11, 0, 1, 4, 9]
    assert run.outcomes[0].attempts == 2
    assert run.problems() == [f'retried: dies (2 attempts, ended on {run.outcomes[0].worker})']


def test_a_worker_of_another_code_version_is_refused() -> None:
    """One of two workers reports another code version: it is refused by name and no task
    runs on it; every task checks the version where it runs too."""
    with (
        distributed.LocalCluster(n_workers=2, threads_per_worker=1, dashboard_address=':0') as c,
        distributed.Client(c) as client,
    ):
        client.wait_for_workers(2)
        odd = sorted(client.scheduler_info()['workers'])[0]
        client.run(other_version, workers=[odd])
        run = run_tasks(tasks_squares(4), ExecutionOptions(scheduler=c.scheduler_address,
                                                          progress=False))  # fmt: skip
        assert run.refused == [f'{odd} (code another-version)']
        assert run.values() == [0, 1, 4, 9]
        assert {o.worker for o in run.outcomes} == set(client.scheduler_info()['workers']) - {odd}
        f = client.submit(execute, square_after, (2, 0.0), provenance.code_version(), 'direct',
                          workers=[odd], pure=False)  # fmt: skip
        with pytest.raises(CodeVersionError, match='another-version'):
            f.result(timeout=60)
        client.run(other_version)  # every worker: none left
        with pytest.raises(CodeVersionError, match='no worker runs this code'):
            run_tasks(tasks_squares(2), ExecutionOptions(scheduler=c.scheduler_address,
                                                        progress=False))  # fmt: skip


def test_without_dask_the_cluster_says_how_to_get_it(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """With distributed not importable: asking for two workers raises the install hint;
    saying nothing runs the grid in-process and prints the hint; ``--workers 1`` runs
    without a word."""
    monkeypatch.setitem(sys.modules, 'distributed', None)
    with pytest.raises(ClusterUnavailableError, match=r'uosc_ros\[cluster\]'):
        run_tasks(tasks_squares(2), ExecutionOptions(workers=2, progress=False))
    run = run_tasks(tasks_squares(3), ExecutionOptions(progress=False))
    assert run.executor == 'serial' and run.values() == [0, 1, 4]
    assert 'uosc_ros[cluster]' in capsys.readouterr().err
    run = run_tasks(tasks_squares(2), ExecutionOptions(workers=1, progress=False))
    assert run.values() == [0, 1] and capsys.readouterr().err == ''


def test_an_unreachable_scheduler_is_a_clear_error() -> None:
    with pytest.raises(ClusterUnavailableError, match='no Dask scheduler at tcp://127.0.0.1:9'):
        run_tasks(tasks_squares(1), ExecutionOptions(scheduler='tcp://127.0.0.1:9',
                                                     progress=False))  # fmt: skip


def _dask(*args: str) -> subprocess.Popen[bytes]:
    env = {**os.environ, 'PYTHONPATH': os.pathsep.join(sys.path),
           'DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES': '1'}  # fmt: skip
    exe = Path(sys.executable).with_name('dask')
    return subprocess.Popen([str(exe), *args], env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)  # fmt: skip


def test_a_hand_started_cluster_survives_a_killed_worker(tmp_path: Path) -> None:
    """``dask scheduler`` and two ``dask worker`` processes (as a user starts them on a
    cluster); one worker process tree is killed (SIGKILL) while it runs a task: the grid
    completes on the other, and the task it held is named as retried."""
    address_file = tmp_path / 'scheduler.json'
    procs = [_dask('scheduler', '--host', '127.0.0.1', '--port', '0', '--no-dashboard',
                   '--scheduler-file', str(address_file))]  # fmt: skip
    try:
        deadline = time.monotonic() + 60
        while not address_file.exists() and time.monotonic() < deadline:
            time.sleep(0.2)
        for _ in range(2):
            procs.append(_dask('worker', '--scheduler-file', str(address_file),
                               '--nthreads', '1', '--no-dashboard'))  # fmt: skip
        with distributed.Client(scheduler_file=str(address_file)) as client:
            client.wait_for_workers(2, timeout=60)
            address = client.scheduler.address
            pids = client.run(worker_pid)
        victim_pid = pids[sorted(pids)[0]]
        victim = next(p for p in procs[1:] if victim_pid in _family(p.pid))
        tasks = [GridTask(f't{i}', square_after, (i, 1.0)) for i in range(6)]
        killer = _kill_after(victim, 0.6)
        run = run_tasks(tasks, ExecutionOptions(scheduler=address, progress=False))
        killer.join()
        assert run.values() == [i * i for i in range(6)]
        retried = [o for o in run.outcomes if o.attempts == 2]
        assert len(retried) == 1, run.outcomes
        assert run.problems() == [
            f'retried: {retried[0].name} (2 attempts, ended on {retried[0].worker})'
        ]
    finally:
        for p in procs:
            stop_process_group(p)


def _kill_after(proc: subprocess.Popen[bytes], seconds: float) -> object:
    import threading

    def kill() -> None:
        time.sleep(seconds)
        os.killpg(proc.pid, signal.SIGKILL)

    thread = threading.Thread(target=kill)
    thread.start()
    return thread


def test_ctrl_c_stops_the_grid_and_its_local_cluster(tmp_path: Path) -> None:
    """SIGINT to ``uosc-experiments recovery --workers 2`` while its tasks run: the command
    exits with 130 and leaves no process behind (the LocalCluster's nanny and workers)."""
    cmd = [sys.executable, '-m', 'uosc_ros.experiments', 'recovery', '--random', '6', '--seed',
           '3', '--rows', 'recovery', '--workers', '2', '--latency', '0.1', '--out',
           str(tmp_path), '--no-progress']  # fmt: skip
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and len(_workers(proc.pid)) < 2:
            time.sleep(0.2)  # the two worker processes are up
        time.sleep(3.0)  # tasks running
        children = _descendants(proc.pid)
        assert len(_workers(proc.pid)) == 2, children
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err[-2000:]
    assert 'interrupted; tasks cancelled, cluster closed' in err
    time.sleep(1.0)
    assert [pid for pid in children if _alive(pid)] == []


def _family(pid: int) -> set[int]:
    """``pid`` and its descendants."""
    return {pid} | {c.pid for c in psutil.Process(pid).children(recursive=True)}


def _descendants(pid: int) -> list[int]:
    return [c.pid for c in psutil.Process(pid).children(recursive=True)]


def _workers(pid: int) -> list[int]:
    """The descendants of ``pid`` that multiprocessing spawned (the Dask workers)."""
    found = []
    for child in psutil.Process(pid).children(recursive=True):
        try:
            if 'spawn_main' in ' '.join(child.cmdline()):
                found.append(child.pid)
        except psutil.NoSuchProcess:
            pass
    return found


def _alive(pid: int) -> bool:
    try:
        return psutil.Process(pid).status() != psutil.STATUS_ZOMBIE
    except psutil.NoSuchProcess:
        return False
