"""The child side of the fault-reaction worker (:mod:`uosc_ros.reactions.worker`).

``serve`` runs in the spawned, niced process: it builds the reaction policy of the
configuration (``ReactionPolicy``, or ``RecoveryPolicy`` for ``fault_plan.kind:
recovery``), answers precompute batches and urgent requests with reactions, and a recovery's
re-plans and what-if plans at once, ahead of any queued job. ``sigint_ignored`` keeps a
Ctrl-C during the spawn from becoming a traceback in the child.
"""

from __future__ import annotations

import contextlib
import os
import signal
import time
from collections import deque
from collections.abc import Iterator
from multiprocessing.connection import Connection

from uosc_ros.config import ControllerConfig, FaultPlanKind
from uosc_ros.core.reaction import Reaction
from uosc_ros.reactions.worker_messages import (
    Batch,
    Job,
    NewConfig,
    Replanned,
    ReplanRequest,
    ToChild,
    WhatIf,
    WhatIfPlanned,
)


@contextlib.contextmanager
def sigint_ignored() -> Iterator[None]:
    """Ignore SIGINT in this process while a child is spawned: the child inherits the
    disposition through exec, and Python installs its KeyboardInterrupt handler only where
    SIGINT is not ignored, so a Ctrl-C while the child still imports is no traceback.
    Outside the main thread (where handlers cannot be set) nothing changes."""
    try:
        previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    except ValueError:  # not the main thread
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


def serve(conn: Connection, config: ControllerConfig, nice: int) -> None:  # pragma: no cover
    """The child process (coverage does not follow it; the tests drive it for real)."""
    from uosc_ros.reactions.policy import ReactionPolicy
    from uosc_ros.reactions.recovery_policy import RecoveryPolicy

    def make(c: ControllerConfig) -> ReactionPolicy | RecoveryPolicy:
        recovery = c.fault_plan.kind is FaultPlanKind.RECOVERY
        return RecoveryPolicy(c) if recovery else ReactionPolicy(c)

    # Ctrl-C in a terminal reaches the whole process group: the controller ends this process
    # (close(), or EOF on the pipe when it is gone), so a SIGINT here is not a traceback.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        os.nice(nice)
    except OSError:
        pass
    policy = make(config)
    jobs: deque[Job] = deque()
    while True:
        try:
            if not jobs or conn.poll():
                msg: ToChild = conn.recv()
                if msg is None:
                    return
                if isinstance(msg, NewConfig):  # the controller's gains or weights changed
                    policy = make(msg.config)  # the queued jobs are done with it
                elif isinstance(msg, ReplanRequest):  # a recovery's: at once, ahead of jobs
                    replanned = None
                    if isinstance(policy, RecoveryPolicy):
                        try:
                            replanned = policy.replan(msg.key, msg.state, msg.plan_t0)
                        except Exception:  # a failed re-plan leaves the plan in force
                            replanned = None
                    conn.send(Replanned(msg.key, msg.stamp, replanned))
                elif isinstance(msg, WhatIf):  # while moving: at once, ahead of jobs
                    what_if = None
                    if isinstance(policy, RecoveryPolicy):
                        try:
                            what_if = policy.what_if(msg.job.query())
                        except Exception:  # no what-if plan: a failure plans from scratch
                            what_if = None
                    conn.send(WhatIfPlanned(msg.job.key, msg.job.stamp, what_if))
                elif isinstance(msg, Batch):  # a new batch replaces what is left of the old
                    jobs = deque(j for j in jobs if j.urgent) + deque(msg.jobs)
                else:
                    jobs.appendleft(msg)  # urgent first
                continue
            job = jobs.popleft()
            start = time.perf_counter()
            try:
                query = job.query()
                if isinstance(policy, RecoveryPolicy):
                    reaction = policy.start(query)
                else:
                    reaction = policy.react(query)
            except Exception:  # a failed reaction is the QP alone, not a dead worker
                elapsed = time.perf_counter() - start
                reaction = Reaction(job.key, job.q, job.v, job.x, job.stamp, None, None, elapsed)
            conn.send(reaction)
        except (EOFError, OSError, BrokenPipeError):
            return  # the controller is gone
