"""Real-time scheduling of a node's 1 kHz thread, where the process may have it (Linux).

:func:`make_realtime` asks the kernel for ``SCHED_FIFO`` at a priority and, optionally, for
a CPU affinity, for one thread (by its native id), and reads back what was granted: an
unprivileged process, a container without ``CAP_SYS_NICE``, or a kernel without RT
scheduling keeps ``SCHED_OTHER``, and the node runs on, saying so in its log line. The
policy is requested with ``SCHED_RESET_ON_FORK``, so threads and processes started later by
that thread (a worker process, a feeder thread) get the normal policy back instead of
inheriting a real-time one that could starve the loop.

It also shortens CPython's GIL switch interval (``sys.setswitchinterval``, 5 ms by default):
a thread that wakes for a deadline while another holds the GIL in pure Python waits at most
that long before the holder is asked to let go.
"""

from __future__ import annotations

import os
import sys
import threading
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field, replace

from uosc_ros.errors import ConfigError

DEFAULT_PRIORITY = 80  # SCHED_FIFO priority of the 1 kHz threads (1-99); 0 = do not ask
DEFAULT_SWITCH_INTERVAL = 2e-4  # [s] GIL switch interval while a real-time thread runs


@dataclass(frozen=True)
class RealtimeRequest:
    """What to ask for one thread.

    :param priority: ``SCHED_FIFO`` priority 1-99, or 0 to leave the policy as it is.
    :param cpus: CPUs to pin the thread to; empty leaves the affinity as it is.
    :param switch_interval: GIL switch interval [s] of the process; 0 leaves it.
    """

    priority: int = DEFAULT_PRIORITY
    cpus: tuple[int, ...] = ()
    switch_interval: float = DEFAULT_SWITCH_INTERVAL

    def __post_init__(self) -> None:
        if not 0 <= self.priority <= 99:
            raise ConfigError(f'SCHED_FIFO priority must be in 0..99, not {self.priority}')
        if any(cpu < 0 for cpu in self.cpus):
            raise ConfigError(f'CPU numbers must be ≥ 0, not {self.cpus}')
        if self.switch_interval < 0.0:
            raise ConfigError('the switch interval must be ≥ 0')

    def lower(self, by: int = 1) -> RealtimeRequest:
        """The same request ``by`` priority levels lower (at least 1; off stays off)."""
        return replace(self, priority=max(self.priority - by, 1) if self.priority else 0)


@dataclass(frozen=True)
class RealtimeGrant:
    """What the thread has after the request (read back from the kernel)."""

    thread: str  # name and native id
    fifo: bool  # the policy is SCHED_FIFO
    priority: int  # its static priority (0 under SCHED_OTHER)
    cpus: tuple[int, ...]  # its affinity
    switch_interval: float  # [s] the process's GIL switch interval
    refused: tuple[str, ...] = field(default=())  # what was asked and not granted, and why

    def describe(self) -> str:
        """One log line: the policy, priority, CPUs and what was refused."""
        policy = f'SCHED_FIFO {self.priority}' if self.fifo else 'SCHED_OTHER'
        text = (
            f'{self.thread}: {policy}, CPUs {list(self.cpus)}, '
            f'GIL switch interval {1e6 * self.switch_interval:.0f} µs'
        )
        if self.refused:
            text += '; not granted: ' + '; '.join(self.refused)
        return text


def _policy(tid: int) -> tuple[bool, int]:
    try:
        policy = os.sched_getscheduler(tid) & ~getattr(os, 'SCHED_RESET_ON_FORK', 0)
        fifo = policy == os.SCHED_FIFO
        return fifo, os.sched_getparam(tid).sched_priority
    except (OSError, AttributeError):
        return False, 0


def _affinity(tid: int) -> tuple[int, ...]:
    try:
        return tuple(sorted(os.sched_getaffinity(tid)))
    except (OSError, AttributeError):
        return ()


def make_realtime(
    request: RealtimeRequest, tid: int | None = None, label: str | None = None
) -> RealtimeGrant:
    """Apply ``request`` to thread ``tid`` (default: the calling thread) and report.

    Never raises for a refusal: what the kernel refuses is listed in ``refused``.
    """
    if tid is None:
        tid = threading.get_native_id()
        label = label or threading.current_thread().name
    refused: list[str] = []
    if request.priority > 0:
        if not hasattr(os, 'sched_setscheduler'):
            refused.append(f'SCHED_FIFO {request.priority} (no sched_setscheduler here)')
        else:
            flags = os.SCHED_FIFO | getattr(os, 'SCHED_RESET_ON_FORK', 0)
            try:
                os.sched_setscheduler(tid, flags, os.sched_param(request.priority))
            except OSError as exc:
                refused.append(f'SCHED_FIFO {request.priority} ({exc.strerror or exc})')
    if request.cpus:
        try:
            os.sched_setaffinity(tid, set(request.cpus))
        except (OSError, AttributeError, ValueError) as exc:
            refused.append(f'CPUs {list(request.cpus)} ({exc})')
    if request.switch_interval > 0.0:
        sys.setswitchinterval(request.switch_interval)
    fifo, priority = _policy(tid)
    return RealtimeGrant(
        thread=f'{label or "thread"} (tid {tid})',
        fifo=fifo,
        priority=priority,
        cpus=_affinity(tid),
        switch_interval=sys.getswitchinterval(),
        refused=tuple(refused),
    )


DDS_RECEIVE_THREADS = ('dds.shm.', 'dds.udp.')  # Fast DDS's receive threads (by name)


def threads_named(prefixes: Iterable[str]) -> dict[int, str]:
    """Native id → name of this process's threads whose name starts with a prefix
    (``/proc/self/task``; empty where there is none). Fast DDS names its receive threads
    ``dds.shm.<port>`` and ``dds.udp.<port>`` (the shared-memory watchdog ``dds.shm.wdog``
    is left out)."""
    prefixes = tuple(prefixes)
    out: dict[int, str] = {}
    try:
        tasks = os.listdir('/proc/self/task')
    except OSError:
        return out
    for task in tasks:
        try:
            with open(f'/proc/self/task/{task}/comm') as handle:
                name = handle.read().strip()
        except OSError:
            continue
        if name.startswith(prefixes) and not name.endswith('.wdog'):
            out[int(task)] = name
    return out


def make_threads_realtime(
    request: RealtimeRequest, prefixes: Iterable[str] = DDS_RECEIVE_THREADS
) -> list[RealtimeGrant]:
    """Apply ``request`` to every thread of this process named with one of ``prefixes``."""
    return [make_realtime(request, tid, name) for tid, name in threads_named(prefixes).items()]


def describe_all(grants: list[RealtimeGrant]) -> str:
    """The grants of a loop thread and its helper threads in one log line."""
    if not grants:
        return 'real-time scheduling: nothing asked'
    first, rest = grants[0], grants[1:]
    text = f'real-time scheduling: {first.describe()}'
    if rest:
        kinds = sorted({f'SCHED_FIFO {g.priority}' if g.fifo else 'SCHED_OTHER' for g in rest})
        names = ', '.join(g.thread.split(' (')[0] for g in rest)
        text += f'; {len(rest)} DDS receive threads ({names}): {" / ".join(kinds)}'
        refused = sorted({r for g in rest for r in g.refused})
        if refused:
            text += '; not granted to them: ' + '; '.join(refused)
    return text


def make_loop_realtime(
    request: RealtimeRequest, label: str, log: Callable[[str], object]
) -> list[RealtimeGrant]:
    """The calling thread (a node's 1 kHz loop) at ``request``, Fast DDS's receive threads
    one priority below it; log one line with what was granted and return the grants."""
    grants = [make_realtime(request, label=label), *make_threads_realtime(request.lower())]
    log(describe_all(grants))
    return grants


def request_from_parameters(
    priority: int, cpu: int, switch_interval: float = DEFAULT_SWITCH_INTERVAL
) -> RealtimeRequest:
    """A request from node parameters: ``realtime_priority`` (0 = off) and ``realtime_cpu``
    (-1 = any CPU).

    :raises ConfigError: a priority outside 0..99 or a CPU below -1.
    """
    if int(cpu) < -1:
        raise ConfigError(f'realtime_cpu must be -1 (any) or a CPU number, not {cpu}')
    cpus = () if int(cpu) == -1 else (int(cpu),)
    return RealtimeRequest(int(priority), cpus, float(switch_interval) if priority else 0.0)
