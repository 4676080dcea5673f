"""One execution layer for the grid-shaped commands: serial in-process, or on Dask.

A grid is a sequence of :class:`GridTask` (a name, a picklable function and its arguments),
each independent of the others. :func:`run_tasks` runs them and returns one
:class:`TaskOutcome` per task **in the order of the grid**, whatever order they finished in:

- ``workers == 1`` and no scheduler: in this process, one after the other, without Dask;
- otherwise on Dask's ``distributed``: a ``LocalCluster`` of ``workers`` processes (one
  thread each; default: the machine's cores), or the running cluster at ``scheduler``
  (``tcp://HOST:PORT``, started with ``dask scheduler`` / ``dask worker``).

A task that raises is run once more (``retries``); a worker that dies under a task has it
rescheduled once (the scheduler's ``allowed-failures``; a cluster started by hand sets it,
README); a task that fails after that is reported in its outcome with its error, never
dropped. Every start of a task is logged to the scheduler, so the outcome says how many
attempts it took and on which worker it ended. Workers whose :func:`code_version` differs
from the client's are refused (no task goes to them), and every task checks it again where
it runs. Ctrl-C cancels the tasks and closes the cluster before it propagates.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any, Generic, TypeVar

from uosc_ros.errors import UoscError
from uosc_ros.experiments.provenance import code_version
from uosc_ros.experiments.threads import thread_environment, threads_pinned

T = TypeVar('T')
START_TOPIC = 'uosc-task-start'  # scheduler event of every attempt
CLUSTER_HINT = 'pip install "uosc_ros[cluster]" (Dask distributed), or run with --workers 1'


class ClusterUnavailableError(UoscError):
    """Dask's distributed is not installed, or the scheduler cannot be reached."""


class CodeVersionError(UoscError):
    """A worker runs other code than the client."""


class UnpinnedThreadsError(UoscError):
    """A worker's BLAS, OpenMP or numba thread count is not 1 (its results could differ in
    the last bits from the others')."""


@dataclass(frozen=True)
class GridTask(Generic[T]):
    """One independent piece of a grid: ``fn(*args)``."""

    name: str
    fn: Callable[..., T]
    args: tuple[Any, ...] = ()


@dataclass(frozen=True)
class ExecutionOptions:
    """How to run a grid."""

    workers: int | None = None  # None: the machine's cores; 1: in-process without Dask
    scheduler: str | None = None  # tcp://HOST:PORT of a running cluster
    retries: int = 1  # further attempts of a task that raised or whose worker died
    progress: bool = True
    label: str = 'grid'  # the progress bar's

    @property
    def serial(self) -> bool:
        return self.scheduler is None and self.worker_count == 1

    def for_tasks(self, count: int) -> ExecutionOptions:
        """No more local workers than tasks (one task: in-process, no cluster)."""
        if self.scheduler is not None or self.worker_count <= count:
            return self
        return replace(self, workers=max(count, 1))

    @property
    def worker_count(self) -> int:
        return self.workers if self.workers is not None else (os.cpu_count() or 1)

    @property
    def executor(self) -> str:
        """'serial', 'local cluster of N workers', or the scheduler's address."""
        if self.scheduler is not None:
            return self.scheduler
        return 'serial' if self.serial else f'local cluster of {self.worker_count} workers'


@dataclass
class TaskOutcome(Generic[T]):
    """What became of one task: its value, or the error of its last attempt."""

    name: str
    value: T | None = None
    error: str = ''  # '' when it succeeded
    attempts: int = 1
    worker: str = ''  # where its last attempt ran ('' in-process)

    @property
    def ok(self) -> bool:
        return not self.error


@dataclass
class GridRun(Generic[T]):
    """The outcomes of a grid in its order, and how it was run."""

    outcomes: list[TaskOutcome[T]]
    executor: str  # 'serial', 'local cluster of N workers' or the scheduler's address
    wall_time: float  # [s]
    refused: list[str] = field(default_factory=list)  # workers of another code version

    def values(self) -> list[T]:
        """The values of the tasks that succeeded, in the grid's order."""
        return [o.value for o in self.outcomes if o.ok and o.value is not None]

    def problems(self) -> list[str]:
        """One line per task retried or failed (what the reports print)."""
        lines = []
        for o in self.outcomes:
            if not o.ok:
                lines.append(f'failed after {o.attempts} attempts: {o.name}: {o.error}')
            elif o.attempts > 1:
                lines.append(f'retried: {o.name} ({o.attempts} attempts, ended on {o.worker})')
        return lines


def execute(fn: Callable[..., T], args: tuple[Any, ...], version: str, name: str) -> T:
    """One attempt of a task where it runs: the code version checked; on a Dask worker the
    thread variables checked and the start logged to the scheduler."""
    if code_version() != version:
        raise CodeVersionError(f'{name}: this worker runs code {code_version()}, not {version}')
    try:
        from distributed import get_worker

        worker = get_worker()
        if not threads_pinned():
            raise UnpinnedThreadsError(
                f'{name}: worker {worker.address} runs with {thread_environment()}; start '
                'it under a nanny (the default of dask worker) or with these variables at 1'
            )
        key = str(worker.get_current_task())
        worker.log_event(START_TOPIC, {'key': key, 'worker': worker.address})
    except (ImportError, ValueError):  # not on a Dask worker
        pass
    return fn(*args)


def run_tasks(
    tasks: Sequence[GridTask[T]],
    options: ExecutionOptions,
    on_result: Callable[[TaskOutcome[T]], None] | None = None,
) -> GridRun[T]:
    """Run ``tasks`` (module docstring); ``on_result`` sees each outcome as it arrives."""
    t0 = time.perf_counter()
    options = options.for_tasks(len(tasks))
    if options.serial:
        outcomes = _serial(tasks, options, on_result)
        return GridRun(outcomes, 'serial', time.perf_counter() - t0)
    from uosc_ros.experiments.cluster import run_on_dask

    outcomes, executor, refused = run_on_dask(tasks, options, on_result)
    return GridRun(outcomes, executor, time.perf_counter() - t0, refused)


def _serial(
    tasks: Sequence[GridTask[T]],
    options: ExecutionOptions,
    on_result: Callable[[TaskOutcome[T]], None] | None,
) -> list[TaskOutcome[T]]:
    from tqdm import tqdm

    version = code_version()
    outcomes: list[TaskOutcome[T]] = []
    for task in tqdm(tasks, desc=options.label, unit='task', disable=not options.progress):
        outcome: TaskOutcome[T] = TaskOutcome(task.name, attempts=0)
        while outcome.attempts <= options.retries:
            outcome.attempts += 1
            try:
                outcome.value = execute(task.fn, task.args, version, task.name)
                outcome.error = ''
                break
            except Exception as exc:  # reported in the outcome, never dropped
                outcome.error = f'{type(exc).__name__}: {exc}'
        outcomes.append(outcome)
        if on_result is not None:
            on_result(outcome)
    return outcomes
