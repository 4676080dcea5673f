"""The Dask side of :mod:`uosc_ros.experiments.execution` (imported only when it is used).

A ``LocalCluster`` of worker processes (one thread each, the scheduler's
``allowed-failures`` set to the retries; Dask's nanny starts them with the BLAS and OpenMP
thread variables at 1), or a ``Client`` of a running scheduler. Tasks go
only to workers of the client's code version; their results come back as they finish and
are put back in the grid's order.
"""

from __future__ import annotations

import logging
import time
import uuid
from collections.abc import Callable, Sequence
from typing import Any, TypeVar

from uosc_ros.experiments.provenance import code_version
from uosc_ros.experiments.tasks import (
    CLUSTER_HINT,
    START_TOPIC,
    ClusterUnavailableError,
    CodeVersionError,
    ExecutionOptions,
    GridTask,
    TaskOutcome,
    execute,
)

T = TypeVar('T')
CONNECT_TIMEOUT = 30.0  # [s] to reach a scheduler given by address
EVENT_WAIT = 2.0  # [s]


def _distributed() -> Any:
    try:
        import dask
        import distributed
    except ImportError as exc:
        raise ClusterUnavailableError(
            f'the cluster needs Dask: {CLUSTER_HINT}; or run with --workers 1'
        ) from exc
    return dask, distributed


def run_on_dask(
    tasks: Sequence[GridTask[T]],
    options: ExecutionOptions,
    on_result: Callable[[TaskOutcome[T]], None] | None,
) -> tuple[list[TaskOutcome[T]], str, list[str]]:
    """(outcomes in the grid's order, the executor's description, refused workers)."""
    dask, distributed = _distributed()
    settings = {
        'distributed.scheduler.allowed-failures': options.retries,
    }
    with dask.config.set(settings):
        if options.scheduler is not None:
            try:
                client = distributed.Client(options.scheduler, timeout=CONNECT_TIMEOUT)
            except OSError as exc:
                raise ClusterUnavailableError(
                    f'no Dask scheduler at {options.scheduler}: {exc}'
                ) from exc
            with client:
                return _run(client, tasks, options, on_result)
        n = options.worker_count
        with (
            distributed.LocalCluster(
                n_workers=n, threads_per_worker=1, processes=True, dashboard_address=':0',
                silence_logs=logging.CRITICAL,  # the outcomes carry the errors
            ) as cluster,
            distributed.Client(cluster) as client,
        ):  # fmt: skip
            return _run(client, tasks, options, on_result)


def accepted_workers(client: Any) -> tuple[list[str], list[str]]:
    """(workers of this code version, the others); raises when none is left."""
    mine = code_version()
    versions = client.run(code_version)
    ok = sorted(w for w, v in versions.items() if v == mine)
    refused = sorted(f'{w} (code {v})' for w, v in versions.items() if v != mine)
    if not ok:
        raise CodeVersionError(
            f'no worker runs this code ({mine}): ' + (', '.join(refused) or 'no workers')
        )
    return ok, refused


def _run(
    client: Any,
    tasks: Sequence[GridTask[T]],
    options: ExecutionOptions,
    on_result: Callable[[TaskOutcome[T]], None] | None,
) -> tuple[list[TaskOutcome[T]], str, list[str]]:
    from distributed import as_completed
    from tqdm import tqdm

    client.wait_for_workers(1, timeout=CONNECT_TIMEOUT)
    ok, refused = accepted_workers(client)
    version = code_version()
    run = uuid.uuid4().hex[:8]  # keys (and their start events) unique to this grid
    index: dict[str, int] = {}
    pending: dict[str, Any] = {}  # key -> future, until its result is here
    for i, task in enumerate(tasks):
        key = f'uosc-{run}-{i}-{task.name}'
        index[key] = i
        pending[key] = client.submit(
            execute, task.fn, task.args, version, task.name, key=key, pure=False,
            workers=ok, retries=options.retries,
        )  # fmt: skip
    outcomes: list[TaskOutcome[T]] = [TaskOutcome(t.name) for t in tasks]
    bar = tqdm(total=len(tasks), desc=options.label, unit='task', disable=not options.progress)
    try:
        for future in as_completed(list(pending.values())):
            outcome = outcomes[index[future.key]]
            if future.status == 'finished':
                outcome.value = future.result()
            else:
                exc = future.exception()
                outcome.error = f'{type(exc).__name__}: {exc}'
            # Released once here: a result kept on a worker that dies later would be
            # computed again (a second start that is not a retry).
            del pending[future.key]
            future.release()
            bar.update()
            if on_result is not None:
                on_result(outcome)
    except KeyboardInterrupt:
        client.cancel(list(pending.values()), force=True)
        raise
    finally:
        bar.close()
    _attempts(client, list(index), outcomes)
    return outcomes, options.executor, refused


def _attempts(client: Any, keys: list[str], outcomes: list[TaskOutcome[T]]) -> None:
    """Each task's attempts: the starts its workers logged (a task only queued on a worker
    that died is moved, not retried), waited for up to :data:`EVENT_WAIT` as the events
    may trail the results; and the worker that holds its result, or ran it last."""
    deadline = time.monotonic() + EVENT_WAIT
    while True:
        starts: dict[str, list[str]] = {}
        for _, event in client.get_events(START_TOPIC):
            starts.setdefault(str(event['key']), []).append(str(event['worker']))
        if all(k in starts for k in keys) or time.monotonic() > deadline:
            break
        time.sleep(0.05)
    holders = client.who_has(keys)
    for key, outcome in zip(keys, outcomes, strict=True):
        seen = starts.get(key, [])
        outcome.attempts = max(len(seen), 1)
        held = list(holders.get(key, ()))
        outcome.worker = held[0] if held else (seen[-1] if seen else '')
