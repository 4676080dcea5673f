"""Tests of the emulator node: a REAL ``arm_emulator`` process, talked to by rclpy test nodes.

conftest.py gives this pytest process its own ROS_DOMAIN_ID (localhost discovery only); the
emulator subprocess inherits that environment. Processes are killed in fixture teardown.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import WrenchStamped
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import SetBool, Trigger

from uosc_ros.config import COMAN_JOINTS
from uosc_ros.emulator.config import load_emulator_config
from uosc_ros.nodes.processes import claim_domain_id
from uosc_ros.nodes.ros_util import (
    array_to_float64_multiarray,
    command_qos,
    fault_mask_qos,
    sensor_qos,
)

pytestmark = [pytest.mark.ros]

REPO = Path(__file__).resolve().parent.parent
STEP_NS = 1_000_000  # 1 ms physics step


def _start_emulator(clock_mode: str, log: Path, domain_id: int | None = None) -> subprocess.Popen:
    env = os.environ.copy()
    if domain_id is not None:
        env['ROS_DOMAIN_ID'] = str(domain_id)
    env['PYTHONPATH'] = os.pathsep.join([str(REPO), env.get('PYTHONPATH', '')])
    cmd = [sys.executable, '-m', 'uosc_ros.nodes.emulator_node', '--ros-args',
           '-p', f'clock_mode:={clock_mode}']  # fmt: skip
    return subprocess.Popen(cmd, env=env, stdout=log.open('w'), stderr=subprocess.STDOUT)


def _stop(process: subprocess.Popen) -> int | None:
    """SIGINT, then kill after 5 s; return the exit code of a clean stop (None if killed)."""
    if process.poll() is None:
        process.send_signal(signal.SIGINT)
        try:
            return process.wait(timeout=5.0)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait(timeout=5.0)
            return None
    return process.returncode


class Probe:
    """An in-process rclpy node that records what the emulator publishes."""

    def __init__(self, name: str, context: Context | None = None) -> None:
        self.node = Node(name, context=context)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.states: list[JointState] = []
        self.clocks: list[Clock] = []
        self.diagnostics: list[DiagnosticArray] = []
        self.node.create_subscription(JointState, 'joint_states', self.states.append, sensor_qos())
        self.node.create_subscription(Clock, '/clock', self.clocks.append, 10)
        self.node.create_subscription(DiagnosticArray, 'diagnostics', self.diagnostics.append, 10)
        self.commands = self.node.create_publisher(
            Float64MultiArray, 'effort_controller/commands', command_qos()
        )

    def spin_until(self, predicate: Callable[[], bool], timeout: float) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if predicate():
                return True
            self.executor.spin_once(timeout_sec=0.01)
        return predicate()

    def call(self, srv_type: type, name: str, request: object, timeout: float = 5.0) -> object:
        client = self.node.create_client(srv_type, name)
        assert client.wait_for_service(timeout_sec=timeout), name
        future = client.call_async(request)
        self.executor.spin_until_future_complete(future, timeout_sec=timeout)
        self.node.destroy_client(client)
        assert future.done(), name
        return future.result()

    def last_diagnostic(self) -> dict[str, str]:
        return {kv.key: kv.value for kv in self.diagnostics[-1].status[0].values}

    def close(self) -> None:
        self.executor.remove_node(self.node)
        self.node.destroy_node()


def _stamp_ns(msg: JointState) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


@pytest.fixture(scope='module')
def ros() -> Iterator[None]:
    rclpy.init()
    yield
    rclpy.try_shutdown()


@pytest.fixture(scope='module')
def lockstep_process(ros: None, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Probe]:
    """One lockstep emulator process for the module and the probe that talks to it; each
    test gets it through :func:`lockstep`, which puts it back first."""
    log = tmp_path_factory.mktemp('emu') / 'lockstep.log'
    process = _start_emulator('lockstep', log)
    probe = Probe('lockstep_probe')
    try:
        assert probe.spin_until(lambda: bool(probe.states), 15.0), log.read_text()
        yield probe
    finally:
        probe.close()
        _stop(process)


@pytest.fixture
def lockstep(lockstep_process: Probe) -> Probe:
    """The module's emulator as a test finds it: no joint failed (restore_all, the mask
    seen on /fault_mask), no external force (a zero wrench, seen on /diagnostics), and the
    probe's records cleared. Counters (steps, rejections) carry on: tests read differences."""
    probe = lockstep_process
    probe.call(Trigger, '/arm_emulator/restore_all', Trigger.Request())
    pub = probe.node.create_publisher(WrenchStamped, '/arm_emulator/external_force', 10)
    masks: list[Float64MultiArray] = []
    sub = probe.node.create_subscription(
        Float64MultiArray, 'fault_mask', masks.append, fault_mask_qos()
    )
    try:
        assert probe.spin_until(lambda: pub.get_subscription_count() > 0, 5.0)
        pub.publish(WrenchStamped())
        probe.diagnostics.clear()

        def clean() -> bool:
            if not (masks and probe.diagnostics):
                return False
            values = probe.last_diagnostic()
            return (
                list(masks[-1].data) == [0.0] * 7
                and values['external_force'] == str([0.0] * 3)
                and values['failed_joints'] == ''
            )

        assert probe.spin_until(clean, 5.0), probe.diagnostics[-1:]
    finally:
        probe.node.destroy_publisher(pub)
        probe.node.destroy_subscription(sub)
    last = probe.states[-1]
    probe.states.clear()
    probe.states.append(last)  # the newest state: tests step from its stamp
    probe.clocks.clear()
    probe.diagnostics.clear()
    return probe


def _step_once(probe: Probe, command: np.ndarray) -> JointState:
    """Send one command and return the first joint state stamped later than before it."""
    probe.spin_until(lambda: False, 0.02)
    before = max(_stamp_ns(m) for m in probe.states)
    probe.commands.publish(array_to_float64_multiarray(command))
    assert probe.spin_until(lambda: _stamp_ns(probe.states[-1]) > before, 5.0)
    return probe.states[-1]


def test_joint_states_arrive(lockstep: Probe) -> None:
    """The emulator publishes JointState with the 7 joint names, finite q, v and effort."""
    msg = lockstep.states[-1]
    assert tuple(msg.name) == COMAN_JOINTS
    for field in (msg.position, msg.velocity, msg.effort):
        assert len(field) == 7 and np.all(np.isfinite(field))


def test_lockstep_one_step_per_command(lockstep: Probe) -> None:
    """In lockstep each valid command advances exactly one 1 ms step: the stamp and /clock
    increase by exactly 1 ms per command and the effort echoes the command."""
    command = np.array([1.0, -2.0, 0.5, 0.25, 0.1, -0.1, 0.05])
    stamps = [max(_stamp_ns(m) for m in lockstep.states)]
    for _ in range(5):
        msg = _step_once(lockstep, command)
        stamps.append(_stamp_ns(msg))
        np.testing.assert_array_equal(msg.effort, command)
    assert np.all(np.diff(stamps) == STEP_NS), np.diff(stamps)
    assert lockstep.spin_until(
        lambda: (
            bool(lockstep.clocks)
            and lockstep.clocks[-1].clock.sec * 10**9 + lockstep.clocks[-1].clock.nanosec
            == stamps[-1]
        ),
        2.0,
    )


def test_invalid_command_rejected(lockstep: Probe) -> None:
    """A wrong-length or NaN command does not step the arm and is counted in diagnostics
    (the count grows by exactly 2)."""
    lockstep.spin_until(lambda: False, 0.05)
    assert lockstep.spin_until(lambda: bool(lockstep.diagnostics), 3.0)
    rejected = int(lockstep.last_diagnostic()['rejected_commands'])
    before = max(_stamp_ns(m) for m in lockstep.states)
    for bad in ([1.0, 2.0, 3.0], [float('nan')] * 7):  # spaced: the command queue is depth 1
        lockstep.commands.publish(array_to_float64_multiarray(bad))
        lockstep.spin_until(lambda: False, 0.2)
    assert max(_stamp_ns(m) for m in lockstep.states) == before
    lockstep.diagnostics.clear()
    assert lockstep.spin_until(lambda: bool(lockstep.diagnostics), 3.0)
    assert int(lockstep.last_diagnostic()['rejected_commands']) == rejected + 2


def test_unparsable_command_buffer_rejected(lockstep: Probe) -> None:
    """Serialized commands that do not parse (cut short, an unknown encapsulation) do not step
    the arm and are counted as rejected, like a wrong-length command; a well-formed
    serialized command of the codec steps it once."""
    from uosc_ros.nodes.cdr import Float64ArrayEncoder

    lockstep.spin_until(lambda: False, 0.05)
    lockstep.diagnostics.clear()
    assert lockstep.spin_until(lambda: bool(lockstep.diagnostics), 3.0)
    rejected = int(lockstep.last_diagnostic()['rejected_commands'])
    before = max(_stamp_ns(m) for m in lockstep.states)
    good = Float64ArrayEncoder(7).encode(np.full(7, 0.5))
    for bad in (good[:30], b'\x00\x06' + good[2:]):  # spaced: the command queue is depth 1
        lockstep.commands.publish(bad)
        lockstep.spin_until(lambda: False, 0.2)
    assert max(_stamp_ns(m) for m in lockstep.states) == before
    lockstep.diagnostics.clear()
    assert lockstep.spin_until(lambda: bool(lockstep.diagnostics), 3.0)
    assert int(lockstep.last_diagnostic()['rejected_commands']) == rejected + 2
    lockstep.commands.publish(good)
    assert lockstep.spin_until(lambda: _stamp_ns(lockstep.states[-1]) > before, 5.0)
    np.testing.assert_array_equal(lockstep.states[-1].effort, np.full(7, 0.5))


def test_a_wrench_in_another_frame_is_rejected(lockstep: Probe) -> None:
    """~/external_force in frame 'tool0' is not applied (the emulator reports no external
    force), is counted and its reason names the frame; the same force in 'world' is
    applied (reported), and a zero wrench removes it."""
    pub = lockstep.node.create_publisher(WrenchStamped, '/arm_emulator/external_force', 10)
    assert lockstep.spin_until(lambda: pub.get_subscription_count() > 0, 5.0)

    def send(frame: str, fx: float) -> dict[str, str]:
        msg = WrenchStamped()
        msg.header.frame_id = frame
        msg.wrench.force.x = fx
        pub.publish(msg)
        lockstep.spin_until(lambda: False, 0.2)
        lockstep.diagnostics.clear()
        assert lockstep.spin_until(lambda: bool(lockstep.diagnostics), 3.0)
        return lockstep.last_diagnostic()

    before = int(send('', 0.0)['rejected_wrenches'])
    rejected = send('tool0', 20.0)
    assert rejected['external_force'] == '[0.0, 0.0, 0.0]'
    assert int(rejected['rejected_wrenches']) == before + 1
    assert "'tool0'" in rejected['last_wrench_rejection']
    assert send('world', 20.0)['external_force'] == '[20.0, 0.0, 0.0]'
    cleared = send('', 0.0)
    assert cleared['external_force'] == '[0.0, 0.0, 0.0]'
    assert int(cleared['rejected_wrenches']) == before + 1
    lockstep.node.destroy_publisher(pub)


def test_diagnostics_name_the_last_state_before_a_failure(lockstep: Probe) -> None:
    """Lockstep: ``failed_after_stamp.<joint>`` on /diagnostics is the stamp of the last
    joint state whose effort on that joint is still the command (the failure applies from
    the next step), read against the joint states themselves; restore_all removes it.
    (A subscriber that drops states cannot find that stamp from its own records.)"""
    command = np.full(7, 5.0)
    for _ in range(3):
        before = _step_once(lockstep, command)
    assert before.effort[3] == 5.0
    lockstep.call(SetBool, '/arm_emulator/fail/RElbj', SetBool.Request(data=True))
    after = _step_once(lockstep, command)
    assert after.effort[3] == 0.0
    lockstep.diagnostics.clear()
    assert lockstep.spin_until(lambda: bool(lockstep.diagnostics), 3.0)
    values = lockstep.last_diagnostic()
    assert round(float(values['failed_after_stamp.RElbj']) * 1e9) == _stamp_ns(before)
    assert _stamp_ns(after) > _stamp_ns(before)
    assert not any(k.startswith('failed_after_stamp.') and k != 'failed_after_stamp.RElbj'
                   for k in values)  # fmt: skip
    lockstep.call(Trigger, '/arm_emulator/restore_all', Trigger.Request())
    lockstep.diagnostics.clear()
    assert lockstep.spin_until(lambda: bool(lockstep.diagnostics), 3.0)
    assert not any(k.startswith('failed_after_stamp.') for k in lockstep.last_diagnostic())


def test_fail_service_mask_and_zero_effort(lockstep: Probe) -> None:
    """fail/RElbj sets the mask (seen by a late transient-local subscriber) and that joint's
    effort is exactly 0 under a nonzero command; calls are idempotent; restore_all restores."""
    response = lockstep.call(SetBool, '/arm_emulator/fail/RElbj', SetBool.Request(data=True))
    assert response.success and 'now' in response.message
    again = lockstep.call(SetBool, '/arm_emulator/fail/RElbj', SetBool.Request(data=True))
    assert again.success and 'already' in again.message
    masks: list[Float64MultiArray] = []
    late = lockstep.node.create_subscription(
        Float64MultiArray, 'fault_mask', masks.append, fault_mask_qos()
    )
    expected = [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]
    assert lockstep.spin_until(lambda: bool(masks) and list(masks[-1].data) == expected, 5.0)
    command = np.full(7, 5.0)
    msg = _step_once(lockstep, command)
    assert msg.effort[3] == 0.0
    np.testing.assert_array_equal(np.delete(msg.effort, 3), 5.0)
    restored = lockstep.call(Trigger, '/arm_emulator/restore_all', Trigger.Request())
    assert restored.success and 'RElbj' in restored.message
    assert lockstep.spin_until(lambda: list(masks[-1].data) == [0.0] * 7, 5.0)
    assert _step_once(lockstep, command).effort[3] == 5.0
    lockstep.node.destroy_subscription(late)


def test_unknown_joint_service_does_not_exist(lockstep: Probe) -> None:
    """Fail services exist for the 7 arm joints only (a left-arm joint has none)."""
    names = {n for n, _ in lockstep.node.get_service_names_and_types()}
    assert {f'/arm_emulator/fail/{j}' for j in COMAN_JOINTS} <= names
    assert '/arm_emulator/restore_all' in names
    client = lockstep.node.create_client(SetBool, '/arm_emulator/fail/LShSag')
    assert not client.wait_for_service(timeout_sec=0.5)
    lockstep.node.destroy_client(client)


def test_realtime_steps_account_for_time_watchdog_and_clean_shutdown(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Realtime mode, judged by counts, not by speed: between two /diagnostics reports the
    physics took steps (the arm runs) and published one joint state per step, never more
    (the probe may miss some: best effort); the stamps it got strictly increase; every
    report's simulated time is its step count times dt; and every 1 ms deadline between
    two reports was either stepped or counted as skipped: (Δsteps + Δskipped)·dt equals the
    span of the reports' own stamps within 10 % + 50 ms (the reports' publication jitter;
    an identity of the deadline scheduler, true at any load). The watchdog brakes the arm
    when no controller sends, and SIGINT exits cleanly (code 0). Rates are printed as
    figures only.

    Runs on a second ROS domain of this process's own, so the module's lockstep emulator
    cannot be heard.
    """
    dt = load_emulator_config().dt
    domain_id = claim_domain_id()
    context = Context()
    rclpy.init(context=context, domain_id=domain_id)
    process = _start_emulator('realtime', tmp_path / 'realtime.log', domain_id)
    probe = Probe('realtime_probe', context)
    try:
        assert probe.spin_until(lambda: len(probe.diagnostics) >= 2, 30.0)
        probe.states.clear()
        probe.diagnostics.clear()
        assert probe.spin_until(lambda: len(probe.diagnostics) >= 1, 5.0)
        first = probe.diagnostics[0]
        received_from = len(probe.states)
        assert probe.spin_until(lambda: len(probe.diagnostics) >= 5, 15.0)
        last = probe.diagnostics[-1]
        states = probe.states[received_from:]

        def values(m: DiagnosticArray) -> dict[str, str]:
            return {kv.key: kv.value for kv in m.status[0].values}

        def stamp(m: DiagnosticArray) -> int:
            return m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec

        v0, v1 = values(first), values(last)
        steps = int(v1['steps']) - int(v0['steps'])
        skipped = int(v1['skipped_steps']) - int(v0['skipped_steps'])
        span = (stamp(last) - stamp(first)) * 1e-9
        stamps = [_stamp_ns(m) for m in states]
        in_window = [t for t in stamps if stamp(first) < t <= stamp(last)]
        with capsys.disabled():
            print(f'\nrealtime: {steps} steps and {skipped} skipped over {span:.2f} s of '
                  f'report stamps ({steps / span:.0f} Hz stepped), physics '
                  f'{v1["physics_rate_hz"]} Hz (diagnostics), received {len(in_window)} '
                  f'states, overruns {int(v1["overruns"]) - int(v0["overruns"])}')  # fmt: skip
        assert v1['clock_mode'] == 'realtime'
        assert steps > 0 and len(in_window) > 0
        assert len(in_window) <= steps, (len(in_window), steps)
        assert all(b > a for a, b in zip(stamps[:-1], stamps[1:], strict=True))
        for m in probe.diagnostics:
            v = values(m)
            assert abs(float(v['sim_time']) - int(v['steps']) * dt) <= 0.0005 + 1e-9, v
        assert abs((steps + skipped) * dt - span) <= 0.1 * span + 0.05, (steps, skipped, span)
        assert v1['brakes_engaged'] == 'True'
    finally:
        probe.close()
        code = _stop(process)
        rclpy.try_shutdown(context=context)
    assert code == 0, (tmp_path / 'realtime.log').read_text()
