"""The controller node in-process, driven by real messages from a test node (same executor)."""

from __future__ import annotations

import sys
from collections.abc import Callable, Iterator
from dataclasses import replace
from typing import Any

import numpy as np
import pinocchio as pin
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
from rosproc import spin_until
from scipy.spatial.transform import Rotation
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, Float64MultiArray
from std_srvs.srv import Trigger

from uosc_ros.config import COMAN_JOINTS, SupervisorConfig
from uosc_ros.model import RobotModel
from uosc_ros.nodes.controller_node import DISTURBANCE_TERMS, ControllerNode
from uosc_ros.nodes.ros_util import fault_mask_qos, sensor_qos
from uosc_ros.resources import urdf_path
from uosc_ros.supervision.supervisor import ControllerSupervisor

Q0 = np.array([0.56, -0.2, 0.0, -1.0, 0.0, 0.0, 0.0])
V0 = np.array([0.1, -0.2, 0.05, 0.3, -0.1, 0.2, 0.0])
pytestmark = [pytest.mark.timeout(240), pytest.mark.ros]
# [s] hang guard of every wait on a message, a count or a stamp: the condition decides, not
# the time (a loaded machine delays; only a node that never answers reaches it)
WAIT = 30.0


def _hand_pinocchio(q_arm: np.ndarray) -> Any:
    """The hand frame's pose (pin.SE3) by Pinocchio's forward kinematics of the full URDF."""
    full = pin.buildModelFromUrdf(str(urdf_path()))
    data = full.createData()
    q = pin.neutral(full)
    for name, value in zip(COMAN_JOINTS, q_arm, strict=True):
        q[full.idx_qs[full.getJointId(name)]] = value
    pin.framesForwardKinematics(full, data, q)
    return data.oMf[full.getFrameId('RBall')]


def _stamp_of(m: Any) -> int:
    return m.header.stamp.sec * 10**9 + m.header.stamp.nanosec


class Driver(Node):
    """Plays the arm: publishes joint states, records everything the controller sends."""

    def __init__(self) -> None:
        super().__init__('driver')
        deep = QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT)
        self.js_pub = self.create_publisher(JointState, '/joint_states', sensor_qos())
        self.mask_pub = self.create_publisher(Float64MultiArray, '/fault_mask', fault_mask_qos())
        self.target_pub = self.create_publisher(PointStamped, '/uosc_controller/target', 10)
        self.commands: list[np.ndarray] = []
        self.terms: dict[str, dict[int, np.ndarray]] = {n: {} for n in DISTURBANCE_TERMS}
        self.reference: list[np.ndarray] = []
        self.stamps: dict[str, list[int]] = {'ee_position': [], 'ee_reference': [], 'ee_pose': []}
        self.costs: list[float] = []
        self.diags: list[dict[str, str]] = []
        self.create_subscription(
            Float64MultiArray,
            '/effort_controller/commands',
            lambda m: self.commands.append(np.array(m.data)),
            deep,
        )
        for name in DISTURBANCE_TERMS:
            self.create_subscription(
                Vector3Stamped,
                f'/uosc_controller/disturbance/{name}',
                lambda m, n=name: self.terms[n].__setitem__(
                    m.header.stamp.sec * 10**9 + m.header.stamp.nanosec,
                    np.array([m.vector.x, m.vector.y, m.vector.z]),
                ),
                deep,
            )
        self.create_subscription(
            PointStamped, '/uosc_controller/ee_reference', self._on_reference, deep
        )
        self.positions: dict[int, np.ndarray] = {}  # ~/ee_position by stamp
        self.create_subscription(
            PointStamped, '/uosc_controller/ee_position', self._on_position, deep
        )
        self.create_subscription(
            PoseStamped,
            '/uosc_controller/ee_pose',
            lambda m: self.stamps['ee_pose'].append(_stamp_of(m)),
            deep,
        )
        self.create_subscription(
            Float64, '/uosc_controller/qp/cost', lambda m: self.costs.append(m.data), deep
        )
        self.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag, 10)
        self.msg = JointState()
        self.msg.name = list(COMAN_JOINTS)
        self.ticks = 0

    def _on_position(self, m: PointStamped) -> None:
        self.positions[_stamp_of(m)] = np.array([m.point.x, m.point.y, m.point.z])
        self.stamps['ee_position'].append(_stamp_of(m))

    def _on_reference(self, m: PointStamped) -> None:
        self.reference.append(np.array([m.point.x, m.point.y, m.point.z]))
        self.stamps['ee_reference'].append(_stamp_of(m))

    def _on_diag(self, m: DiagnosticArray) -> None:
        for s in m.status:
            if s.name.startswith('uosc_controller'):
                self.diags.append({kv.key: kv.value for kv in s.values} | {'msg': s.message})

    def send(self, q: np.ndarray = Q0, v: np.ndarray = V0) -> int:
        """Publish the next joint state (stamps 1 ms apart); return its stamp [ns]."""
        self.ticks += 1
        stamp_ns = self.ticks * 1_000_000
        self.msg.header.stamp.sec, self.msg.header.stamp.nanosec = divmod(stamp_ns, 10**9)
        self.msg.position = q.tolist()
        self.msg.velocity = v.tolist()
        self.js_pub.publish(self.msg)
        return stamp_ns


@pytest.fixture
def ros(
    request: pytest.FixtureRequest,
) -> Iterator[tuple[Driver, ControllerNode, SingleThreadedExecutor]]:
    """A controller node and the driver on one executor; ``request.param`` (indirect
    parametrization) holds extra ``-p name:=value`` arguments of the controller."""
    params: tuple[str, ...] = getattr(request, 'param', ())
    rclpy.init(args=['--ros-args', *params] if params else None)
    controller = ControllerNode()
    driver = Driver()
    executor = SingleThreadedExecutor()
    executor.add_node(controller)
    executor.add_node(driver)
    try:
        yield driver, controller, executor
    finally:
        executor.shutdown()
        driver.destroy_node()
        controller.destroy_node()
        rclpy.try_shutdown()


def _step(driver: Driver, executor: Any, n: int = 1) -> int:
    """Send n joint states, each answered before the next; return the last stamp."""
    stamp = 0
    for _ in range(n):
        before = len(driver.commands)
        stamp = driver.send()
        assert spin_until(executor, lambda b=before: len(driver.commands) > b, WAIT)
    return stamp


def _step_until(driver: Driver, executor: Any, predicate: Any, limit: int = 5000) -> int:
    """Send joint states one by one (each answered) until ``predicate()``; the last stamp.
    ``limit`` states is the hang guard."""
    for _ in range(limit):
        stamp = _step(driver, executor)
        executor.spin_once(timeout_sec=0.001)
        if predicate():
            return stamp
    raise AssertionError(f'not reached in {limit} joint states')


def test_one_command_per_joint_state_with_stamped_terms(ros) -> None:
    """Each joint state is answered by one command; the terms carry its stamp and the
    prediction equals J·ABA(q, q̇, τ) + J̇q̇ of the received command to 1e-9 relative."""
    driver, controller, executor = ros
    # This test's pace is not 1 kHz: keep the staleness timer out of the command count.
    controller.supervisor.settings = SupervisorConfig(stale_ticks=10**6)
    assert spin_until(executor, lambda: driver.js_pub.get_subscription_count() > 0, WAIT)
    stamp = _step(driver, executor, 60)
    assert spin_until(executor, lambda: stamp in driver.terms['x_dd_predicted'], WAIT)
    for name in DISTURBANCE_TERMS:
        assert stamp in driver.terms[name], name
    tau = driver.commands[-1]
    model = RobotModel(urdf_path(), 'RBall', list(COMAN_JOINTS))
    state = model.new_state()
    model.update(state, Q0, V0)
    xdd = state.J @ model.forward_dynamics(Q0, V0, tau) + state.jdot_qdot
    np.testing.assert_allclose(driver.terms['x_dd_predicted'][stamp], xdd, rtol=1e-9, atol=1e-9)
    assert len(driver.commands) == 60


def test_a_joint_state_is_two_calls_into_the_stack(ros) -> None:
    """The tick of docs/architecture.md: the node's joint-state callback calls the
    supervisor exactly twice, ``on_joint_state`` and, after the command is published,
    ``detect_pending``; a state the supervisor rejects is ``on_joint_state`` alone (no
    command, nothing pending). Every public method of the supervisor is watched, and only
    the calls made by the callback itself are counted (the timers call it too)."""
    driver, controller, executor = ros
    sup = controller.supervisor
    sup.settings = SupervisorConfig(stale_ticks=10**6)  # not 1 kHz: no staleness commands
    calls: list[str] = []

    def watched(name: str, fn: Callable[..., Any]) -> Callable[..., Any]:
        def call(*args: Any, **kwargs: Any) -> Any:
            if sys._getframe(1).f_code.co_name == '_on_joint_state':
                calls.append(name)
            return fn(*args, **kwargs)

        return call

    public = [n for n, v in vars(ControllerSupervisor).items()
              if callable(v) and not n.startswith('_')]  # fmt: skip
    assert {'on_joint_state', 'detect_pending', 'reject', 'poll'} <= set(public)
    for name in public:
        setattr(sup, name, watched(name, getattr(sup, name)))
    controller._publish_command = watched('command', controller._publish_command)
    assert spin_until(executor, lambda: driver.js_pub.get_subscription_count() > 0, WAIT)
    _step(driver, executor, 3)
    assert calls == ['on_joint_state', 'command', 'detect_pending'] * 3
    calls.clear()
    rejected = sum(sup.rejected.values())
    driver.send(q=np.full(len(COMAN_JOINTS), np.nan))
    assert spin_until(executor, lambda: sum(sup.rejected.values()) > rejected, WAIT)
    assert calls == ['on_joint_state']


def test_fault_mask_and_staleness(ros) -> None:
    """A fault mask makes the next command exactly 0 on RShSag (the next state after the
    node has the mask: waited for on the node, not for a fixed time); without joint states
    the timer keeps sending the safe command and /diagnostics reports 'stale'."""
    driver, controller, executor = ros
    assert spin_until(executor, lambda: driver.js_pub.get_subscription_count() > 0, WAIT)
    _step(driver, executor, 5)
    assert spin_until(executor, lambda: driver.mask_pub.get_subscription_count() > 0, WAIT)
    driver.mask_pub.publish(Float64MultiArray(data=[1.0, 0, 0, 0, 0, 0, 0]))
    assert spin_until(executor, lambda: controller.supervisor.fault_mask[0] == 1.0, WAIT)
    _step(driver, executor, 1)
    assert driver.commands[-1][0] == 0.0
    n = len(driver.commands)
    assert spin_until(executor, lambda: len(driver.commands) > n + 5, WAIT)
    assert all(np.all(np.isfinite(c)) and c[0] == 0.0 for c in driver.commands[n:])
    assert spin_until(
        executor, lambda: any(d['safe_mode_reason'] == 'stale' for d in driver.diags), WAIT
    )


def test_mode_parameter_services_and_target(ros) -> None:
    """mode switches at run time through the parameter service, an unknown mode and a
    read-only setting are refused; ~/target moves the reference; ~/start_triangle starts
    the Fig. 5 triangle from there: the reference leaves the goal on the next ticks,
    travelling at most the triangle's side from it (~/reset: the latched-fault test). The
    target is waited for by stepping until the reference is at it (no fixed wait)."""
    driver, controller, executor = ros
    controller.supervisor.settings = SupervisorConfig(stale_ticks=10**6)  # not a 1 kHz pace
    assert spin_until(executor, lambda: driver.js_pub.get_subscription_count() > 0, WAIT)
    _step(driver, executor, 3)
    client = driver.create_client(SetParameters, '/uosc_controller/set_parameters')
    assert client.wait_for_service(timeout_sec=WAIT)

    def set_param(name: str, value: ParameterValue) -> bool:
        future = client.call_async(
            SetParameters.Request(parameters=[ParameterMsg(name=name, value=value)])
        )
        assert spin_until(executor, future.done, WAIT)
        return bool(future.result().results[0].successful)

    string = ParameterType.PARAMETER_STRING
    assert set_param('mode', ParameterValue(type=string, string_value='gravity'))
    assert controller.supervisor.mode == 'gravity'
    assert not set_param('mode', ParameterValue(type=string, string_value='bogus'))
    assert controller.supervisor.mode == 'gravity'
    assert not set_param(
        'osc.rcond', ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=1e-3)
    )
    assert set_param('mode', ParameterValue(type=string, string_value='osc'))
    goal = np.array([0.3, -0.2, 0.1])
    target = PointStamped()
    target.header.frame_id = 'world'
    target.point.x, target.point.y, target.point.z = goal.tolist()
    assert spin_until(executor, lambda: driver.target_pub.get_subscription_count() > 0, WAIT)
    driver.target_pub.publish(target)
    _step_until(driver, executor, lambda: bool(driver.reference)
                and np.allclose(driver.reference[-1], goal))  # fmt: skip
    n = len(driver.reference)
    _step(driver, executor, 20)
    assert spin_until(executor, lambda: len(driver.reference) >= n + 20, WAIT)
    np.testing.assert_allclose(driver.reference[-1], goal)  # held without the triangle
    trig = driver.create_client(Trigger, '/uosc_controller/start_triangle')
    assert trig.wait_for_service(timeout_sec=WAIT)
    future = trig.call_async(Trigger.Request())
    assert spin_until(executor, future.done, WAIT)
    n = len(driver.reference)
    _step(driver, executor, 50)
    assert spin_until(executor, lambda: len(driver.reference) >= n + 50, WAIT)
    moved = np.array([np.linalg.norm(r - goal) for r in driver.reference[n:]])
    assert moved[-1] > 1e-6, moved  # the reference travels along the triangle
    assert (
        np.all(np.diff(moved) >= -1e-12)
        and moved.max() <= controller.config.reference.triangle_side
    )


LATCHING = ('-p', 'mode:=qp', '-p', 'node.diagnostics_period:=0.05',
            '-p', f'torque_upper:={[0.01] * 7}', '-p', f'torque_lower:={[-0.01] * 7}')  # fmt: skip


@pytest.mark.parametrize('ros', [LATCHING], indirect=True)
def test_reset_clears_a_latched_fault_and_control_resumes(ros) -> None:
    """A QP infeasible on every tick (torque limits ±0.01 N·m, mode qp) latches safe mode:
    /diagnostics says 'latched:qp_failure', no state is answered by the control law (no
    ~/ee_reference carries its stamp), and neither more good states nor removing the cause
    (mode osc) clear it. ~/reset does: the states sent after it are answered by the law
    again (their stamps on ~/ee_reference), /diagnostics reports no safe mode, and a second
    reset finds nothing latched. Every command stays within ±0.01 N·m. That no latched
    state was answered is read once the answers after the reset have arrived (one topic
    from one publisher arrives in order: a latched answer would have come before them)."""
    driver, controller, executor = ros
    controller.supervisor.settings = replace(
        controller.supervisor.settings, stale_ticks=10**6
    )  # not a 1 kHz pace: keep staleness out of it
    assert spin_until(executor, lambda: driver.js_pub.get_subscription_count() > 0, WAIT)

    def reason() -> str:
        return driver.diags[-1]['safe_mode_reason'] if driver.diags else ''

    for _ in range(200):
        _step(driver, executor)
        if reason().startswith('latched:'):
            break
    assert reason().startswith('latched:qp_failure'), reason()
    client = driver.create_client(SetParameters, '/uosc_controller/set_parameters')
    assert client.wait_for_service(timeout_sec=WAIT)
    value = ParameterValue(type=ParameterType.PARAMETER_STRING, string_value='osc')
    future = client.call_async(
        SetParameters.Request(parameters=[ParameterMsg(name='mode', value=value)])
    )
    assert spin_until(executor, future.done, WAIT) and future.result().results[0].successful
    first = driver.ticks + 1
    last = _step(driver, executor, 30)
    latched = set(range(first * 1_000_000, last + 1, 1_000_000))
    driver.diags.clear()
    assert spin_until(executor, lambda: bool(driver.diags), WAIT)
    assert reason().startswith('latched:qp_failure'), reason()
    reset = driver.create_client(Trigger, '/uosc_controller/reset')
    assert reset.wait_for_service(timeout_sec=WAIT)

    def call_reset() -> Trigger.Response:
        future = reset.call_async(Trigger.Request())
        assert spin_until(executor, future.done, WAIT)
        return future.result()

    assert 'qp_failure' in call_reset().message
    first = driver.ticks + 1
    last = _step(driver, executor, 30)
    after = set(range(first * 1_000_000, last + 1, 1_000_000))
    assert spin_until(executor, lambda: after <= set(driver.stamps['ee_reference']), WAIT)
    assert not latched & set(driver.stamps['ee_reference']), 'the law answered while latched'
    driver.diags.clear()
    assert spin_until(executor, lambda: bool(driver.diags), WAIT)
    assert reason() == '' and driver.diags[-1]['mode'] == 'osc', driver.diags[-1]
    assert call_reset().message == 'nothing latched'
    commands = np.array(driver.commands)
    assert np.all(np.isfinite(commands)) and np.all(np.abs(commands) <= 0.01 + 1e-12)


def test_cartesian_interfaces_and_frames(ros, capfd: pytest.CaptureFixture[str]) -> None:
    """~/ee_pose carries the hand frame's position (= ~/ee_position of the same stamp) and
    orientation (= Pinocchio's forward kinematics of the full URDF, computed here);
    ~/target_pose moves the reference to its position and warns once that the orientation
    is ignored; a target or target pose in another frame than world is rejected (the
    reference stays), counted in /diagnostics with the frame in the reason, logged as an
    error. Every wait is on a message or a count (the pose's stamp, the reference at the
    goal, the rejection count), none for a fixed time."""
    driver, controller, executor = ros
    controller.supervisor.settings = replace(  # not a 1 kHz pace: keep staleness out of it
        controller.supervisor.settings, stale_ticks=10**6
    )
    poses: dict[int, PoseStamped] = {}
    points: dict[int, np.ndarray] = {}

    deep = QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT)
    driver.create_subscription(
        PoseStamped, '/uosc_controller/ee_pose', lambda m: poses.__setitem__(_stamp_of(m), m), deep
    )
    driver.create_subscription(
        PointStamped,
        '/uosc_controller/ee_position',
        lambda m: points.__setitem__(_stamp_of(m), np.array([m.point.x, m.point.y, m.point.z])),
        deep,
    )
    pose_pub = driver.create_publisher(PoseStamped, '/uosc_controller/target_pose', 10)
    assert spin_until(executor, lambda: driver.js_pub.get_subscription_count() > 0, WAIT)
    assert spin_until(
        executor,
        lambda: (
            pose_pub.get_subscription_count() > 0
            and driver.target_pub.get_subscription_count() > 0
        ),
        WAIT,
    )
    _step_until(driver, executor, lambda: bool(set(poses) & set(points)))
    stamp = max(set(poses) & set(points))
    pose = poses[stamp]
    assert pose.header.frame_id == 'world'
    p, o = pose.pose.position, pose.pose.orientation
    np.testing.assert_array_equal([p.x, p.y, p.z], points[stamp])
    hand = _hand_pinocchio(Q0)
    np.testing.assert_allclose([p.x, p.y, p.z], hand.translation, atol=1e-9)
    rotation = Rotation.from_quat([o.x, o.y, o.z, o.w]).as_matrix()
    np.testing.assert_allclose(rotation, hand.rotation, atol=1e-9)

    def send_pose(frame: str, goal: np.ndarray) -> None:
        msg = PoseStamped()
        msg.header.frame_id = frame
        msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = goal.tolist()
        msg.pose.orientation.z = msg.pose.orientation.w = 0.5**0.5
        pose_pub.publish(msg)

    goal = np.array([0.25, -0.15, 0.05])
    send_pose('world', goal)
    send_pose('world', goal)
    _step_until(driver, executor, lambda: bool(driver.reference)
                and np.allclose(driver.reference[-1], goal))  # fmt: skip
    bad = PointStamped()
    bad.header.frame_id = 'base_link'
    bad.point.x = 1.0
    driver.target_pub.publish(bad)
    send_pose('tool0', np.zeros(3))
    driver.diags.clear()
    assert spin_until(  # both rejections counted (and so both world poses taken before)
        executor, lambda: bool(driver.diags) and driver.diags[-1]['rejected_targets'] == '2', WAIT
    ), driver.diags[-1:]
    n = len(driver.reference)
    _step(driver, executor, 2)
    assert spin_until(executor, lambda: len(driver.reference) >= n + 2, WAIT)
    np.testing.assert_allclose(driver.reference[-1], goal)
    assert driver.diags[-1]['rejected_targets'] == '2'
    assert "'tool0'" in driver.diags[-1]['last_target_rejection']
    err = capfd.readouterr().err
    assert err.count('orientation is ignored') == 1, err
    assert "~/target in frame 'base_link' rejected" in err


def _set_mode(driver: Driver, executor: Any, mode: str) -> bool:
    client = driver.create_client(SetParameters, '/uosc_controller/set_parameters')
    assert client.wait_for_service(timeout_sec=WAIT)
    value = ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=mode)
    future = client.call_async(
        SetParameters.Request(parameters=[ParameterMsg(name='mode', value=value)])
    )
    assert spin_until(executor, future.done, WAIT)
    driver.destroy_client(client)
    return bool(future.result().results[0].successful)


EVERY = 3


@pytest.mark.parametrize('ros', [('-p', f'node.publish_terms_every:={EVERY}')], indirect=True)
def test_publish_terms_every_spreads_the_optional_topics(ros) -> None:
    """With ``node.publish_terms_every:=3`` every joint state still gets its command, while
    each optional topic (the eq. 25 terms, ~/ee_position, ~/ee_reference, ~/ee_pose) carries
    the stamp of every third state only, exactly 3 ms apart, and the topics do not all land
    on the same tick (all three stamp phases are used). The hand position published is
    still Pinocchio's forward kinematics of the state it is stamped with. Counted on 90
    states sent once every topic has been heard (so none was still matching): each topic
    carries exactly 30 of them."""
    driver, controller, executor = ros
    controller.supervisor.settings = replace(controller.supervisor.settings, stale_ticks=10**6)
    assert spin_until(executor, lambda: driver.js_pub.get_subscription_count() > 0, WAIT)

    def topics() -> dict[str, list[int]]:
        return {**{k: sorted(v) for k, v in driver.terms.items()}, **driver.stamps}

    _step_until(driver, executor, lambda: all(topics().values()))  # every topic matched
    start = driver.ticks * 1_000_000
    n_before = len(driver.commands)
    n = 90
    _step(driver, executor, n)

    def counted() -> dict[str, np.ndarray]:
        return {name: np.array([t for t in stamps if t > start]) // 1_000_000
                for name, stamps in topics().items()}  # fmt: skip

    assert spin_until(
        executor, lambda: all(len(t) >= n // EVERY for t in counted().values()), WAIT
    ), {name: len(t) for name, t in counted().items()}
    assert len(driver.commands) - n_before == n
    phases = set()
    for name, ticks in counted().items():
        assert len(ticks) == n // EVERY, (name, len(ticks))
        assert np.all(np.diff(ticks) == EVERY), (name, ticks)
        phases.add(int(ticks[0]) % EVERY)
    assert phases == set(range(EVERY)), phases
    hand = _hand_pinocchio(Q0).translation
    assert driver.positions and all(
        np.allclose(p, hand, rtol=0, atol=1e-9) for p in driver.positions.values()
    )


def _check_prediction(driver: Driver, stamp: int) -> None:
    """x_dd_predicted of ``stamp`` = J·ABA(q, q̇, τ) + J̇q̇ of the last command (Pinocchio's
    ABA through the package's model, 1e-9)."""
    tau = driver.commands[-1]
    model = RobotModel(urdf_path(), 'RBall', list(COMAN_JOINTS))
    state = model.new_state()
    model.update(state, Q0, V0)
    xdd = state.J @ model.forward_dynamics(Q0, V0, tau) + state.jdot_qdot
    np.testing.assert_allclose(driver.terms['x_dd_predicted'][stamp], xdd, rtol=1e-9, atol=1e-9)


def test_qp_cost_is_published_in_the_qp_modes_only(ros) -> None:
    """~/qp/cost carries one value per answered state in modes qp and dynamics_qp (switched
    to at run time), none in osc and gravity; each is finite and ≥ 0 (both costs are
    weighted sums of squares: eq. 28 with its constant, the dynamics QP's unscaled task and
    posture terms). The count starts once the node's ~/qp/cost publisher has matched the
    driver's subscription (its own count of matched subscriptions, not a wait); each count
    is waited for (a QP mode's 20 costs, the last state's prediction), and the total is read
    once the last mode's 20 have arrived: costs of one publisher arrive in order, so a cost
    sent in osc or gravity would have come before them and been counted."""
    driver, controller, executor = ros
    controller.supervisor.settings = replace(controller.supervisor.settings, stale_ticks=10**6)
    assert spin_until(executor, lambda: driver.js_pub.get_subscription_count() > 0, WAIT)
    cost_pub = controller._cost_pub  # noqa: SLF001 (its match count: the driver hears it)
    assert spin_until(executor, lambda: cost_pub.get_subscription_count() > 0, WAIT)
    expected = {'osc': 0, 'qp': 20, 'gravity': 0, 'dynamics_qp': 20}
    counts = {}
    for mode in ('osc', 'qp', 'gravity', 'dynamics_qp'):
        assert _set_mode(driver, executor, mode), mode
        before = len(driver.costs)
        stamp = _step(driver, executor, 20)
        assert spin_until(executor, lambda s=stamp: s in driver.terms['x_dd_predicted'], WAIT)
        assert spin_until(
            executor, lambda b=before, m=mode: len(driver.costs) - b >= expected[m], WAIT
        ), mode
        counts[mode] = len(driver.costs) - before
        if mode != 'gravity':
            _check_prediction(driver, stamp)
    assert counts == expected, counts
    assert len(driver.costs) == sum(expected.values())
    costs = np.array(driver.costs)
    assert np.all(np.isfinite(costs)) and np.all(costs >= 0.0), costs


PLAN = ('-p', 'mode:=osc', '-p', 'fault_plan.enabled:=true', '-p', 'node.diagnostics_period:=0.05')


@pytest.mark.parametrize('ros', [PLAN], indirect=True)
def test_run_time_switch_to_dynamics_qp_starts_the_reaction_worker(ros) -> None:
    """With the fault plan enabled and the node started in osc, no fault-reaction worker
    runs (nothing on /diagnostics about it); ``mode:=dynamics_qp`` through the parameter
    service starts it: /diagnostics report mode dynamics_qp and the worker alive with
    exactly 0 of its 7 single-joint reactions precomputed (the driver's states move, |q̇| up
    to 0.3 rad/s, above the worker's 0.05 rad/s 'at rest': it precomputes only for a
    resting arm), and the commands after the switch are the dynamics QP's (x_dd_predicted =
    J·ABA(τ) + J̇q̇ of the command sent, a cost per tick: exactly 20 for 20 states)."""
    driver, controller, executor = ros
    controller.supervisor.settings = replace(controller.supervisor.settings, stale_ticks=10**6)
    assert spin_until(executor, lambda: driver.js_pub.get_subscription_count() > 0, WAIT)
    _step(driver, executor, 5)
    driver.diags.clear()
    assert spin_until(executor, lambda: len(driver.diags) >= 2, WAIT)
    assert driver.diags[-1]['mode'] == 'osc'
    assert not any('fault_reaction_worker' in d for d in driver.diags), driver.diags[-1]
    assert controller.stack.worker is None
    assert _set_mode(driver, executor, 'dynamics_qp')
    before = len(driver.costs)
    stamp = _step(driver, executor, 20)
    assert spin_until(executor, lambda: stamp in driver.terms['x_dd_predicted'], WAIT)
    _check_prediction(driver, stamp)
    driver.diags.clear()
    assert spin_until(executor, lambda: len(driver.diags) >= 2, WAIT)
    diag = driver.diags[-1]
    assert diag['mode'] == 'dynamics_qp' and diag['fault_reaction_worker'] == 'alive', diag
    assert diag['fault_reactions_ready'] == '0/7', diag
    assert spin_until(executor, lambda: len(driver.costs) - before >= 20, WAIT)
    assert len(driver.costs) - before == 20
