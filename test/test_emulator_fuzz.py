"""Hypothesis fuzz of the nodes' message handlers, called in-process with real messages.

The emulator node (lockstep, so that every valid command is one physics step) and the
controller node are instantiated in this process on a ROS domain of their own; their
callbacks are called directly with real message objects holding NaN, Inf, huge values,
empty and mismatched arrays, unknown frames and joints. Their publishers are replaced by
recorders, so every message they would send is checked: finite, torques within the URDF
effort limits (the independent reference: the limits pybullet reads from the URDF), exactly
0 on failed joints, and no exception escapes a callback.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
import rclpy
from geometry_msgs.msg import PointStamped, WrenchStamped
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import SetBool, Trigger

from uosc_ros.config import COMAN_JOINTS
from uosc_ros.nodes.processes import claim_domain_id

JOINTS = list(COMAN_JOINTS)
K = len(JOINTS)
Q0 = np.array([0.56, -0.2, 0.0, -1.0, 0.0, 0.0, 0.0])
TOL = 1e-6  # [N·m] pybullet's reported brake torque may exceed its force bound by round-off
pytestmark = [pytest.mark.timeout(300), pytest.mark.ros]


class Recorder:
    """Stands in for a publisher: keeps what would have been published, deserialized when
    the node published serialized bytes (its 1 kHz topics go through uosc_ros.nodes.cdr)."""

    def __init__(self, kind: Any = None) -> None:
        self.kind = kind
        self.messages: list[Any] = []

    def publish(self, msg: Any) -> None:
        if isinstance(msg, bytes | bytearray | memoryview):
            msg = deserialize_message(bytes(msg), self.kind)
        self.messages.append(msg)

    def take(self) -> list[Any]:
        out, self.messages = self.messages, []
        return out


@pytest.fixture
def ros_domain() -> Iterator[None]:
    """rclpy on a private domain (this test's nodes alone on it), shut down after."""
    rclpy.init(args=['--ros-args', '-p', 'clock_mode:=lockstep'], domain_id=claim_domain_id())
    try:
        yield
    finally:
        rclpy.try_shutdown()


@pytest.fixture
def emulator_node(ros_domain: None) -> Iterator[Any]:
    """A fresh EmulatorNode (lockstep), not spun, its publishers replaced by recorders."""
    from uosc_ros.nodes.emulator_node import EmulatorNode

    node = EmulatorNode()
    node._js_pub = Recorder(JointState)
    node._mask_pub = Recorder(Float64MultiArray)
    try:
        yield node
    finally:
        node.shutdown()
        node.destroy_node()


@pytest.fixture
def controller_node(ros_domain: None) -> Iterator[Any]:
    """A fresh ControllerNode, not spun, its command publisher replaced by a recorder."""
    from uosc_ros.nodes.controller_node import ControllerNode

    node = ControllerNode()
    node._cmd_pub = Recorder(Float64MultiArray)
    try:
        yield node
    finally:
        node.destroy_node()


def repeatable(*branches: st.SearchStrategy[Any]) -> st.SearchStrategy[Any]:
    """One of ``branches``, with an unused draw that makes every example distinct.

    Hypothesis never runs the same example twice, so an operation with few values (restore,
    idle, reset, the 14 fail requests) would otherwise come up only once per value in 3000
    examples, while in this stateful fuzz each is worth repeating in every state the
    examples before it left.
    """
    return st.tuples(st.integers(0, 2**31), st.one_of(*branches)).map(lambda drawn: drawn[1])


FLOATS = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([np.nan, np.inf, -np.inf, 1e308, -1e308, 1e12, -1e12, 0.0]),
    st.floats(-200.0, 200.0),
)
ARRAYS = st.one_of(
    st.lists(FLOATS, min_size=K, max_size=K),
    st.lists(FLOATS, min_size=0, max_size=K + 2),
    st.lists(st.floats(-150.0, 150.0), min_size=K, max_size=K),
)
EMULATOR_OPS = repeatable(
    st.tuples(st.just('command'), ARRAYS),
    st.tuples(st.just('command'), st.lists(st.floats(-150.0, 150.0), min_size=K, max_size=K)),
    st.tuples(st.just('wrench'), st.sampled_from(['', 'world', 'RBall']), FLOATS, FLOATS, FLOATS),
    st.tuples(st.just('fail'), st.sampled_from(JOINTS), st.booleans()),
    st.tuples(st.just('restore')),
    st.tuples(st.just('idle')),
    st.tuples(st.just('reset')),
)
FUZZ = settings(
    max_examples=3000,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)


def test_fuzz_emulator_handlers(emulator_node: Any) -> None:
    """Whatever command, wrench, fail/restore request or idle tick reaches the emulator
    node (one node for all 3000 examples), no exception escapes; the torque applied at the
    last step is finite, within the effort limits and exactly 0 on failed joints; every
    joint state published is finite with effort 0 on failed joints; a rejected command does
    not step the arm (lockstep). A fail or restore request takes effect: the emulator's mask
    is the requested one, and a fault mask is published exactly when it changed, equal to
    it. (Between steps the last applied torque is reported, so the zeros are checked on a
    step taken under the current mask.) The run was not vacuous: every kind of operation
    came more than 50 times, commands were applied and rejected, the mask changed and was
    restored, and the arm ran with failed joints (lockstep steps only on fresh commands, so the
    brakes are not reached here; test_reliability.py covers them in realtime)."""
    from uosc_ros.nodes.emulator_node import MAX_EXTERNAL_FORCE

    node = emulator_node
    emu = node.emulator
    limits = emu.effort_limits
    kinds = ('command', 'wrench', 'fail', 'restore', 'idle', 'reset')
    counts = ('applied', 'rejected', 'braked', 'failed', 'mask_changes', 'restored')
    stats = dict.fromkeys(kinds + counts, 0)

    @FUZZ
    @given(op=EMULATOR_OPS)
    def one(op: tuple[Any, ...]) -> None:
        steps = emu.step_count
        rejected = node._rejected
        mask = emu.fault_mask.copy()
        node._mask_pub.take()  # (the masks of earlier examples were checked there)
        kind = op[0]
        stats[kind] += 1
        stepped = False  # the failed-joint zeros hold for a step taken under the current mask
        if kind == 'command':
            node._on_command(serialize_message(Float64MultiArray(data=[float(x) for x in op[1]])))
            valid = stepped = len(op[1]) == K and bool(np.all(np.isfinite(op[1])))
            assert emu.step_count == steps + (1 if valid else 0)
            assert node._rejected == rejected + (0 if valid else 1)
            stats['applied' if valid else 'rejected'] += 1
            if valid and not emu.brakes_engaged:
                expected = np.clip(np.asarray(op[1], dtype=float), -limits, limits)
                expected[emu.fault_mask == 1.0] = 0.0
                np.testing.assert_array_equal(emu.applied_torque, expected)
        elif kind == 'wrench':
            msg = WrenchStamped()
            msg.header.frame_id = op[1]
            msg.wrench.force.x, msg.wrench.force.y, msg.wrench.force.z = op[2], op[3], op[4]
            node._on_wrench(msg)
            assert np.all(np.isfinite(emu.external_force))
            assert np.all(np.abs(emu.external_force) <= MAX_EXTERNAL_FORCE)
        elif kind in ('fail', 'restore'):
            wanted = np.zeros(K)
            if kind == 'fail':
                node._on_fail(op[1], SetBool.Request(data=op[2]), SetBool.Response())
                wanted = mask.copy()
                wanted[JOINTS.index(op[1])] = 1.0 if op[2] else 0.0
            else:
                node._on_restore_all(Trigger.Request(), Trigger.Response())
            np.testing.assert_array_equal(emu.fault_mask, wanted)
            assert set(emu.failed_joints) == {JOINTS[i] for i in np.flatnonzero(wanted)}
            published = [list(m.data) for m in node._mask_pub.messages]
            if not np.array_equal(mask, wanted):
                stats['restored' if kind == 'restore' else 'mask_changes'] += 1
            assert published == ([] if np.array_equal(mask, wanted) else [wanted.tolist()])
        elif kind == 'idle':
            node._last_command_wall = -1e9  # as if no command came for a long time
            node._on_idle()
        else:  # the operator puts the arm back (keeps long runs of huge torques bounded)
            with node._lock:
                emu.reset(Q0)
                emu.set_external_force([0.0, 0.0, 0.0])
        failed = emu.fault_mask == 1.0
        stats['braked'] += int(emu.brakes_engaged)
        stats['failed'] += int(failed.any())
        applied = emu.applied_torque
        assert np.all(np.isfinite(applied))
        assert np.all(np.abs(applied) <= limits + TOL), applied
        assert not stepped or np.all(applied[failed] == 0.0)
        for msg in node._js_pub.take():
            q, v, effort = (np.asarray(x) for x in (msg.position, msg.velocity, msg.effort))
            assert q.shape == v.shape == effort.shape == (K,)
            assert np.all(np.isfinite(q)) and np.all(np.isfinite(v))
            assert np.all(np.isfinite(effort))
            assert np.all(np.abs(effort) <= limits + TOL)
            assert not stepped or np.all(effort[failed] == 0.0)
        for msg in node._mask_pub.take():
            assert list(msg.data) == emu.fault_mask.tolist()

    one()
    assert stats['applied'] > 100 and stats['rejected'] > 100, stats
    assert stats['failed'] > 100 and stats['mask_changes'] > 30, stats
    assert stats['restored'] > 10 and all(stats[k] > 50 for k in kinds), stats


# -- the controller node's own callbacks -------------------------------------------------

NAMES = st.one_of(
    st.just(JOINTS),
    st.permutations(JOINTS),
    st.lists(st.sampled_from(JOINTS + ['LShSag', '']), min_size=0, max_size=K + 2),
)
CONTROLLER_OPS = repeatable(
    st.tuples(st.just('state'), NAMES, ARRAYS, ARRAYS, st.sampled_from([1, 1, 1, 0, -5])),
    st.tuples(
        st.just('state'),
        st.just(JOINTS),
        st.lists(st.floats(-1.0, 1.0), min_size=K, max_size=K),
        st.lists(st.floats(-2.0, 2.0), min_size=K, max_size=K),
        st.just(1),
    ),  # fmt: skip
    st.tuples(st.just('mask'), st.lists(st.sampled_from([0.0, 1.0, 0.5, np.nan]), max_size=9)),
    st.tuples(st.just('mask'), st.lists(st.sampled_from([0.0, 0.0, 1.0]), min_size=K, max_size=K)),
    st.tuples(st.just('target'), st.sampled_from(['', 'world', 'base']), FLOATS, FLOATS, FLOATS),
    st.tuples(st.just('timer')),
    st.tuples(st.just('reset')),
)


def test_fuzz_controller_node_callbacks(controller_node: Any) -> None:
    """The controller node's joint-state, fault-mask, target, staleness-timer and reset
    callbacks under any input (one node for all 3000 examples): no exception escapes and
    every command published is 7 finite torques within the effort limits, exactly 0 on
    the joints the controller held failed when it computed it; ~/reset leaves no latched
    fault and no detected failure and says whether there was one. The run was not
    vacuous: every kind of call came more than 50 times, states were answered with
    commands and bad ones rejected."""
    node = controller_node
    sup = node.supervisor
    limits = sup.core.model.limits.effort
    kinds = ('state', 'mask', 'target', 'timer', 'reset')
    stats = dict.fromkeys((*kinds, 'commands', 'rejected'), 0)
    stamp_ns = [1_000_000_000]

    @FUZZ
    @given(op=CONTROLLER_OPS)
    def one(op: tuple[Any, ...]) -> None:
        kind = op[0]
        stats[kind] += 1
        computed_with = sup.fault_mask == 1.0  # the mask a joint state's command is computed with
        if kind == 'state':
            _, names, q, v, step = op
            stamp_ns[0] = max(stamp_ns[0] + step * 1_000_000, 0)
            msg = JointState()
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns[0], 10**9)
            msg.name = list(names)
            msg.position = [float(x) for x in q]
            msg.velocity = [float(x) for x in v]
            before = sum(sup.rejected.values())
            node._on_joint_state(serialize_message(msg))
            stats['rejected'] += sum(sup.rejected.values()) - before
        elif kind == 'mask':
            before = sup.faults.announced.copy()
            values = [float(x) for x in op[1]]
            node._on_fault_mask(Float64MultiArray(data=values))
            # The supervisor validates the message itself: taken as it is, or not at all.
            valid = len(values) == K and all(x in (0.0, 1.0) for x in values)
            np.testing.assert_array_equal(sup.faults.announced, values if valid else before)
        elif kind == 'target':
            msg = PointStamped()
            msg.header.frame_id = op[1]
            msg.point.x, msg.point.y, msg.point.z = op[2], op[3], op[4]
            node.goals.on_point(msg)
            hold = sup.reference.hold_point
            assert hold is None or np.all(np.isfinite(hold))
        elif kind == 'timer':
            node._on_staleness_timer()
        else:
            # Latched: a fault of the supervisor's, or failures the detector found in the
            # random states (which follow no physics, so it may well find some).
            latched = sup.latched is not None or bool(sup.faults.failures)
            response = node._on_reset(Trigger.Request(), Trigger.Response())
            assert sup.latched is None, sup.safe_reason
            assert not sup.faults.failures, sup.faults.failures
            assert (response.message != 'nothing latched') == latched, response.message
        # A state's command is computed with the mask before it; the detector runs after the
        # command is out, so a joint it finds now is held failed from the next command on.
        failed = computed_with if kind == 'state' else sup.fault_mask == 1.0
        for msg in node._cmd_pub.take():
            tau = np.asarray(msg.data)
            stats['commands'] += 1
            assert tau.shape == (K,)
            assert np.all(np.isfinite(tau))
            assert np.all(np.abs(tau) <= limits)
            assert np.all(tau[failed] == 0.0)

    one()
    assert stats['commands'] > 100 and stats['rejected'] > 100, stats
    assert all(stats[k] > 50 for k in kinds), stats


def test_unannounced_failures_publish_an_all_zero_mask() -> None:
    """With ``announce_faults:=false`` (a drive that does not report its failures) a failed
    joint still applies exactly 0 N·m, but every ``fault_mask`` the emulator node publishes
    is all zero, on the failure and on the restore; the emulator itself knows the joint
    failed. Breaking it: the mask names the failed joint, and a silent failure is not
    silent. (Its own rclpy context: not a fuzz, the callbacks are called directly.)"""
    from uosc_ros.nodes.emulator_node import EmulatorNode

    args = ['--ros-args', '-p', 'clock_mode:=lockstep', '-p', 'announce_faults:=false']
    rclpy.init(args=args, domain_id=claim_domain_id())
    try:
        node = EmulatorNode()
        node._mask_pub = masks = Recorder(Float64MultiArray)
        try:
            assert not node.announce_faults
            node._on_fail('RElbj', SetBool.Request(data=True), SetBool.Response())
            command = Float64MultiArray(data=[5.0] * K)
            node._on_command(serialize_message(command))
            assert node.emulator.fault_mask[3] == 1.0
            assert node.emulator.applied_torque[3] == 0.0
            node._on_restore_all(Trigger.Request(), Trigger.Response())
            published = [list(m.data) for m in masks.take()]
            assert published == [[0.0] * K] * 2  # one on the failure, one on the restore
        finally:
            node.shutdown()
            node.destroy_node()
    finally:
        rclpy.try_shutdown()
