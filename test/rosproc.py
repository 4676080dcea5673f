"""Helpers of the ROS tests: node subprocesses that are always killed, and spinning until."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from uosc_ros.nodes.processes import domain_lock_fds, stop_process_group

REPO = Path(__file__).resolve().parent.parent


def start_node(
    module: str, *ros_args: str, log: Path, env_extra: dict[str, str] | None = None
) -> subprocess.Popen[bytes]:
    """Start ``python -m module --ros-args ...`` in its own process group, output to ``log``.

    The environment (ROS_DOMAIN_ID, localhost discovery) is inherited from conftest, plus
    ``env_extra``.
    """
    env = {**os.environ, **(env_extra or {})}
    env['PYTHONPATH'] = str(REPO) + os.pathsep + env.get('PYTHONPATH', '')
    env['PYTHONUNBUFFERED'] = '1'
    args = [sys.executable, '-m', module]
    if ros_args:
        args += ['--ros-args', *ros_args]
    handle = log.open('wb')
    return subprocess.Popen(
        args, stdout=handle, stderr=subprocess.STDOUT, env=env, start_new_session=True,
        pass_fds=domain_lock_fds(),
    )  # fmt: skip


def start_executable(path: Path, *args: str, log: Path) -> subprocess.Popen[bytes]:
    """Start the installed executable ``path`` (a console script) with ``args``, in its own
    process group, output to ``log``; this checkout's package first on the path, as
    :func:`start_node` does."""
    env = dict(os.environ)
    env['PYTHONPATH'] = str(REPO) + os.pathsep + env.get('PYTHONPATH', '')
    env['PYTHONUNBUFFERED'] = '1'
    handle = log.open('wb')
    return subprocess.Popen(
        [str(path), *args], stdout=handle, stderr=subprocess.STDOUT, env=env,
        start_new_session=True, pass_fds=domain_lock_fds(),
    )  # fmt: skip


stop_node = stop_process_group  # the tests' name for it


def spin_until(
    executor: Any, predicate: Callable[[], bool], timeout: float, step: float = 0.01
) -> bool:
    """Spin ``executor`` until ``predicate()`` holds or ``timeout`` [s] passes."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        executor.spin_once(timeout_sec=step)
    return predicate()
