"""Node subprocesses for the demo, the tests and the benchmarks: start them on a ROS domain
of their own, stop them cleanly."""

from __future__ import annotations

import fcntl
import os
import signal
import subprocess
import tempfile
from pathlib import Path
from typing import IO

# Domains that keep discovery local and port numbers valid on Linux (ROS 2 docs: 0–101).
DOMAIN_RANGE = range(1, 102)
_LOCK_DIR = Path(tempfile.gettempdir()) / 'uosc_ros_domains'
_held: dict[int, IO[bytes]] = {}  # the domains this process holds, and their lock files


def claim_domain_id() -> int:
    """A ROS domain ID that no other live process of this machine has claimed.

    Each ID is an exclusive ``flock`` on a file under the temporary directory, held until this
    process exits (the kernel releases it even after SIGKILL), so parallel test runs,
    benchmarks and demos never hear each other. Calls in one process return distinct IDs.

    :raises RuntimeError: every ID of ``DOMAIN_RANGE`` is held.
    """
    _LOCK_DIR.mkdir(parents=True, exist_ok=True)
    start = os.getpid() % len(DOMAIN_RANGE)  # spread the first tries of parallel processes
    for offset in range(len(DOMAIN_RANGE)):
        domain = DOMAIN_RANGE[(start + offset) % len(DOMAIN_RANGE)]
        if domain in _held:
            continue
        handle = (_LOCK_DIR / f'{domain}.lock').open('wb')
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            handle.close()
            continue
        _held[domain] = handle
        return domain
    raise RuntimeError(f'every ROS domain in {DOMAIN_RANGE} is claimed by a live process')


def domain_lock_fds() -> tuple[int, ...]:
    """The file descriptors of the domain locks this process holds, for ``subprocess``'s
    ``pass_fds``: a node started with them shares the locks (one open file description), so
    its domain stays claimed while it lives, even after its launcher died (a benchmark killed
    without its children: its orphaned emulator then talked to the next claimant's nodes)."""
    return tuple(handle.fileno() for handle in _held.values())


def stop_process_group(proc: subprocess.Popen[bytes], timeout: float = 5.0) -> int | None:
    """SIGINT the process group (a node shuts down cleanly), wait up to ``timeout`` [s], then
    SIGKILL it; return the exit code. The process must have been started with
    ``start_new_session=True``.
    """
    if proc.poll() is None:
        try:
            os.killpg(proc.pid, signal.SIGINT)
            proc.wait(timeout=timeout)
        except (subprocess.TimeoutExpired, ProcessLookupError):
            pass
    if proc.poll() is None:
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        proc.wait(timeout=timeout)
    return proc.returncode
