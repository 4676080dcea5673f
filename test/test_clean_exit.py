"""Clean exit: processes that build the solvers end without nanobind's leak report.

The cause (``uosc_ros.frozen_gc``): the nodes freeze the collector after start-up, and a
frozen reference cycle that holds proxsuite's QP outlives the interpreter, which nanobind
reports line by line at exit. Every case here is a real process with the real solvers;
stderr is read whole.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest
from rosproc import REPO, stop_node

pytestmark = [pytest.mark.ros, pytest.mark.slow]

BUILD_AND_FREEZE = """
import gc, sys
from uosc_ros.config import load_controller_config
from uosc_ros.core.controller import ControllerCore
from uosc_ros.frozen_gc import freeze_startup_objects


class Owner:
    '''Holds the solvers in a reference cycle, as a node does (callbacks = bound methods).'''

    def __init__(self):
        modes = ('qp', 'dynamics_qp')
        self.cores = [ControllerCore(load_controller_config(mode=m)) for m in modes]
        for core in self.cores:
            core.warm_up()  # every mode once: the solvers exist
        self.me = self


def main():
    owner = Owner()  # alive while the collector is frozen, as the node is in its main()
    if sys.argv[1] == 'helper':
        freeze_startup_objects()
    else:
        gc.collect()
        gc.freeze()
    print('built', len(owner.cores))


main()
"""


def child_env() -> dict[str, str]:
    env = dict(os.environ)
    env['PYTHONPATH'] = os.pathsep.join([str(REPO), env.get('PYTHONPATH', '')])
    env['PYTHONUNBUFFERED'] = '1'
    return env


def run_build(mode: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, '-c', BUILD_AND_FREEZE, mode],
        env=child_env(),
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )


def leak_lines(text: str) -> list[str]:
    return [line for line in text.splitlines() if 'leaked' in line]


def test_frozen_solvers_leak_and_the_release_hook_frees_them() -> None:
    """A process that builds both modes' solvers (proxsuite's QP among them), holds them in
    a cycle and freezes the collector prints nanobind's 'leaked' lines at exit (the
    symptom, reproduced: the check can see it); with freeze_startup_objects instead of a
    bare gc.freeze it exits 0 with none."""
    bare = run_build('bare')
    assert bare.returncode == 0, bare.stderr
    assert 'built' in bare.stdout
    assert any('proxqp' in line for line in leak_lines(bare.stderr)), bare.stderr
    fixed = run_build('helper')
    assert fixed.returncode == 0, fixed.stderr
    assert 'built' in fixed.stdout
    assert leak_lines(fixed.stderr) == [], fixed.stderr
    assert 'Traceback' not in fixed.stderr


def start(args: list[str], log: Path) -> subprocess.Popen[bytes]:
    handle = log.open('wb')
    return subprocess.Popen(
        [sys.executable, *args],
        stdout=handle,
        stderr=subprocess.STDOUT,
        env=child_env(),
        start_new_session=True,
    )


def wait_for(log: Path, text: str, proc: subprocess.Popen[bytes], timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if text in log.read_text(errors='replace'):
            return
        if proc.poll() is not None:
            break
        time.sleep(0.2)
    pytest.fail(f'{text!r} not seen in {log.name}:\n{log.read_text(errors="replace")}')


@pytest.mark.parametrize(
    ('node', 'mode'), [('emulator', ''), ('controller', 'qp'), ('controller', 'dynamics_qp')]
)
def test_node_ends_on_sigint_with_exit_0_and_no_leak_report(
    node: str, mode: str, tmp_path: Path
) -> None:
    """The emulator and controller nodes (both freeze through freeze_startup_objects; the
    controller in dynamics_qp with its fault-reaction worker process) stop on SIGINT to
    their process group, as Ctrl-C in a terminal sends it, with exit code 0, no traceback
    and no 'leaked' line; the controller's log says it is building before the kernels'
    warm-up and then how long that took."""
    log = tmp_path / f'{node}.log'
    if node == 'emulator':
        args = ['-m', 'uosc_ros.nodes.emulator_node', '--ros-args', '-p', 'clock_mode:=lockstep']
        ready = 'arm emulator up'
    else:
        args = ['-m', 'uosc_ros.nodes.controller_node', '--ros-args', '-p', f'mode:={mode}']
        ready = 'controller up'
    proc = start(args, log)
    try:
        wait_for(log, ready, proc, timeout=240.0)
        time.sleep(2.0)  # (dynamics_qp: the worker process is up and waiting)
    finally:
        code = stop_node(proc, timeout=20.0)
    text = log.read_text(errors='replace')
    assert code == 0, text
    assert leak_lines(text) == [], text
    assert 'Traceback' not in text, text
    if node == 'controller':  # the start says what it waits for, then how it went
        report = re.search(r'\d+ numba kernels (compiled|loaded from the cache) in [\d.]+ s', text)
        assert report is not None, text
        assert text.index('building the controller') < report.start()


def test_ctrl_c_while_the_loop_runs_interrupts_no_tick(tmp_path: Path) -> None:
    """The emulator (realtime, 1 kHz) and the controller (dynamics_qp, its worker) exchange
    states and commands, so a signal nearly always arrives inside a callback; SIGINT to
    both process groups, twice over (fresh processes), ends each with exit code 0 and no
    traceback, no failed-callback report and no 'leaked' line (before the stop handlers a
    KeyboardInterrupt in the tick was logged as 'Exception in ... callback')."""
    for attempt in range(2):
        emu_log, ctl_log = tmp_path / f'emu{attempt}.log', tmp_path / f'ctl{attempt}.log'
        emu = start(['-m', 'uosc_ros.nodes.emulator_node', '--ros-args',
                     '-p', 'clock_mode:=realtime'], emu_log)  # fmt: skip
        ctl = start(['-m', 'uosc_ros.nodes.controller_node', '--ros-args',
                     '-p', 'mode:=dynamics_qp'], ctl_log)  # fmt: skip
        try:
            wait_for(ctl_log, 'first joint state', ctl, timeout=240.0)
            time.sleep(3.0)  # the loop runs, the worker is up
        finally:
            codes = (stop_node(ctl, timeout=20.0), stop_node(emu, timeout=20.0))
        for log in (ctl_log, emu_log):
            text = log.read_text(errors='replace')
            assert 'Traceback' not in text and 'Exception in' not in text, text
            assert leak_lines(text) == [], text
        assert codes == (0, 0), (ctl_log.read_text(), emu_log.read_text())
