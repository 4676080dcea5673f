"""One execution layer for the grid-shaped commands: serial in-process, or on Dask.

A grid is a sequence of :class:`GridTask` (a name, a picklable function and its arguments),
each independent of the others. :func:`run_tasks` runs them and returns one
:class:`TaskOutcome` per task **in the order of the grid**, whatever order they finished in:

- ``workers == 1`` and no scheduler: in this process, one after the other, without Dask
  (also when nothing was said and Dask is not installed, with a line saying how to get it);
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

import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Generic, TypeVar

from uosc_ros.experiments.provenance import code_version
from uosc_ros.experiments.tasks import (
    CLUSTER_HINT,
    ClusterUnavailableError,
    CodeVersionError,
    ExecutionOptions,
    GridTask,
    TaskOutcome,
    UnpinnedThreadsError,
    execute,
)

T = TypeVar('T')
__all__ = ['ClusterUnavailableError', 'CodeVersionError', 'ExecutionOptions', 'GridRun',
           'GridTask', 'TaskOutcome', 'UnpinnedThreadsError', 'execute', 'run_tasks']  # fmt: skip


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

    @property
    def ok(self) -> bool:
        """Every task succeeded (some perhaps on their retry)."""
        return all(o.ok for o in self.outcomes)

    def failures(self) -> list[str]:
        """One line per task that failed after its retries."""
        return [o.problem for o in self.outcomes if not o.ok]

    def problems(self) -> list[str]:
        """One line per task retried or failed, in the grid's order (what reports print)."""
        return [o.problem for o in self.outcomes if o.problem]


def run_tasks(
    tasks: Sequence[GridTask[T]],
    options: ExecutionOptions,
    on_result: Callable[[TaskOutcome[T]], None] | None = None,
) -> GridRun[T]:
    """Run ``tasks`` (module docstring); ``on_result`` sees each outcome as it arrives."""
    t0 = time.perf_counter()
    options = options.for_tasks(len(tasks))
    if options.workers is None and options.scheduler is None and not dask_available():
        # Nothing asked for a cluster: run here, and say how to get one.
        print(f'uosc-experiments: running in this process; for workers, {CLUSTER_HINT}',
              file=sys.stderr)  # fmt: skip
        options = replace(options, workers=1)
    if options.serial:
        outcomes = _serial(tasks, options, on_result)
        return GridRun(outcomes, 'serial', time.perf_counter() - t0)
    from uosc_ros.experiments.cluster import run_on_dask

    outcomes, executor, refused = run_on_dask(tasks, options, on_result)
    return GridRun(outcomes, executor, time.perf_counter() - t0, refused)


def dask_available() -> bool:
    """Whether Dask's distributed can be imported here."""
    try:
        import distributed  # noqa: F401
    except ImportError:
        return False
    return True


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
