"""What a user runs: the installed ``emulator`` and ``controller`` executables (the console
scripts in this interpreter's bin, the ones ``ros2 run`` / the launch file start) with the
packaged parameter files, as launch/uosc.launch.py passes them (``--params-file
config/*.yaml`` and the ``clock_mode`` / ``mode`` overrides); then, on that running pair,
invalid input over DDS.

The emulator runs in lockstep (the launch file's ``clock_mode:=lockstep``: one physics step
per command, so a joint state's effort is exactly the command of the state before), the
controller with ``supervisor.stale_ticks:=1000`` (lockstep is not a 1 kHz pace) and
``node.realtime_priority:=0`` (a SCHED_FIFO free-running loop would take this shared
2-vCPU VM from the probe that judges it). Every wait is on a message, a count or a stamp;
the limits are hang guards.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped, PoseStamped, Vector3Stamped
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosproc import spin_until, start_executable, stop_node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import SetBool, Trigger

from uosc_ros.config import COMAN_JOINTS, load_controller_config
from uosc_ros.model import RobotModel
from uosc_ros.nodes.ros_util import fault_mask_qos
from uosc_ros.resources import urdf_path

pytestmark = [pytest.mark.ros, pytest.mark.slow, pytest.mark.timeout(600)]

ROOT = Path(__file__).resolve().parent.parent
BIN = Path(sys.executable).parent
WAIT = 60.0  # [s] hang guard of a wait on a message or a count (not a speed claim)
K = len(COMAN_JOINTS)
MODEL = RobotModel(urdf_path(), 'RBall', list(COMAN_JOINTS))
EFFORT = MODEL.limits.effort


def _ns(stamp: Any) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


class Probe(Node):
    """Hears both nodes (joint states, commands, the controller's terms, /diagnostics)."""

    def __init__(self) -> None:
        super().__init__('installed_probe')
        deep = QoSProfile(depth=5000, reliability=ReliabilityPolicy.BEST_EFFORT)
        self.commands: list[np.ndarray] = []
        self.states: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        self.predicted: dict[int, np.ndarray] = {}
        self.position: dict[int, np.ndarray] = {}
        self.reference: dict[int, np.ndarray] = {}
        self.ctl: list[dict[str, str]] = []
        self.emu: list[dict[str, str]] = []
        self.masks: list[list[float]] = []
        self.create_subscription(
            Float64MultiArray,
            '/effort_controller/commands',
            lambda m: self.commands.append(np.array(m.data)),
            deep,
        )
        self.create_subscription(JointState, '/joint_states', self._on_state, deep)
        self.create_subscription(
            Vector3Stamped,
            '/uosc_controller/disturbance/x_dd_predicted',
            lambda m: self.predicted.__setitem__(_ns(m.header.stamp), _vec(m.vector)),
            deep,
        )
        self.create_subscription(
            PointStamped,
            '/uosc_controller/ee_position',
            lambda m: self.position.__setitem__(_ns(m.header.stamp), _vec(m.point)),
            deep,
        )
        self.create_subscription(
            PointStamped,
            '/uosc_controller/ee_reference',
            lambda m: self.reference.__setitem__(_ns(m.header.stamp), _vec(m.point)),
            deep,
        )
        self.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag, 100)
        self.create_subscription(
            Float64MultiArray,
            '/fault_mask',
            lambda m: self.masks.append(list(m.data)),
            fault_mask_qos(),
        )
        self.target_pub = self.create_publisher(PointStamped, '/uosc_controller/target', 100)
        self.pose_pub = self.create_publisher(PoseStamped, '/uosc_controller/target_pose', 100)
        self.executor_ = SingleThreadedExecutor()
        self.executor_.add_node(self)

    def _on_state(self, m: JointState) -> None:
        if m.effort:
            self.states[_ns(m.header.stamp)] = (
                np.array(m.position),
                np.array(m.velocity),
                np.array(m.effort),
            )

    def _on_diag(self, m: DiagnosticArray) -> None:
        for s in m.status:
            values = {kv.key: kv.value for kv in s.values} | {'message': s.message}
            if s.name.startswith('uosc_controller'):
                self.ctl.append(values)
            elif s.name.startswith('arm_emulator'):
                self.emu.append(values)

    def until(self, predicate: Any, timeout: float = WAIT) -> bool:
        return spin_until(self.executor_, predicate, timeout)

    def call(self, srv: type, name: str, request: Any) -> Any:
        client = self.create_client(srv, name)
        try:
            assert client.wait_for_service(timeout_sec=WAIT), name
            future = client.call_async(request)
            assert self.until(future.done), f'{name} did not answer'
            return future.result()
        finally:
            self.destroy_client(client)

    def in_control(self, after: int) -> bool:
        """A controller report newer than the ``after``-th: in control, status ok."""
        return any(d['safe_mode_reason'] == '' and d['status'] == 'ok' for d in self.ctl[after:])


def _vec(v: Any) -> np.ndarray:
    return np.array([v.x, v.y, v.z])


def _check_commands(commands: list[np.ndarray]) -> None:
    """Every command: 7 finite torques inside the URDF's effort limits."""
    assert commands, 'no command'
    for tau in commands:
        assert tau.shape == (K,) and np.all(np.isfinite(tau)), tau
        assert np.all(np.abs(tau) <= EFFORT + 1e-9), tau


@pytest.fixture(scope='module')
def pair(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Probe, dict[str, Path]]]:
    """The installed emulator and controller, started as the launch file starts them."""
    tmp = tmp_path_factory.mktemp('installed')
    exe = {name: BIN / name for name in ('emulator', 'controller')}
    for name, path in exe.items():
        assert path.is_file(), f'{name} is not installed in {BIN} (scripts/setup_venv.sh)'
    logs = {'emulator': tmp / 'emulator.log', 'controller': tmp / 'controller.log'}
    rclpy.init()
    probe = Probe()
    procs = []
    try:
        procs.append(start_executable(
            exe['emulator'], '--ros-args', '--params-file', str(ROOT / 'config' / 'emulator.yaml'),
            '-p', 'clock_mode:=lockstep', log=logs['emulator'],
        ))  # fmt: skip
        procs.append(start_executable(
            exe['controller'], '--ros-args',
            '--params-file', str(ROOT / 'config' / 'controller.yaml'),
            '-p', 'mode:=osc', '-p', 'node.realtime_priority:=0',
            '-p', 'supervisor.stale_ticks:=1000', log=logs['controller'],
        ))  # fmt: skip
        yield probe, logs
    finally:
        for proc in procs:
            stop_node(proc)
        probe.executor_.shutdown()
        probe.destroy_node()
        rclpy.try_shutdown()


@pytest.fixture
def running(pair: tuple[Probe, dict[str, Path]]) -> tuple[Probe, dict[str, Path]]:
    """The pair as each test finds it: no joint failed, the gains of the YAML, in control
    (a report after these), the probe's records cleared."""
    probe, logs = pair
    assert probe.until(lambda: bool(probe.commands) and bool(probe.states)), {
        name: log.read_text(errors='replace')[-3000:] for name, log in logs.items()
    }
    assert probe.call(Trigger, '/arm_emulator/restore_all', Trigger.Request()).success
    yaml = load_controller_config().osc
    gains = {'osc.kp': yaml.kp, 'osc.kv': yaml.kv}
    assert _set(probe, gains) == (True, ''), gains
    mark = len(probe.ctl)
    assert probe.until(lambda: probe.in_control(mark)), (
        probe.ctl[-1:],
        logs['controller'].read_text(errors='replace')[-3000:],
    )
    for record in (probe.commands, probe.states, probe.predicted, probe.position):
        record.clear()
    probe.reference.clear()
    probe.ctl.clear()
    probe.emu.clear()
    return probe, logs


def _set(probe: Probe, values: dict[str, float]) -> tuple[bool, str]:
    params = [
        ParameterMsg(name=n, value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE,
                                                  double_value=float(v)))
        for n, v in values.items()
    ]  # fmt: skip
    res = probe.call(SetParameters, '/uosc_controller/set_parameters',
                     SetParameters.Request(parameters=params))  # fmt: skip
    reasons = '; '.join(r.reason for r in res.results if r.reason)
    return all(r.successful for r in res.results), reasons


def test_installed_nodes_come_up_with_the_packaged_files_and_control(
    running: tuple[Probe, dict[str, Path]],
) -> None:
    """The installed executables start from the packaged YAML files (no parameter refused,
    the 'up' line in each log, no traceback), the emulator's joint states reach the
    controller and its commands come back: 200 more commands, the joint states' effort is a
    command the controller sent (the loop is closed through DDS), the controller reports
    mode osc in control, the emulator its brakes released; every command finite and within
    the URDF's effort limits."""
    probe, logs = running
    assert probe.until(lambda: len(probe.commands) > 200 and len(probe.emu) >= 2)
    assert probe.until(lambda: any(d['brakes_engaged'] == 'False' for d in probe.emu))
    ctl = logs['controller'].read_text(errors='replace')
    emu = logs['emulator'].read_text(errors='replace')
    assert 'controller up: mode=osc' in ctl, ctl[-3000:]
    assert 'arm emulator up:' in emu, emu[-3000:]
    for text in (ctl, emu):
        assert 'Traceback' not in text and 'FATAL' not in text, text[-3000:]
    assert probe.ctl and probe.ctl[-1]['mode'] == 'osc', probe.ctl[-1:]
    sent = {c.tobytes() for c in probe.commands}
    applied = [e for _, _, e in probe.states.values() if e.tobytes() in sent]
    assert applied, 'no joint state carries a command the probe saw the controller send'
    _check_commands(probe.commands)


def test_invalid_targets_over_dds_are_refused_and_counted(
    running: tuple[Probe, dict[str, Path]],
) -> None:
    """~/target and ~/target_pose fuzzed with invalid messages over DDS (NaN, ±inf and a
    NaN/inf mix in the position; frames other than world: 'base_link', 'World', 'world ',
    'tool0'; seeded random draws of those): every one is refused, /diagnostics count exactly
    that many rejections and name the reason of the last one (the frame, or 'not finite');
    the reference stays at the last valid goal, and a valid goal sent after them is taken
    (a pose with a NaN orientation is valid: the orientation is ignored). The controller
    keeps commanding, every command finite and within the effort limits."""
    probe, _ = running
    assert probe.until(
        lambda: (
            probe.target_pub.get_subscription_count() > 0
            and probe.pose_pub.get_subscription_count() > 0
        )
    )
    assert probe.until(lambda: bool(probe.ctl) and bool(probe.position))
    before = int(probe.ctl[-1]['rejected_targets'])
    hand = probe.position[max(probe.position)]
    goal = hand + np.array([0.0, 0.01, -0.01])
    rng = np.random.default_rng(24)
    bad_values = [math.nan, math.inf, -math.inf]
    frames = ['base_link', 'World', 'world ', 'tool0']
    cases: list[tuple[str, np.ndarray]] = []
    for axis in range(3):
        for value in bad_values:
            point = goal.copy()
            point[axis] = value
            cases.append(('world', point))
    cases += [('', np.array([math.nan, math.inf, -math.inf]))]
    cases += [(frame, goal) for frame in frames]
    for _ in range(20):
        point = goal.copy()
        if rng.random() < 0.5:
            point[rng.integers(3)] = bad_values[rng.integers(3)]
            frame = str(rng.choice(['world', '']))
        else:
            frame = str(rng.choice(frames))
        cases.append((frame, point))

    def send(frame: str, point: np.ndarray, pose: bool, orientation: float = 1.0) -> None:
        if pose:
            msg = PoseStamped()
            msg.header.frame_id = frame
            p = msg.pose.position
            p.x, p.y, p.z = (float(c) for c in point)
            msg.pose.orientation.w = orientation
            probe.pose_pub.publish(msg)
        else:
            point_msg = PointStamped()
            point_msg.header.frame_id = frame
            point_msg.point.x, point_msg.point.y, point_msg.point.z = (float(c) for c in point)
            probe.target_pub.publish(point_msg)

    send('world', goal, pose=False)  # a valid goal first: the one the invalid ones must keep
    assert probe.until(lambda: bool(probe.reference)
                       and np.allclose(probe.reference[max(probe.reference)], goal))  # fmt: skip
    for i, (frame, point) in enumerate(cases):  # one by one: the node's queues are 10 deep
        send(frame, point, pose=bool(i % 2))
        assert probe.until(
            lambda i=i: bool(probe.ctl) and int(probe.ctl[-1]['rejected_targets']) > before + i
        ), (probe.ctl[-1:], i, frame, point)
    expected = before + len(cases)
    last = probe.ctl[-1]
    assert int(last['rejected_targets']) == expected, (last, expected)
    frame, point = cases[-1]
    what = '~/target_pose' if (len(cases) - 1) % 2 else '~/target'
    if frame not in ('', 'world'):
        assert f'{what} in frame {frame!r} rejected' in last['last_target_rejection'], last
    else:
        assert f'{what} rejected: the position is not finite' in last['last_target_rejection']
    n_ref = len(probe.reference)
    assert probe.until(lambda: len(probe.reference) > n_ref + 50)
    newest = sorted(probe.reference)[-50:]
    assert all(np.array_equal(probe.reference[s], goal) for s in newest), 'the goal was lost'
    second = goal + np.array([0.0, -0.005, 0.005])
    send('world', second, pose=True, orientation=math.nan)
    assert probe.until(lambda: np.allclose(probe.reference[max(probe.reference)], second))
    assert int(probe.ctl[-1]['rejected_targets']) == expected
    _check_commands(probe.commands)


def test_fail_services_fuzzed_over_dds(running: tuple[Probe, dict[str, Path]]) -> None:
    """The emulator's fail services called over DDS in a seeded random order (fail and
    restore of any of the 7 joints, repeated calls, restore_all), and services of joints it
    does not have (a left-arm joint, a misspelt name, an empty one) looked up: those do not
    exist, and each call gets its answer ('now'/'already' failed or actuated, as a model of
    the calls says); /fault_mask ends as the model's mask, every joint state stamped after a
    joint's failure (``failed_after_stamp.<joint>`` on /diagnostics) has exactly 0 effort on
    it, and the controller keeps commanding finite torques within the limits."""
    probe, _ = running
    for name in ('LShSag', 'RShsag', 'RShSag_', 'fail'):
        client = probe.create_client(SetBool, f'/arm_emulator/fail/{name}')
        assert not client.wait_for_service(timeout_sec=1.0), name
        probe.destroy_client(client)
    rng = np.random.default_rng(2024)
    model = np.zeros(K)
    for _ in range(40):
        if rng.random() < 0.1:
            res = probe.call(Trigger, '/arm_emulator/restore_all', Trigger.Request())
            assert res.success and (('restored' in res.message) == bool(model.any())), res
            model[:] = 0.0
            continue
        j = int(rng.integers(K))
        data = bool(rng.random() < 0.6)
        res = probe.call(
            SetBool, f'/arm_emulator/fail/{COMAN_JOINTS[j]}', SetBool.Request(data=data)
        )
        changed = model[j] != float(data)
        assert res.success, res
        assert res.message.split()[1] == ('now' if changed else 'already'), (res.message, model)
        model[j] = float(data)
    assert probe.until(lambda: bool(probe.masks) and probe.masks[-1] == model.tolist()), (
        probe.masks[-1:],
        model,
    )
    n = len(probe.commands)
    assert probe.until(lambda: len(probe.commands) > n + 200)
    failed = [COMAN_JOINTS[j] for j in range(K) if model[j] == 1.0]
    keys = [f'failed_after_stamp.{j}' for j in failed]
    mark = len(probe.emu)
    assert probe.until(lambda: any(all(k in d for k in keys) for d in probe.emu[mark:]))
    report = next(d for d in probe.emu[mark:] if all(k in d for k in keys))
    since = {j: round(float(report[k]) * 1e9) for j, k in zip(failed, keys, strict=True)}
    newest = max(since.values(), default=0) + 100_000_000
    assert probe.until(lambda: bool(probe.states) and max(probe.states) > newest)
    for joint, t in since.items():
        later = [e for s, (_, _, e) in probe.states.items() if s > t]
        assert later and all(e[COMAN_JOINTS.index(joint)] == 0.0 for e in later), joint
    _check_commands(probe.commands)
