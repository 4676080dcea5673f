"""Real-time scheduling requests: what the kernel grants is what is reported, refusals are
reported rather than raised, and threads started later do not inherit the policy.

These call the real kernel (``sched_setscheduler``); where this process may not have
SCHED_FIFO the same tests check that the refusal is reported and nothing else changed."""

from __future__ import annotations

import os
import sys
import threading
from collections.abc import Callable
from typing import Any

import pytest

from uosc_ros.nodes.realtime import (
    RealtimeRequest,
    describe_all,
    make_realtime,
    request_from_parameters,
    threads_named,
)

pytestmark = pytest.mark.skipif(not sys.platform.startswith('linux'), reason='Linux scheduling')


def _in_thread(fn: Callable[[], Any]) -> Any:
    """Run ``fn`` in a fresh thread (its policy dies with it) and return its result."""
    out: list[object] = []
    thread = threading.Thread(target=lambda: out.append(fn()))
    thread.start()
    thread.join()
    return out[0]


def test_grant_matches_the_kernel() -> None:
    """The grant's policy and priority are the kernel's for that thread (read back with
    os.sched_getscheduler independently); a refusal is listed, never raised; a thread the
    real-time thread starts has normal scheduling (SCHED_RESET_ON_FORK)."""
    interval = sys.getswitchinterval()

    def work() -> tuple[object, int, int, int]:
        grant = make_realtime(RealtimeRequest(priority=10, switch_interval=0.0))
        tid = threading.get_native_id()
        policy = os.sched_getscheduler(tid) & ~os.SCHED_RESET_ON_FORK
        child = _in_thread(lambda: os.sched_getscheduler(0))
        return grant, policy, os.sched_getparam(tid).sched_priority, int(child)

    grant, policy, priority, child = _in_thread(work)
    assert grant.fifo == (policy == os.SCHED_FIFO)
    assert grant.priority == priority
    if grant.fifo:
        assert priority == 10 and not grant.refused
        assert child == os.SCHED_OTHER
    else:
        assert grant.refused
    assert sys.getswitchinterval() == interval  # 0 leaves the switch interval alone
    assert 'tid' in describe_all([grant])


def test_priority_zero_changes_nothing_and_affinity_is_read_back() -> None:
    """Priority 0 leaves the policy as it was; an affinity request to one allowed CPU is
    what the kernel then reports for the thread."""
    cpu = min(os.sched_getaffinity(0))

    def work() -> tuple[object, int]:
        before = os.sched_getscheduler(0)
        grant = make_realtime(RealtimeRequest(priority=0, cpus=(cpu,), switch_interval=0.0))
        return grant, before

    grant, before = _in_thread(work)
    assert not grant.fifo and before == os.SCHED_OTHER
    assert grant.cpus == (cpu,) and not grant.refused


def test_parameters_are_checked() -> None:
    """Out-of-range priorities and CPUs are errors; -1 means any CPU, 0 turns it off."""
    for priority, cpu in ((-1, -1), (100, -1), (10, -2)):
        with pytest.raises(ValueError):
            request_from_parameters(priority, cpu)
    assert request_from_parameters(0, -1) == RealtimeRequest(0, (), 0.0)
    assert request_from_parameters(80, 1).cpus == (1,)
    assert RealtimeRequest(1).lower().priority == 1 and RealtimeRequest(0).lower().priority == 0


def test_threads_named_finds_this_thread() -> None:
    """Threads are found by the name the kernel knows them by (/proc/self/task/*/comm)."""

    def work() -> tuple[int, dict[int, str]]:
        tid = threading.get_native_id()
        with open(f'/proc/self/task/{tid}/comm', 'w') as handle:
            handle.write('uosc.probe.1')
        return tid, threads_named(['uosc.probe.'])

    tid, found = _in_thread(work)
    assert found == {tid: 'uosc.probe.1'}
