"""Tests of the ROS domain claims (``uosc_ros.nodes.processes``): real processes and real
``flock`` locks, no ROS needed."""

from __future__ import annotations

import fcntl
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from uosc_ros.nodes import processes

REPO = Path(__file__).resolve().parents[1]

# A launcher: claims a domain, starts a long-lived child with the claim's descriptors (as
# test/rosproc.py and the benchmarks start nodes), prints the domain and the child's pid,
# and exits without stopping the child (a benchmark killed without its children).
LAUNCHER = """
import subprocess, sys
from uosc_ros.nodes.processes import claim_domain_id, domain_lock_fds
domain = claim_domain_id()
child = subprocess.Popen([sys.executable, '-c', 'import time; time.sleep(60)'],
                         pass_fds=domain_lock_fds(), start_new_session=True,
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
print(domain, child.pid, flush=True)
"""


def _held(domain: int) -> bool:
    """Whether some live process holds ``domain``'s lock (a non-blocking flock fails)."""
    path = processes._LOCK_DIR / f'{domain}.lock'
    with path.open('wb') as handle:
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            return True
        fcntl.flock(handle, fcntl.LOCK_UN)
        return False


def test_a_node_outliving_its_launcher_keeps_the_domain_claimed() -> None:
    """The launcher exits; its child, started with ``domain_lock_fds()``, still holds the
    domain's lock, so no later claimant gets that domain while the child lives; once the
    child is gone the domain is free again."""
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get('PYTHONPATH', ''))
    out = subprocess.run(
        [sys.executable, '-c', LAUNCHER], env=env, capture_output=True, text=True, timeout=60,
        check=True,
    )  # fmt: skip
    domain, pid = (int(word) for word in out.stdout.split())
    try:
        assert _held(domain), 'the orphaned child does not hold its domain'
    finally:
        os.kill(pid, signal.SIGKILL)
    deadline = time.monotonic() + 10.0
    while _held(domain) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not _held(domain), 'the domain stays claimed after the child is gone'
