"""The pieces of a grid that travel to its workers: a task, its options, its outcome, one
attempt of it (:func:`execute`), and the errors of the execution layer
(:mod:`uosc_ros.experiments.execution` runs the tasks, :mod:`~uosc_ros.experiments.cluster`
on Dask)."""

from __future__ import annotations

import os
import sys
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any, Generic, TypeVar

from uosc_ros.errors import UoscError
from uosc_ros.experiments.provenance import code_version
from uosc_ros.experiments.threads import thread_environment, threads_pinned

T = TypeVar('T')
START_TOPIC = 'uosc-task-start'  # scheduler event of every attempt
CLUSTER_HINT = 'pip install "uosc_ros[cluster]" (Dask distributed)'


class ClusterUnavailableError(UoscError):
    """Dask's distributed is not installed, or the scheduler cannot be reached."""


class CodeVersionError(UoscError):
    """A worker runs other code than the client."""


class UnpinnedThreadsError(UoscError):
    """A worker's BLAS or OpenMP thread count is not 1 (its results could differ in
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

    @property
    def problem(self) -> str:
        """The line a report prints for it: failed, retried, or '' (first attempt ok)."""
        if not self.ok:
            return f'failed after {self.attempts} attempts: {self.name}: {self.error}'
        if self.attempts > 1:
            return f'retried: {self.name} ({self.attempts} attempts, ended on {self.worker})'
        return ''


def execute(fn: Callable[..., T], args: tuple[Any, ...], version: str, name: str) -> T:
    """One attempt of a task where it runs: the code version checked; on a Dask worker the
    thread variables checked and the start logged to the scheduler."""
    if code_version() != version:
        raise CodeVersionError(f'{name}: this worker runs code {code_version()}, not {version}')
    worker = _dask_worker()
    if worker is not None:
        if not threads_pinned():
            raise UnpinnedThreadsError(
                f'{name}: worker {worker.address} runs with {thread_environment()}; start '
                'it under a nanny (the default of dask worker) or with these variables at 1'
            )
        key = str(worker.get_current_task())
        worker.log_event(START_TOPIC, {'key': key, 'worker': worker.address})
    return fn(*args)


def _dask_worker() -> Any:
    """The Dask worker running this task, or None (in-process: Dask not even imported)."""
    if sys.modules.get('distributed') is None:
        return None
    try:
        from distributed import get_worker

        return get_worker()
    except (ImportError, ValueError):  # Dask is loaded, but this is not one of its workers
        return None
