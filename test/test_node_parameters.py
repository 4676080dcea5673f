"""Both nodes' parameters through the services ``ros2 param`` uses: described, ranged,
read-only except the controller's gains, weights, limits and mode, whose changes are
validated whole and applied at once; and both nodes' ``/diagnostics`` (absolute, with a
hardware_id) from inside a namespace.

The controller runs in-process (its core is inspected); the emulator as a real process in
the namespace ``/ns1`` (so is a second controller, for the namespace check).
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterDescriptor, ParameterType, ParameterValue
from rcl_interfaces.srv import (
    DescribeParameters,
    GetParameters,
    ListParameters,
    SetParameters,
    SetParametersAtomically,
)
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rosproc import spin_until, start_node, stop_node

from uosc_ros.config import COMAN_JOINTS, load_controller_config
from uosc_ros.config.changes import with_changes
from uosc_ros.config.spec import runtime_names
from uosc_ros.core.controller import ControllerCore
from uosc_ros.nodes.controller_node import ControllerNode
from uosc_ros.types import TaskTarget

pytestmark = [pytest.mark.timeout(240), pytest.mark.ros]
Q0 = np.array([0.56, -0.2, 0.0, -1.0, 0.0, 0.0, 0.0])
V0 = np.array([0.1, -0.2, 0.05, 0.3, -0.1, 0.2, 0.0])
ROBOT = 'coman_plus_right_arm'  # <robot name> of the packaged URDF
# status names on /diagnostics of the nodes in /ns1 (the node's name in its namespace)
NS_STATUS = {'ns1/arm_emulator: arm': 'emu.log', 'ns1/uosc_controller: control loop': 'ctl.log'}
DOUBLE, ARRAY = ParameterType.PARAMETER_DOUBLE, ParameterType.PARAMETER_DOUBLE_ARRAY


class Client:
    """The parameter services of one node, called from a test node."""

    def __init__(self, node: Node, executor: Any, target: str) -> None:
        self.node, self.executor, self.target = node, executor, target

    def call(self, srv: type, service: str, request: Any) -> Any:
        client = self.node.create_client(srv, f'{self.target}/{service}')
        assert client.wait_for_service(timeout_sec=30.0), service
        future = client.call_async(request)
        assert spin_until(self.executor, future.done, 30.0), service
        self.node.destroy_client(client)
        return future.result()

    def names(self) -> list[str]:
        return list(
            self.call(ListParameters, 'list_parameters', ListParameters.Request()).result.names
        )

    def describe(self, names: list[str]) -> dict[str, ParameterDescriptor]:
        res = self.call(DescribeParameters, 'describe_parameters',
                        DescribeParameters.Request(names=names))  # fmt: skip
        return {d.name: d for d in res.descriptors}

    def get(self, name: str) -> ParameterValue:
        res = self.call(GetParameters, 'get_parameters', GetParameters.Request(names=[name]))
        return res.values[0]

    def set(self, **values: ParameterValue) -> tuple[bool, str]:
        params = [ParameterMsg(name=n.replace('__', '.'), value=v) for n, v in values.items()]
        res = self.call(SetParameters, 'set_parameters', SetParameters.Request(parameters=params))
        return bool(res.results[0].successful), str(res.results[0].reason)

    def set_atomically(self, values: dict[str, ParameterValue]) -> tuple[bool, str]:
        params = [ParameterMsg(name=n, value=v) for n, v in values.items()]
        res = self.call(SetParametersAtomically, 'set_parameters_atomically',
                        SetParametersAtomically.Request(parameters=params))  # fmt: skip
        return bool(res.result.successful), str(res.result.reason)


def double(x: float) -> ParameterValue:
    return ParameterValue(type=DOUBLE, double_value=x)


def doubles(xs: list[float]) -> ParameterValue:
    return ParameterValue(type=ARRAY, double_array_value=xs)


@pytest.fixture(scope='module')
def controller() -> Iterator[tuple[ControllerNode, Client, Node, SingleThreadedExecutor]]:
    rclpy.init()
    node = ControllerNode()
    tester = Node('param_tester')
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    executor.add_node(tester)
    try:
        yield node, Client(tester, executor, '/uosc_controller'), tester, executor
    finally:
        executor.shutdown()
        tester.destroy_node()
        node.destroy_node()
        rclpy.try_shutdown()


def test_every_controller_parameter_is_described_and_only_the_runtime_ones_writable(
    controller: Any,
) -> None:
    """describe_parameters: every declared parameter of ours has a description with its
    unit where it has one; read_only is false exactly for mode, the gains, the task weights
    and the limits (the list written out in test_reconfigure); a bounded float has its
    floating_point_range, a bounded int its integer_range."""
    _, client, _, _ = controller
    names = [n for n in client.names() if n != 'use_sim_time' and not n.startswith('qos')]
    described = client.describe(names)
    assert len(described) == len(names) > 55
    writable = {n for n, d in described.items() if not d.read_only}
    assert writable == set(runtime_names(type(load_controller_config())))
    assert all(d.description for d in described.values())
    kp = described['osc.kp']
    assert '[1/s²]' in kp.description and 'changeable at run time' in kp.description
    assert kp.floating_point_range[0].from_value == 0.0
    assert math.isinf(kp.floating_point_range[0].to_value)
    ticks = described['supervisor.stale_ticks']
    assert ticks.read_only and ticks.integer_range[0].from_value == 1
    assert 'each entry in (0, ∞)' in described['task_qp.h_a'].additional_constraints
    assert 'one of: gravity, osc, qp, dynamics_qp' in described['mode'].additional_constraints
    assert described['node.marker_period'].floating_point_range[0].from_value > 0.033


def _tick(node: ControllerNode) -> None:
    node.supervisor.on_joint_state(list(COMAN_JOINTS), Q0, V0, 0.001)


def test_a_gain_change_reaches_the_core(controller: Any) -> None:
    """set_parameters osc.kp and task_qp.h_a: accepted, get_parameters reads them back, and
    the core's next tick equals that of a core built here with the new values. The node is
    the module's: both values are set back afterwards (and read back as they were)."""
    node, client, _, _ = controller
    assert node.stack.core.config == load_controller_config(), 'the node was left changed'
    kp, h_a = client.get('osc.kp'), client.get('task_qp.h_a')
    try:
        ok, reason = client.set(osc__kp=double(123.0))
        assert ok, reason
        ok, reason = client.set(task_qp__h_a=doubles([2.0, 50.0, 70.0]))
        assert ok, reason
        assert client.get('osc.kp').double_value == 123.0
        assert list(client.get('task_qp.h_a').double_array_value) == [2.0, 50.0, 70.0]
        _tick(node)
        out = node.supervisor.last_output
        assert out is not None
        reference = ControllerCore(with_changes(load_controller_config(), {
            'osc.kp': 123.0, 'task_qp.h_a': [2.0, 50.0, 70.0]}))  # fmt: skip
        reference.posture = node.stack.core.posture.copy()
        tau = reference.step(Q0, V0, TaskTarget(out.x_des), 0.001).tau
        np.testing.assert_allclose(out.tau, tau, rtol=0.0, atol=1e-12)
    finally:
        assert client.set(osc__kp=kp, task_qp__h_a=h_a)[0]
    assert node.stack.core.config == load_controller_config()


def test_an_invalid_or_read_only_change_is_refused_whole(controller: Any) -> None:
    """An atomic change with one bad value (h_u with a zero) is refused with the reason and
    the good one (osc.kv) is not applied either; a read-only parameter, a value out of its
    range and a wrong type are refused by rclpy before the node sees them."""
    node, client, _, _ = controller
    kv = node.stack.core.config.osc.kv
    ok, reason = client.set_atomically({'osc.kv': double(kv + 5.0),
                                        'task_qp.h_u': doubles([1.0, 0.0, 1.0])})  # fmt: skip
    assert not ok and 'h_u must be positive' in reason
    assert node.stack.core.config.osc.kv == kv
    assert client.get('osc.kv').double_value == kv
    ok, reason = client.set(dynamics_qp__slack_weight=double(5.0))
    assert not ok and 'read-only' in reason
    assert node.stack.core.config.dynamics_qp.slack_weight != 5.0
    ok, reason = client.set(osc__kp=double(-1.0))
    assert not ok and 'out of range' in reason
    ok, reason = client.set(osc__kp=ParameterValue(type=ParameterType.PARAMETER_STRING,
                                                   string_value='fast'))  # fmt: skip
    assert not ok and 'Wrong parameter type' in reason
    ok, reason = client.set(torque_upper=doubles([5.0] * 6))
    assert not ok and '7 entries' in reason


def test_mode_and_limits_change_at_run_time(controller: Any) -> None:
    """mode and the torque limits are applied: the core's mode is qp, and with the limits
    set to ±3 N·m (the tick of this state in qp without them asks for less than −3 N·m on
    some joints, so they bind) no torque is outside them while some joint's torque is at
    +3 N·m and another's at −3 N·m (to 1e-6 N·m: the QP's active bounds). The
    node is the module's: mode and limits are set back afterwards (unset, as in the YAML;
    the core's configuration is the YAML's again)."""
    node, client, _, _ = controller
    assert node.stack.core.config == load_controller_config(), 'the node was left changed'
    mode = client.get('mode')
    try:
        ok, reason = client.set(mode=ParameterValue(type=ParameterType.PARAMETER_STRING,
                                                    string_value='qp'))  # fmt: skip
        assert ok, reason
        assert node.stack.core.mode == 'qp' and node.stack.core.config.mode == 'qp'
        _tick(node)
        free = node.supervisor.last_output
        assert free is not None and min(free.tau) < -3.0, free.tau
        ok, reason = client.set(torque_upper=doubles([3.0] * 7))
        assert ok, reason
        ok, reason = client.set(torque_lower=doubles([-3.0] * 7))
        assert ok, reason
        _tick(node)
        out = node.supervisor.last_output
        assert out is not None and np.all(np.isfinite(out.tau))
        assert np.all(np.abs(out.tau) <= 3.0 + 1e-9), out.tau
        assert np.any(np.abs(out.tau - 3.0) <= 1e-6), out.tau  # the upper limit is reached
        assert np.any(np.abs(out.tau + 3.0) <= 1e-6), out.tau  # and the lower one
    finally:
        assert client.set(mode=mode)[0]
        assert client.set(torque_upper=doubles([]))[0]  # unset in the YAML: the URDF's
        assert client.set(torque_lower=doubles([]))[0]
    assert node.stack.core.config == load_controller_config()


def _diagnostics(tester: Node, executor: Any, timeout: float) -> dict[str, Any]:
    seen: dict[str, Any] = {}

    def on(msg: DiagnosticArray) -> None:
        for s in msg.status:
            seen[s.name] = s

    sub = tester.create_subscription(DiagnosticArray, '/diagnostics', on, 10)
    spin_until(executor, lambda: set(NS_STATUS) <= set(seen), timeout)
    tester.destroy_subscription(sub)
    return seen


def test_in_a_namespace_both_nodes_report_on_slash_diagnostics(
    controller: Any, tmp_path: Path
) -> None:
    """An emulator and a controller started in namespace /ns1 both publish on /diagnostics
    (not /ns1/diagnostics), their status named after the node in its namespace, with the
    URDF's robot name as hardware_id (the in-process controller here is in the root
    namespace, so its status is another one); the emulator's
    parameters are all described and read-only, and a set is refused, the value kept."""
    _, _, tester, executor = controller
    ns = ['-r', '__ns:=/ns1']
    emu = start_node('uosc_ros.nodes.emulator_node', *ns, '-p', 'clock_mode:=lockstep',
                     log=tmp_path / 'emu.log')  # fmt: skip
    ctl = start_node('uosc_ros.nodes.controller_node', *ns, log=tmp_path / 'ctl.log')
    try:
        seen = _diagnostics(tester, executor, 180.0)
        for status, log in NS_STATUS.items():
            assert status in seen, (tmp_path / log).read_text()
            assert seen[status].hardware_id == ROBOT
        client = Client(tester, executor, '/ns1/arm_emulator')
        names = [n for n in client.names() if n != 'use_sim_time']
        described = client.describe(names)
        assert len(described) == len(names) >= 19
        assert all(d.read_only and d.description for d in described.values())
        assert '[s]' in described['dt'].description
        assert described['dt'].floating_point_range[0].from_value == 0.0
        ok, reason = client.set(dt=double(0.002))
        assert not ok and 'read-only' in reason
        assert client.get('dt').double_value == 0.001
    finally:
        stop_node(emu)
        stop_node(ctl)
