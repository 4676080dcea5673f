"""ROS 2 node ``uosc_controller``: the supervised controller core behind ROS topics.

One command per received joint state, computed and published inside the ``joint_states``
callback (the 1 kHz rate comes from the arm); no timer in the control loop. The node only
converts messages: the controller stack (core, reactions, reference, supervisor) is built
by :func:`uosc_ros.factory.build_stack`.

Interfaces (``~`` is ``/uosc_controller``):

* subscribes ``joint_states`` (sensor_msgs/JointState, best effort depth 1), ``fault_mask``
  (std_msgs/Float64MultiArray, 1.0 = un-actuated, transient local), ``~/target``
  (geometry_msgs/PointStamped) and ``~/target_pose`` (geometry_msgs/PoseStamped: with
  ``task.space: pose`` its orientation too, else the position and a warning given once),
  both regulation goals in frame ``world`` (:mod:`uosc_ros.nodes.goals`);
* publishes ``effort_controller/commands`` (std_msgs/Float64MultiArray, torque per joint
  in joint order) and, after each command and stamped with the joint state they come
  from, the terms of eq. 25 ``~/disturbance/{x_a,x_u1,x_u2,jdot_qdot,x_dd_predicted}``
  (geometry_msgs/Vector3Stamped, frame 'world'; in ``pose`` also the 6-row terms as
  AccelStamped on ``~/disturbance_pose/*``, :mod:`uosc_ros.nodes.pose_topics`),
  ``~/ee_position``, ``~/ee_reference`` (geometry_msgs/PointStamped), ``~/ee_pose``
  (geometry_msgs/PoseStamped, the hand frame's position and orientation), ``~/qp/cost``
  (std_msgs/Float64, qp modes); with the failure detector (``fault_source`` observer or
  both): ``~/detected_fault_mask`` (std_msgs/Float64MultiArray, 1.0 = detected
  un-actuated, joint order, transient local; on change and every
  ``node.detected_mask_period``) and ``~/momentum_residual`` (std_msgs/Float64MultiArray,
  N·m per joint, every ``node.residual_every``-th tick while subscribed);
  ``/diagnostics`` at ``node.diagnostics_period`` (hardware_id: the URDF's robot name;
  the detected joint, time and torque fraction under ``detection.*``); the live view
  (:mod:`uosc_ros.nodes.live_view`): ``/robot_description`` once, latched, and
  ``~/markers`` at ≤ 30 Hz from a timer, never in the joint-state callback;
* services ``~/start_triangle`` and ``~/reset`` (std_srvs/Trigger: the Fig. 5 triangle from
  the hold point; clear a latched fault and the detected failures).

Parameters: every field of :class:`uosc_ros.config.ControllerConfig` under its dotted name
(``osc.kp``, ``dynamics_qp.slack_weight``) and the node's own under ``node.``
(:class:`NodeSettings`), each described from its field spec (unit, range). The gains
(``osc.kp``, ``kv``, ``kvj``, ``kpj``), the task weights (``task_qp.h_a``, ``h_u``,
``dynamics_qp.task_weight``), the limits (``torque_lower``/``upper``,
``task_qp.x_dd_lower``/``upper``) and ``mode`` change at run time: a change is validated
whole and applied at once (ramped), or refused with the reason; every other parameter is
read-only. A parameter of the old flat form, or an unknown one, is an error at start that
names its new key.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped, PoseStamped, Vector3Stamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, Float64MultiArray
from std_srvs.srv import Trigger

from uosc_ros.config import NODE_NAME, ControllerConfig, TaskSpace
from uosc_ros.config.changes import with_changes
from uosc_ros.errors import ConfigError, MalformedInputError
from uosc_ros.factory import build_stack, failure_reaction_text
from uosc_ros.frozen_gc import freeze_startup_objects
from uosc_ros.model import quaternion_xyzw
from uosc_ros.nodes.cdr import Float64ArrayEncoder, JointStateDecoder
from uosc_ros.nodes.controller_params import declare_controller_parameters, parameter_specs
from uosc_ros.nodes.goals import WORLD, GoalInput
from uosc_ros.nodes.live_view import LiveView
from uosc_ros.nodes.pose_topics import PoseTerms
from uosc_ros.nodes.realtime import make_loop_realtime, request_from_parameters
from uosc_ros.nodes.ros_util import (
    SidePublisher,
    array_to_float64_multiarray,
    command_qos,
    diagnostic_status,
    fault_mask_qos,
    make_executor,
    run_node,
    sensor_qos,
    time_to_seconds,
    trace_from_env,
)
from uosc_ros.resources import urdf_robot_name
from uosc_ros.supervision.states import InputProblem
from uosc_ros.supervision.supervisor import Command

DISTURBANCE_TERMS = ('x_a', 'x_u1', 'x_u2', 'jdot_qdot', 'x_dd_predicted')


def _set_vector(msg: Vector3Stamped, stamp: Time, v: np.ndarray) -> None:
    msg.header.stamp = stamp
    msg.vector.x, msg.vector.y, msg.vector.z = float(v[0]), float(v[1]), float(v[2])


def _set_point(msg: PointStamped, stamp: Time, p: np.ndarray) -> None:
    msg.header.stamp = stamp
    msg.point.x, msg.point.y, msg.point.z = float(p[0]), float(p[1]), float(p[2])


def _set_pose(msg: PoseStamped, stamp: Time, p: np.ndarray, rotation: np.ndarray) -> None:
    msg.header.stamp = stamp
    pose = msg.pose
    pose.position.x, pose.position.y, pose.position.z = float(p[0]), float(p[1]), float(p[2])
    o = pose.orientation
    o.x, o.y, o.z, o.w = (float(c) for c in quaternion_xyzw(rotation))


class ControllerNode(Node):
    """Answers every joint state with the supervised torque command and its eq. 25 terms."""

    def __init__(self) -> None:
        super().__init__(NODE_NAME)
        config, self.settings = declare_controller_parameters(self)
        self._names = frozenset(parameter_specs())
        self.executor_kind = self.settings.executor
        self.realtime = request_from_parameters(
            self.settings.realtime_priority, self.settings.realtime_cpu
        )
        self._terms_every = self.settings.publish_terms_every
        self.hardware_id = self.settings.hardware_id or urdf_robot_name(config.resolved_urdf())
        self.get_logger().info(
            'building the controller: its numba kernels compile on a first start (tens of '
            'seconds) and load from the on-disk cache afterwards'
        )
        self.stack = build_stack(config)
        self.supervisor = self.stack.supervisor
        self.supervisor.defer_detection = True  # detector after the command (detect_pending)
        self.get_logger().info(self.stack.warm_up().summary)
        self.get_logger().info(failure_reaction_text(config))
        self._ready_logged = False
        self._tick = 0
        self._last_stamp = Time()
        # Preallocated messages; the 1 kHz topics in serialized form (uosc_ros.nodes.cdr).
        self._js_decoder = JointStateDecoder(self.supervisor.joints)
        self._cmd_encoder = Float64ArrayEncoder(len(self.supervisor.joints))
        self._vec_msgs = {name: Vector3Stamped() for name in DISTURBANCE_TERMS}
        for msg in self._vec_msgs.values():
            msg.header.frame_id = 'world'
        self._ee_msg, self._ref_msg = PointStamped(), PointStamped()
        self._pose_msg = PoseStamped()
        for stamped in (self._ee_msg, self._ref_msg, self._pose_msg):
            stamped.header.frame_id = WORLD
        self._cost_msg = Float64()
        # Optional per-tick trace (UOSC_TRACE_DIR, benchmarks/bench_e2e.py, the e2e tests):
        # timings, the torque sent and the eq. 25 prediction (NaN when there is none).
        self._trace = trace_from_env(
            NODE_NAME,
            {'stamp_ns': 0, 'rx_ns': 0, 'cmd_ns': 0, 'done_ns': 0},
            {'tau': len(config.joints), 'x_dd_predicted': 3},
        )
        self._cmd_pub = self.create_publisher(
            Float64MultiArray, 'effort_controller/commands', command_qos()
        )
        qos = sensor_qos()
        self._vec_pubs = {
            name: self.create_publisher(Vector3Stamped, f'~/disturbance/{name}', qos)
            for name in DISTURBANCE_TERMS
        }
        self._ee_pub = self.create_publisher(PointStamped, '~/ee_position', qos)
        self._ref_pub = self.create_publisher(PointStamped, '~/ee_reference', qos)
        self._pose_pub = self.create_publisher(PoseStamped, '~/ee_pose', qos)
        self._cost_pub = self.create_publisher(Float64, '~/qp/cost', qos)
        self._diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self._pose = config.task.space is TaskSpace.POSE
        self._pose_terms = PoseTerms(self, qos, self._terms_every) if self._pose else None
        optional = {**self._vec_pubs, 'ee_position': self._ee_pub, 'ee_reference': self._ref_pub,
                    'ee_pose': self._pose_pub, 'cost': self._cost_pub}  # fmt: skip
        self._side = {
            name: SidePublisher(pub, every=self._terms_every, phase=i)
            for i, (name, pub) in enumerate(optional.items())
        }
        faults = self.supervisor.faults
        self._detected_pub = self._residual_side = None
        self._detected_sent = np.zeros(len(config.joints))
        if faults.detector is not None:
            self._detected_pub = self.create_publisher(
                Float64MultiArray, '~/detected_fault_mask', fault_mask_qos()
            )
            self._residual_encoder = Float64ArrayEncoder(len(config.joints))
            self._residual_side = SidePublisher(
                self.create_publisher(Float64MultiArray, '~/momentum_residual', qos),
                every=self.settings.residual_every,
            )
            self.create_timer(self.settings.detected_mask_period, self._publish_detected_mask)
        self.create_subscription(
            JointState, 'joint_states', self._on_joint_state, sensor_qos(), raw=True
        )
        self.create_subscription(
            Float64MultiArray, 'fault_mask', self._on_fault_mask, fault_mask_qos()
        )
        self.goals = GoalInput(self, self.stack.reference, self._pose)
        self.create_service(Trigger, '~/start_triangle', self._on_start_triangle)
        self.create_service(Trigger, '~/reset', self._on_reset)
        self.create_timer(self.settings.staleness_period, self._on_staleness_timer)
        self.create_timer(self.settings.diagnostics_period, self._publish_diagnostics)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._on_parameters_set)
        self.live_view = LiveView(self, self.supervisor, self.settings.marker_period)
        # Start-up made ~10⁵ long-lived objects (numba, pinocchio, scipy): move them out of
        # the collector's reach so that a full collection cannot stall a tick. Done before
        # announcing the node up, so the first state after "up" is answered at once.
        freeze_startup_objects()  # released at exit (no nanobind leak report)
        self._up_time: float | None = time.monotonic()  # until the first joint state
        sup = config.supervisor
        self.get_logger().info(
            f'controller up: mode={config.mode}, {len(config.joints)} joints, '
            f'stale after {sup.stale_ticks} ticks of {sup.tick_period} s'
        )

    @property
    def config(self) -> ControllerConfig:
        return self.stack.core.config

    def _changes(self, params: list[Parameter]) -> dict[str, Any]:
        """The configuration's parameters among ``params`` (not ROS's own, use_sim_time)."""
        return {p.name: p.value for p in params if p.name in self._names}

    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        """Validate run-time changes (rclpy has already refused read-only parameters, wrong
        types and out-of-range numbers): the new configuration is built and checked whole,
        or refused with the reason. Nothing changes here (:meth:`_on_parameters_set`)."""
        changes = self._changes(params)
        if not changes:
            return SetParametersResult(successful=True)
        try:
            self.stack.check_reconfigure(with_changes(self.config, changes))
        except ConfigError as exc:
            self.get_logger().warn(f'parameter change refused: {exc}')
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _on_parameters_set(self, params: list[Parameter]) -> None:
        """Apply changes rclpy has accepted (validated by :meth:`_on_set_parameters`) to
        the stack at once."""
        changes = self._changes(params)
        if not changes:
            return
        try:
            changed = self.stack.reconfigure(with_changes(self.config, changes))
        except ConfigError as exc:  # checked by _on_set_parameters: not expected
            self.get_logger().error(f'accepted parameter change not applied: {exc}')
            return
        if changed:
            values = ', '.join(f'{name}={changes[name]}' for name in changed)
            self.get_logger().info(f'parameters changed: {values}')

    # -- the tick -----------------------------------------------------------------------

    def _on_joint_state(self, raw: bytes) -> None:
        if self._up_time is not None:  # once: how long discovery kept the data away
            waited = time.monotonic() - self._up_time
            self._up_time = None
            self.get_logger().info(f'first joint state {1e3 * waited:.0f} ms after up')
        trace = self._trace
        rx_ns = time.time_ns() if trace is not None else 0
        try:
            msg = self._js_decoder.decode(raw)
        except MalformedInputError as exc:  # what a typed subscription could not deserialize
            self.supervisor.reject(InputProblem.MALFORMED)
            self.get_logger().warn(f'rejected joint state: {exc}', throttle_duration_sec=1.0)
            return
        command = self.supervisor.on_joint_state(
            msg.name, msg.position, msg.velocity, msg.stamp_seconds, msg.effort
        )
        if command is None:
            self.get_logger().warn(
                f'rejected joint state: {self.supervisor.last_rejection}',
                throttle_duration_sec=1.0,
            )
            return
        stamp = self._last_stamp  # one preallocated Time: the stamp of the last good state
        stamp.sec, stamp.nanosec = msg.stamp_sec, msg.stamp_nanosec
        self._publish_command(command)
        cmd_ns = time.time_ns() if trace is not None else 0
        self._tick += 1
        self.supervisor.detect_pending()  # after the command: its result is for the next tick
        if self._detected_pub is not None:
            self._publish_detection()
        self._publish_terms(command, stamp)
        if trace is not None:
            i = trace.next_row()
            if i >= 0:
                c = trace.columns
                c['stamp_ns'][i] = stamp.sec * 1_000_000_000 + stamp.nanosec
                c['rx_ns'][i] = rx_ns
                c['cmd_ns'][i] = cmd_ns
                c['done_ns'][i] = time.time_ns()
                c['tau'][i] = command.tau
                if command.x_dd_predicted is not None:
                    c['x_dd_predicted'][i] = command.x_dd_predicted

    def _publish_command(self, command: Command) -> None:
        self._cmd_pub.publish(self._cmd_encoder.encode(command.tau))

    def _publish_terms(self, command: Command, stamp: Time) -> None:
        """The eq. 25 terms, positions and QP cost of a tick, after its command.

        Each topic is a :class:`~uosc_ros.nodes.ros_util.SidePublisher`: published every
        ``node.publish_terms_every``-th tick, the topics spread over those ticks, and only
        while it has subscribers (a late subscriber gets a later tick, as with any volatile
        topic).
        """
        side = self._side
        out = command.output
        if out is not None:
            d = out.decomposition
            for name, value in (
                ('x_a', d.x_a),
                ('x_u1', d.x_u1),
                ('x_u2', d.x_u2),
                ('jdot_qdot', d.jdot_qdot),
            ):
                if side[name].due() and np.isfinite(value).all():
                    _set_vector(self._vec_msgs[name], stamp, value)
                    side[name].publish(self._vec_msgs[name])
            if side['ee_position'].due():
                _set_point(self._ee_msg, stamp, out.x)
                side['ee_position'].publish(self._ee_msg)
            if side['ee_reference'].due():
                _set_point(self._ref_msg, stamp, out.x_des)
                side['ee_reference'].publish(self._ref_msg)
            if side['ee_pose'].due():
                _set_pose(self._pose_msg, stamp, out.x, self.stack.core.state.rotation)
                side['ee_pose'].publish(self._pose_msg)
            cost = out.solution.cost
            if side['cost'].due() and out.mode.is_qp and np.isfinite(cost):
                self._cost_msg.data = float(cost)
                side['cost'].publish(self._cost_msg)
        if side['x_dd_predicted'].due() and command.x_dd_predicted is not None:
            msg = self._vec_msgs['x_dd_predicted']
            _set_vector(msg, stamp, command.x_dd_predicted)
            side['x_dd_predicted'].publish(msg)
        if self._pose_terms is not None:
            self._pose_terms.publish(command, stamp)

    def _publish_detection(self) -> None:
        """After a command: the detected mask if it changed, the residual when due."""
        faults = self.supervisor.faults
        if not np.array_equal(faults.detected, self._detected_sent):
            self._publish_detected_mask()
            latest = faults.failures[-1] if faults.failures else None
            if latest is not None and self._detected_sent[latest.joint]:
                name = self.supervisor.joints[latest.joint]
                self.get_logger().warn(
                    f'detected failure of {name} at t={latest.time:.4f} s (onset '
                    f'{latest.onset:.4f} s, delivered fraction {latest.fraction:.2f})'
                )
        side, residual = self._residual_side, faults.residual
        if side is not None and residual is not None and side.due():
            side.publish(self._residual_encoder.encode(residual))

    def _publish_detected_mask(self) -> None:
        if self._detected_pub is None:
            return
        self._detected_sent[:] = self.supervisor.faults.detected
        self._detected_pub.publish(array_to_float64_multiarray(self._detected_sent))

    def _on_staleness_timer(self) -> None:
        command = self.supervisor.poll()
        if command is not None:
            self._publish_command(command)
            self.get_logger().warn(f'safe mode: {command.safe_reason}', throttle_duration_sec=1.0)

    def _on_fault_mask(self, msg: Float64MultiArray) -> None:
        before = self.supervisor.fault_mask
        if not self.supervisor.on_fault_mask(msg.data):
            self.get_logger().warn(
                f'rejected fault mask: {self.supervisor.last_rejection}',
                throttle_duration_sec=1.0,
            )
        elif not np.array_equal(before, self.supervisor.fault_mask):
            self.get_logger().info(f'fault mask now {self.supervisor.fault_mask.tolist()}')

    def _on_start_triangle(self, request: Trigger.Request, response: Trigger.Response) -> Any:
        t_now = time_to_seconds(self._last_stamp)
        response.success = self.stack.reference.start_triangle(t_now)
        ref = self.config.reference
        response.message = (
            f'triangle of {ref.triangle_side} m over {ref.triangle_duration} s '
            f'from t={t_now:.3f} s'
            if response.success
            else 'no joint state yet'
        )
        return response

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Any:
        sup = self.supervisor
        cleared = [sup.safe_reason] if sup.latched is not None else []
        detected = [sup.joints[f.joint] for f in sup.faults.failures]
        if detected:
            cleared.append('detected failures: ' + ', '.join(detected))
        response.success = True
        was = sup.reset()
        response.message = 'cleared ' + '; '.join(cleared) if was else 'nothing latched'
        self.get_logger().info(response.message)
        return response

    def save_trace(self) -> None:
        """Write the timing trace if one is being recorded (at shutdown)."""
        if self._trace is not None:
            self._trace.save()

    # -- diagnostics --------------------------------------------------------------------

    def _publish_diagnostics(self) -> None:
        diagnostics = self.supervisor.diagnostics()
        values = diagnostics.key_values()
        values['executor'] = str(self.executor_kind)
        values['rejected_targets'] = str(self.goals.rejections)
        if self.goals.last_rejection:
            values['last_target_rejection'] = self.goals.last_rejection
        values.update(self.live_view.diagnostics())
        ready = values.get('fault_reactions_ready', '')
        if not self._ready_logged and ready and ready.split('/')[0] == ready.split('/')[-1]:
            self._ready_logged = True
            self.get_logger().info(f'fault reactions ready for every joint ({ready})')
        worker = self.stack.worker
        if worker is not None and worker is self.stack.core.reactions and not worker.alive:
            self.get_logger().error(
                'fault-reaction worker is dead: dynamics_qp reacts with the QP alone',
                throttle_duration_sec=10.0,
            )
        status = diagnostic_status(
            f'{self.get_fully_qualified_name()[1:]}: control loop',
            self.hardware_id,
            diagnostics.level,
            diagnostics.message,
            values,
        )
        diag = DiagnosticArray(status=[status])
        diag.header.stamp = self.get_clock().now().to_msg()
        self._diag_pub.publish(diag)

    def destroy_node(self) -> None:
        self.stack.close()
        super().destroy_node()


def _start(node: ControllerNode) -> Any:
    executor = make_executor(node.executor_kind)
    executor.add_node(node)
    make_loop_realtime(node.realtime, 'receive', node.get_logger().info)
    return executor


def _close(node: ControllerNode) -> None:
    node.save_trace()


def main(args: list[str] | None = None) -> None:
    """Entry point of ``ros2 run uosc_ros controller``."""
    run_node(NODE_NAME, ControllerNode, _start, _close, args)


if __name__ == '__main__':
    main()
