"""The nodes as processes at start: bad settings end them with code 1 and a clear message,
and the single-threaded executor runs the loop like the default one."""

from __future__ import annotations

import subprocess
from collections.abc import Iterator
from pathlib import Path

import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosproc import spin_until, start_node, stop_node
from sensor_msgs.msg import JointState

from uosc_ros.nodes.emulator_params import CLOCK_MODES
from uosc_ros.nodes.ros_util import EXECUTORS

pytestmark = [pytest.mark.ros, pytest.mark.timeout(180)]

CONTROLLER = 'uosc_ros.nodes.controller_node'
EMULATOR = 'uosc_ros.nodes.emulator_node'


@pytest.mark.parametrize(
    ('module', 'setting', 'message'),
    [
        (EMULATOR, 'clock_mode:=sometimes', f'clock_mode must be one of {CLOCK_MODES}'),
        (EMULATOR, 'node.executor:=threads', f'node.executor must be one of {EXECUTORS}'),
        (CONTROLLER, 'node.executor:=threads', f'node.executor must be one of {EXECUTORS}'),
    ],
)
def test_a_bad_setting_exits_with_code_1_and_says_why(
    tmp_path: Path, module: str, setting: str, message: str
) -> None:
    """A node started with a setting outside its choices does not come up: the process
    ends by itself with exit code 1 (not a traceback's, not a hang), its log has one fatal
    'invalid configuration' line naming the setting and its allowed values, and it never
    announced itself up."""
    log = tmp_path / 'node.log'
    proc = start_node(module, '-p', setting, log=log)
    try:
        code = proc.wait(timeout=150.0)  # a hang guard, not a speed claim
    except subprocess.TimeoutExpired as exc:
        stop_node(proc)
        raise AssertionError(f'{module} did not exit: {log.read_text(errors="replace")}') from exc
    text = log.read_text(errors='replace')
    assert code == 1, (code, text)
    fatal = [line for line in text.splitlines() if 'invalid configuration' in line]
    assert len(fatal) == 1 and message in fatal[0] and 'FATAL' in fatal[0], text
    assert setting.split(':=')[1] in fatal[0], fatal
    assert 'Traceback' not in text and ' up:' not in text, text


class Listener(Node):
    def __init__(self) -> None:
        super().__init__('startup_listener')
        deep = QoSProfile(depth=1000, reliability=ReliabilityPolicy.BEST_EFFORT)
        self.stamps: list[int] = []
        self.diags: dict[str, dict[str, str]] = {}
        self.create_subscription(
            JointState,
            '/joint_states',
            lambda m: self.stamps.append(m.header.stamp.sec * 10**9 + m.header.stamp.nanosec),
            deep,
        )
        self.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag, 100)

    def _on_diag(self, m: DiagnosticArray) -> None:
        for s in m.status:
            self.diags[s.name.split(':')[0]] = {kv.key: kv.value for kv in s.values}


@pytest.fixture
def listener() -> Iterator[tuple[Listener, SingleThreadedExecutor]]:
    rclpy.init()
    node = Listener()
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        yield node, executor
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()


def test_single_threaded_executor_runs_the_loop(
    listener: tuple[Listener, SingleThreadedExecutor], tmp_path: Path
) -> None:
    """Both nodes with ``node.executor:=single`` (rclpy's SingleThreadedExecutor instead of
    the EventsExecutor), in lockstep: the emulator steps only on the controller's commands,
    so joint-state stamps advancing by more than 200 physics steps show the controller
    answering states and the emulator taking commands under that executor; both report it
    on /diagnostics, and the controller's tick count grows with the steps."""
    node, executor = listener
    procs = [
        start_node(EMULATOR, '-p', 'clock_mode:=lockstep', '-p', 'node.executor:=single',
                   '-p', 'node.diagnostics_period:=0.1', log=tmp_path / 'emulator.log'),
        start_node(CONTROLLER, '-p', 'node.executor:=single', '-p', 'supervisor.stale_ticks:=1000',
                   '-p', 'node.diagnostics_period:=0.1', '-p', 'node.realtime_priority:=0',
                   log=tmp_path / 'ctl.log'),
    ]  # fmt: skip
    try:

        def advanced() -> bool:
            return len(node.stamps) > 2 and node.stamps[-1] - min(node.stamps) > 200_000_000

        assert spin_until(executor, advanced, 120.0), [
            (tmp_path / n).read_text(errors='replace')[-2000:] for n in ('emulator.log', 'ctl.log')
        ]
        node.diags.clear()
        assert spin_until(executor, lambda: len(node.diags) == 2, 10.0), node.diags
        ctl, emu = node.diags['uosc_controller'], node.diags['arm_emulator']
        assert ctl['executor'] == 'single' and ctl['safe_mode_reason'] == '', ctl
        assert int(ctl['ticks']) > 100 and int(emu['steps']) > 200, (ctl, emu)
    finally:
        for proc in procs:
            stop_node(proc)
