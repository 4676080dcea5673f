"""ROS 2 node ``uosc_controller``: the supervised controller core behind ROS topics.

One command per received joint state, computed and published inside the ``joint_states``
callback (the 1 kHz rate comes from the arm); no timer in the control loop.

Interfaces (``~`` is ``/uosc_controller``):

* subscribes ``joint_states`` (sensor_msgs/JointState, best effort depth 1), ``fault_mask``
  (std_msgs/Float64MultiArray, 1.0 = un-actuated, transient local) and ``~/target``
  (geometry_msgs/PointStamped, frame 'world': a regulation goal);
* publishes ``effort_controller/commands`` (std_msgs/Float64MultiArray, torque per joint in
  joint order) and, every tick and stamped with the joint state they come from, the terms of
  eq. 25 ``~/disturbance/{x_a,x_u1,x_u2,jdot_qdot,x_dd_predicted}``
  (geometry_msgs/Vector3Stamped, frame 'world'), ``~/ee_position``, ``~/ee_reference``
  (geometry_msgs/PointStamped), ``~/qp/cost`` (std_msgs/Float64, qp modes), and
  ``/diagnostics`` at ``diagnostics_period``;
* services ``~/start_triangle`` and ``~/reset`` (std_srvs/Trigger: the Fig. 5 triangle from
  the hold point; clear a latched fault).

Parameters: every field of :class:`uosc_ros.config.ControllerConfig` (read-only except
``mode``, which switches the law at run time), the :class:`SupervisorConfig` fields, and the
node's own (``staleness_period``, ``diagnostics_period``, ``publish_terms_every``,
``triangle_side``, ``triangle_duration``, ``executor``). A separate timer polls the
supervisor's staleness logic and keeps publishing the safe command while the input is stale.
"""

from __future__ import annotations

import dataclasses
import gc
import time
from typing import Any

import numpy as np
import rclpy
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PointStamped, Vector3Stamped
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, Float64MultiArray
from std_srvs.srv import Trigger

from uosc_ros.config import ControllerConfig, controller_config_from_mapping
from uosc_ros.errors import MalformedInputError
from uosc_ros.nodes.cdr import Float64ArrayEncoder, JointStateDecoder
from uosc_ros.nodes.realtime import DEFAULT_PRIORITY, make_loop_realtime, request_from_parameters
from uosc_ros.nodes.ros_util import (
    SidePublisher,
    command_qos,
    fault_mask_qos,
    make_executor,
    sensor_qos,
    spin_executor,
    time_to_seconds,
    trace_from_env,
)
from uosc_ros.reaction_worker import ReactionWorker
from uosc_ros.supervisor import Command, ControllerSupervisor, SupervisorConfig

NODE_NAME = 'uosc_controller'
DISTURBANCE_TERMS = ('x_a', 'x_u1', 'x_u2', 'jdot_qdot', 'x_dd_predicted')
NODE_DEFAULTS: dict[str, Any] = {
    'staleness_period': 0.01,  # [s] staleness poll (and safe-command) period
    'diagnostics_period': 0.5,  # [s] /diagnostics (~2 Hz)
    # publish each optional topic (eq. 25 terms, hand position and reference, QP cost)
    # every n-th tick, the topics spread over those n ticks (ros_util.SidePublisher)
    'publish_terms_every': 1,
    'triangle_side': 0.1,  # [m] Fig. 5 triangle
    'triangle_duration': 3.0,  # [s]
    # events (rclpy's experimental EventsExecutor, spun by spin_once: about half the CPU per
    # tick of the Python one; see uosc_ros.nodes.ros_util.spin_executor) | single
    'executor': 'events',
    # SCHED_FIFO priority of the thread that answers the joint states (DDS receive threads
    # one less), 0 = normal scheduling; CPU of those threads, -1 = any (uosc_ros.nodes.realtime)
    'realtime_priority': DEFAULT_PRIORITY,
    'realtime_cpu': -1,
}
_ARRAY_TYPES = {float: Parameter.Type.DOUBLE_ARRAY, str: Parameter.Type.STRING_ARRAY}


def _config_parameters() -> dict[str, tuple[Any, Parameter.Type | None]]:
    """Name → (default, static type for empty lists) of every ControllerConfig field."""
    defaults = ControllerConfig()
    out: dict[str, tuple[Any, Parameter.Type | None]] = {}
    for f in dataclasses.fields(ControllerConfig):
        if f.name == 'extra':
            continue
        value = getattr(defaults, f.name)
        if isinstance(value, tuple):
            kind = str if value and isinstance(value[0], str) else float
            out[f.name] = (list(value), _ARRAY_TYPES[kind])
        else:
            out[f.name] = (value, None)
    return out


def _set_vector(msg: Vector3Stamped, stamp: Time, v: np.ndarray) -> None:
    msg.header.stamp = stamp
    msg.vector.x, msg.vector.y, msg.vector.z = float(v[0]), float(v[1]), float(v[2])


def _set_point(msg: PointStamped, stamp: Time, p: np.ndarray) -> None:
    msg.header.stamp = stamp
    msg.point.x, msg.point.y, msg.point.z = float(p[0]), float(p[1]), float(p[2])


class ControllerNode(Node):
    """Answers every joint state with the supervised torque command and its eq. 25 terms."""

    def __init__(self) -> None:
        super().__init__(NODE_NAME)
        config = self._declare_controller_config()
        supervisor = SupervisorConfig(
            **{
                f.name: self._declare(f.name, f.default).value
                for f in dataclasses.fields(SupervisorConfig)
            }
        )
        own = {name: self._declare(name, value).value for name, value in NODE_DEFAULTS.items()}
        self.executor_kind = str(own['executor'])
        self.realtime = request_from_parameters(own['realtime_priority'], own['realtime_cpu'])
        self._terms_every = max(int(own['publish_terms_every']), 1)
        self._triangle = (float(own['triangle_side']), float(own['triangle_duration']))
        self.supervisor = ControllerSupervisor(config, supervisor)
        self.supervisor.warm_up()  # load the compiled kernels before the first joint state
        # dynamics_qp's fault reactions come from a worker process (a plan takes ~2 s),
        # started with the first dynamics_qp tick (at start, or on a switch to the mode).
        self._reactions: ReactionWorker | None = None
        self._ensure_reactions()
        self._tick = 0
        self._last_stamp = Time()
        # Preallocated messages; the 1 kHz topics in serialized form (uosc_ros.nodes.cdr).
        self._js_decoder = JointStateDecoder(self.supervisor.joints)
        self._cmd_encoder = Float64ArrayEncoder(len(self.supervisor.joints))
        self._vec_msgs = {name: Vector3Stamped() for name in DISTURBANCE_TERMS}
        for msg in self._vec_msgs.values():
            msg.header.frame_id = 'world'
        self._ee_msg, self._ref_msg = PointStamped(), PointStamped()
        self._ee_msg.header.frame_id = self._ref_msg.header.frame_id = 'world'
        self._cost_msg = Float64()
        # Optional per-tick timing trace (UOSC_TRACE_DIR, benchmarks/bench_e2e.py).
        self._trace = trace_from_env(
            NODE_NAME,
            {'stamp_ns': 0, 'rx_ns': 0, 'cmd_ns': 0, 'done_ns': 0},
            {'tau': len(config.joints)},
        )
        # Interfaces.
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
        self._cost_pub = self.create_publisher(Float64, '~/qp/cost', qos)
        self._diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        optional = {**self._vec_pubs, 'ee_position': self._ee_pub,
                    'ee_reference': self._ref_pub, 'cost': self._cost_pub}  # fmt: skip
        self._side = {
            name: SidePublisher(pub, every=self._terms_every, phase=i)
            for i, (name, pub) in enumerate(optional.items())
        }
        self.create_subscription(
            JointState, 'joint_states', self._on_joint_state, sensor_qos(), raw=True
        )
        self.create_subscription(
            Float64MultiArray, 'fault_mask', self._on_fault_mask, fault_mask_qos()
        )
        self.create_subscription(PointStamped, '~/target', self._on_target, 10)
        self.create_service(Trigger, '~/start_triangle', self._on_start_triangle)
        self.create_service(Trigger, '~/reset', self._on_reset)
        self.create_timer(float(own['staleness_period']), self._on_staleness_timer)
        self.create_timer(float(own['diagnostics_period']), self._publish_diagnostics)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        # Start-up made ~10⁵ long-lived objects (numba, pinocchio, scipy): move them out of
        # the collector's reach so that a full collection cannot stall a tick. Done before
        # announcing the node up, so the first state after "up" is answered at once.
        gc.collect()
        gc.freeze()
        self._up_time: float | None = time.monotonic()  # until the first joint state
        self.get_logger().info(
            f'controller up: mode={config.mode}, {len(config.joints)} joints, '
            f'stale after {supervisor.stale_ticks} ticks of {supervisor.tick_period} s'
        )

    # -- parameters ---------------------------------------------------------------------

    def _declare(self, name: str, default: Any, static: Parameter.Type | None = None) -> Any:
        read_only = name != 'mode'
        descriptor = ParameterDescriptor(read_only=read_only)
        if static is not None and not default:
            return self.declare_parameter(name, static, descriptor)
        return self.declare_parameter(name, default, descriptor)

    def _declare_controller_config(self) -> ControllerConfig:
        params = {}
        for name, (default, static) in _config_parameters().items():
            value = self._declare(name, default, static).value
            params[name] = [] if value is None else value
        return controller_config_from_mapping(params)

    def _ensure_reactions(self) -> None:
        core = self.supervisor.core
        if core.config.fault_plan and core.mode == 'dynamics_qp' and self._reactions is None:
            self._reactions = ReactionWorker(core.config)
            core.reaction_source = self._reactions

    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        for param in params:
            if param.name == 'mode':
                try:
                    self.supervisor.set_mode(str(param.value))
                except Exception as exc:  # unknown mode, or its QP solver cannot be built
                    return SetParametersResult(successful=False, reason=str(exc))
                self._ensure_reactions()
                self.get_logger().info(f'mode switched to {param.value}')
        return SetParametersResult(successful=True)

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
            self.get_logger().warn(f'rejected joint state: {exc}', throttle_duration_sec=1.0)
            return
        command = self.supervisor.on_joint_state(
            msg.name, msg.position, msg.velocity, msg.stamp_seconds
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

    def _publish_command(self, command: Command) -> None:
        self._cmd_pub.publish(self._cmd_encoder.encode(command.tau))

    def _publish_terms(self, command: Command, stamp: Time) -> None:
        """The eq. 25 terms, positions and QP cost of a tick, after its command.

        Each topic is a :class:`SidePublisher`: published every ``publish_terms_every``-th
        tick, the topics spread over those ticks, and only while it has subscribers.
        """
        out = command.output
        side = self._side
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
            cost = getattr(out.solution, 'cost', None)
            if side['cost'].due() and cost is not None and np.isfinite(cost):
                self._cost_msg.data = float(cost)
                side['cost'].publish(self._cost_msg)
        if side['x_dd_predicted'].due() and command.x_dd_predicted is not None:
            msg = self._vec_msgs['x_dd_predicted']
            _set_vector(msg, stamp, command.x_dd_predicted)
            side['x_dd_predicted'].publish(msg)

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

    def _on_target(self, msg: PointStamped) -> None:
        if msg.header.frame_id not in ('', 'world'):
            self.get_logger().warn(
                f'target must be in frame world, not {msg.header.frame_id!r}',
                throttle_duration_sec=1.0,
            )
            return
        p = msg.point
        if not self.supervisor.set_target([p.x, p.y, p.z]):
            self.get_logger().warn('rejected target (not finite)', throttle_duration_sec=1.0)

    def _on_start_triangle(self, request: Trigger.Request, response: Trigger.Response) -> Any:
        side, duration = self._triangle
        t_now = time_to_seconds(self._last_stamp)
        response.success = self.supervisor.start_triangle(t_now, side, duration)
        response.message = (
            f'triangle of {side} m over {duration} s from t={t_now:.3f} s'
            if response.success
            else 'no joint state yet'
        )
        return response

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Any:
        reason = self.supervisor.safe_reason
        response.success = True
        response.message = f'cleared {reason}' if self.supervisor.reset() else 'nothing latched'
        self.get_logger().info(response.message)
        return response

    def save_trace(self) -> None:
        """Write the timing trace if one is being recorded (at shutdown)."""
        if self._trace is not None:
            self._trace.save()

    # -- diagnostics --------------------------------------------------------------------

    def _publish_diagnostics(self) -> None:
        sup = self.supervisor
        stats = sup.statistics()
        reason = sup.safe_reason
        mask = sup.fault_mask
        status = DiagnosticStatus(name=f'{self.get_name()}: control loop', hardware_id='')
        if reason:
            status.level, status.message = DiagnosticStatus.ERROR, f'safe mode: {reason}'
        elif sup.status != 'ok' or np.any(mask):
            status.level, status.message = DiagnosticStatus.WARN, f'{sup.status}'
        else:
            status.level, status.message = DiagnosticStatus.OK, 'running'
        failed = [j for j, m in zip(sup.joints, mask, strict=True) if m]
        values = {
            'mode': sup.mode,
            'status': sup.status,
            'safe_mode_reason': reason,
            'fault_mask': str(mask.tolist()),
            'failed_joints': ','.join(failed),
            'actuated_joints': str(len(mask) - len(failed)),
            'rate_hz': f'{stats.rate:.1f}',
            'compute_p50_us': f'{stats.compute_p50 * 1e6:.1f}',
            'compute_p99_us': f'{stats.compute_p99 * 1e6:.1f}',
            'compute_max_us': f'{stats.compute_max * 1e6:.1f}',
            'ticks': str(stats.ticks),
            'executor': self.executor_kind,
        }
        core = sup.core
        if self._reactions is not None:
            ready = sum(s.tobytes() in self._reactions.ready for s in self._reactions.singles())
            values['fault_reactions_ready'] = f'{ready}/{len(sup.joints)}'
            alive = self._reactions.alive
            values['fault_reaction_worker'] = 'alive' if alive else 'dead'
            if not alive:
                self.get_logger().error(
                    'fault-reaction worker is dead: dynamics_qp reacts with the QP alone',
                    throttle_duration_sec=10.0,
                )
            values['fault_reaction_batches'] = str(self._reactions.batches)
            if self._reactions.last_miss:
                values['fault_reaction_miss'] = self._reactions.last_miss
        if (
            core.actuation.unactuated.any()
            and core.mode == 'dynamics_qp'
            and core.config.fault_plan
        ):
            chosen = 'plan' if core.choice is not None and core.choice.use_plan else 'QP'
            values['fault_reaction'] = 'pending' if core.reaction_pending else chosen
            values['fault_plan_tracked'] = str(core.plan is not None)
            if core.choice is not None:
                values['fault_reaction_rms_plan_mm'] = f'{1e3 * core.choice.rms_plan:.3f}'
                values['fault_reaction_rms_qp_mm'] = f'{1e3 * core.choice.rms_qp:.3f}'
        values.update({f'rejected.{k}': str(v) for k, v in sorted(stats.rejected.items())})
        status.values = [KeyValue(key=k, value=v) for k, v in values.items()]
        diag = DiagnosticArray(status=[status])
        diag.header.stamp = self.get_clock().now().to_msg()
        self._diag_pub.publish(diag)

    def destroy_node(self) -> None:
        if self._reactions is not None:
            self._reactions.close()
        super().destroy_node()


def main(args: list[str] | None = None) -> None:
    """Entry point of ``ros2 run uosc_ros controller``."""
    rclpy.init(args=args)
    node: ControllerNode | None = None
    try:
        node = ControllerNode()
        executor = make_executor(node.executor_kind)
        executor.add_node(node)
        make_loop_realtime(node.realtime, 'receive', node.get_logger().info)
        spin_executor(executor, node.context)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception:
        if rclpy.ok():  # a callback that was running when SIGINT shut the context down
            raise
    finally:
        if node is not None:
            node.save_trace()
            node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()
