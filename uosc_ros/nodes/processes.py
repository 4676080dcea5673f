"""Stopping node subprocesses started in their own process group (demo, tests, benchmarks)."""

from __future__ import annotations

import os
import signal
import subprocess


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
