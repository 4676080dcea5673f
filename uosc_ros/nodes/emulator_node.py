"""ROS 2 node ``arm_emulator``: the pybullet arm of ``uosc_ros.emulator`` behind ROS topics.

Interfaces (relative names, so namespaces and remapping work; ``~`` is ``/arm_emulator``):

* publishes ``joint_states`` (sensor_msgs/JointState, effort = the torque each drive
  reports for the last step: the applied motor torque, but while ``announce_faults`` is
  false a failed joint reports its saturated command, as a drive that failed silently
  would) every physics step, ``fault_mask`` (std_msgs/Float64MultiArray, 1.0 =
  un-actuated, transient local; all zero while ``announce_faults`` is false, as a drive
  that does not report) on change and periodically, ``/diagnostics`` (absolute,
  hardware_id: the URDF's robot name; watchdog brakes, fresh-command share, physics
  rate, overruns, rejected inputs; per failed joint ``failed_after_stamp.<joint>``, the
  stamp [s] of the last joint state before the failure took effect, exact in lockstep,
  possibly one step early in realtime), and in lockstep ``/clock`` (simulated time);
* subscribes ``effort_controller/commands`` (std_msgs/Float64MultiArray, one torque per
  joint in joint order) and ``~/external_force`` (geometry_msgs/WrenchStamped in frame
  ``world`` (or empty); any other frame is rejected, logged as an error and counted: force
  applied at the end effector until a zero wrench arrives);
* services ``~/fail/<joint>`` (std_srvs/SetBool: a failed joint applies
  ``failed_torque_fraction`` × its command, 0 = free swing) and ``~/restore_all``
  (std_srvs/Trigger).

The two 1 kHz topics are published and taken in serialized form
(:mod:`uosc_ros.nodes.cdr`: a preallocated JointState buffer of which only the stamp and the
floats change; commands read through a view of the received bytes); their types and QoS
are the ordinary ones, so any subscriber or publisher sees ordinary messages.

Parameters (:mod:`uosc_ros.nodes.emulator_params`): all described and read-only (the arm
is built at start). ``clock_mode``: ``realtime`` runs the physics at 1/dt on fixed
wall-clock deadlines in a dedicated thread (after an overrun it skips the missed deadlines
instead of bursting); ``lockstep`` runs exactly one physics step per valid command, inside
the command callback.
"""

from __future__ import annotations

import ctypes
import sys
import threading
import time
from functools import partial
from typing import Any

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import WrenchStamped
from rclpy.node import Node
from rclpy.qos import QoSProfile
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import SetBool, Trigger

from uosc_ros.config import ClockMode
from uosc_ros.emulator.arm import ArmEmulator
from uosc_ros.emulator.config import NODE_NAME
from uosc_ros.emulator.measurement import Measurement
from uosc_ros.errors import ConfigError, MalformedInputError
from uosc_ros.frozen_gc import freeze_startup_objects
from uosc_ros.nodes.cdr import Float64ArrayDecoder, JointStateEncoder
from uosc_ros.nodes.emulator_params import declare_emulator_parameters
from uosc_ros.nodes.realtime import (
    describe_all,
    make_loop_realtime,
    make_realtime,
    request_from_parameters,
)
from uosc_ros.nodes.ros_util import (
    array_to_float64_multiarray,
    command_qos,
    fault_mask_qos,
    make_executor,
    run_node,
    seconds_to_time,
    sensor_qos,
    trace_from_env,
)
from uosc_ros.resources import urdf_robot_name

RATE_WINDOW = 1.0  # [s] window of the measured physics rate
# [s] before a deadline: stop sleeping, poll with time.sleep(0) (releases the GIL). Off:
# with 1 ns timer slack a margin cost CPU per step and gained nothing (docs/performance.md);
# the poll still covers an early wake-up.
SPIN_MARGIN = 0.0
_PR_SET_TIMERSLACK = 29  # prctl(2) option


def _reduce_timer_slack() -> None:
    """Linux: 1 ns timer slack for the calling thread (the default 50 µs delays every
    sleep's wake-up by up to that much). Elsewhere, or if it fails, nothing changes."""
    if not sys.platform.startswith('linux'):
        return
    try:
        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_TIMERSLACK, 1, 0, 0, 0)
    except (OSError, AttributeError):
        pass


MAX_EXTERNAL_FORCE = 1e6  # [N] per axis; pybullet's state turns NaN near 1e308 N


def _detach(node: Node, subscription: Any) -> bool:
    """Take ``subscription`` out of what an executor sees of ``node`` (it stays the node's
    in the ROS graph, with its topic, type and QoS), so that its owner takes its messages
    itself; False (and nothing changed) where this rclpy keeps its subscriptions otherwise.
    The owner destroys it (:meth:`EmulatorNode.shutdown`)."""
    subscriptions = getattr(node, '_subscriptions', None)
    if not isinstance(subscriptions, list) or subscription not in subscriptions:
        return False
    if not hasattr(subscription.handle, 'take_message'):
        return False
    subscriptions.remove(subscription)
    return True


class EmulatorNode(Node):
    """Publishes the emulated arm's joint states and applies the torque commands it gets."""

    def __init__(self) -> None:
        super().__init__(NODE_NAME)
        config, settings, self.clock_mode, self.announce_faults = declare_emulator_parameters(self)
        self._lockstep = self.clock_mode is ClockMode.LOCKSTEP  # asked per command
        self.executor_kind = settings.executor
        try:
            self._realtime = request_from_parameters(
                settings.realtime_priority, settings.realtime_cpu
            )
        except ValueError as exc:
            raise ConfigError(str(exc)) from exc
        self.emulator = ArmEmulator(config)
        self.emulator.silent_drives = not self.announce_faults
        self.hardware_id = settings.hardware_id or urdf_robot_name(config.resolved_urdf())
        self._lock = threading.Lock()  # guards self.emulator and the counters below
        self._rejected = 0
        self._rejected_wrenches = 0
        self._last_wrench_rejection = ''
        self._overruns = 0
        self._skipped = 0
        self._steps_without_command = 0  # realtime steps that reused a command (soak)
        self._longest_stale_run = 0  # [steps] longest run of them since the last report
        self._last_command_wall = time.monotonic()
        self._rate = 0.0
        self._rate_mark = (time.monotonic(), 0)
        names = self.emulator.joint_names
        # Optional timing traces (UOSC_TRACE_DIR, benchmarks/bench_e2e.py): one row per
        # physics step (stamp of the state it published, commands received before it, fresh,
        # and the state itself: q, v, effort) and one per received command (receive time,
        # torque). The states let a test pair every consecutive step however many of them a
        # best-effort subscriber misses.
        self._n_commands = 0
        n = len(names)
        self._step_trace = trace_from_env(
            NODE_NAME + '_steps',
            {'stamp_ns': 0, 'pub_ns': 0, 'commands': 0, 'fresh': 0},
            {'q': n, 'v': n, 'effort': n},
        )
        self._cmd_trace = trace_from_env(
            NODE_NAME + '_commands', {'rx_ns': 0}, {'tau': len(names)}
        )
        self._js_encoder = JointStateEncoder(names)
        self._cmd_decoder = Float64ArrayDecoder(len(names))
        self._js_stamp_ns = 0  # stamp of the last published joint state [ns]
        # Per failed joint: the stamp [ns] of the last joint state before its failure took
        # effect (the failure applies from the next step), reported on /diagnostics.
        self._failed_after_ns: dict[str, int] = {}
        self._js_pub = self.create_publisher(JointState, 'joint_states', sensor_qos())
        self._mask_pub = self.create_publisher(Float64MultiArray, 'fault_mask', fault_mask_qos())
        self._diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self._clock_pub = (
            self.create_publisher(Clock, '/clock', QoSProfile(depth=1))
            if self.clock_mode is ClockMode.LOCKSTEP
            else None
        )
        self._cmd_sub = self.create_subscription(
            Float64MultiArray,
            'effort_controller/commands',
            self._on_command,
            command_qos(),
            raw=True,
        )
        # Realtime: the physics thread takes the newest command itself at each deadline, so
        # the executor thread never wakes at 1 kHz (no GIL hand-over, no callback dispatch).
        self._cmd_polled = self.clock_mode is ClockMode.REALTIME and _detach(self, self._cmd_sub)
        self.create_subscription(WrenchStamped, '~/external_force', self._on_wrench, 10)
        for name in names:
            self.create_service(SetBool, f'~/fail/{name}', partial(self._on_fail, name))
        self.create_service(Trigger, '~/restore_all', self._on_restore_all)
        self.create_timer(settings.fault_mask_period, self._publish_fault_mask)
        self.create_timer(settings.diagnostics_period, self._publish_diagnostics)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._idle_period = settings.idle_publish_period
        if self.clock_mode is ClockMode.LOCKSTEP:
            self.create_timer(self._idle_period, self._on_idle)
            self._publish_measurement(self.emulator.measure())
        else:
            freeze_startup_objects()  # out of the collector's reach (no stalled step)
            self._thread = threading.Thread(target=self._run_realtime, name='physics', daemon=True)
            self._thread.start()
        self._publish_fault_mask()
        self._up_time: float | None = time.monotonic()  # until the first command
        self.get_logger().info(
            f'arm emulator up: {len(names)} joints, dt={self.emulator.config.dt} s, '
            f'clock_mode={self.clock_mode}'
        )

    # -------------------------------------------------------------- physics
    def _run_realtime(self) -> None:
        """Physics at 1/dt on fixed deadlines of time.monotonic; skip missed deadlines.

        The thread sleeps until ``SPIN_MARGIN`` before the deadline with 1 ns timer slack,
        then polls with ``time.sleep(0)``, which releases the GIL on every pass, so the
        executor thread can take a command in the meantime.
        """
        _reduce_timer_slack()
        make_loop_realtime(self._realtime, 'physics', self.get_logger().info)
        period = self.emulator.config.dt
        monotonic, sleep = time.monotonic, time.sleep
        clock = self.get_clock()
        deadline = monotonic() + period
        while not self._stop.is_set():
            delay = deadline - monotonic()
            if delay > SPIN_MARGIN:
                sleep(delay - SPIN_MARGIN)
            while monotonic() < deadline:
                sleep(0.0)
            late = monotonic() - deadline
            if late > period:  # overrun: drop the deadlines already missed, do not burst
                missed = int(late // period)
                deadline += missed * period
                with self._lock:
                    self._overruns += 1
                    self._skipped += missed
            try:
                if self._cmd_polled:
                    self._take_commands()
            except Exception:  # the context is shutting down (SIGINT/SIGTERM): stop quietly
                if rclpy.ok(context=self.context):
                    raise
                break
            with self._lock:
                measurement = self.emulator.step()
                commands = self._n_commands
                self._steps_without_command += not measurement.fresh
                stale = self.emulator.stale_steps
                if stale > self._longest_stale_run:
                    self._longest_stale_run = stale
            try:
                stamp_ns = clock.now().nanoseconds
                self._publish_measurement(measurement, stamp_ns=stamp_ns)
            except Exception:  # the context is shutting down (SIGINT/SIGTERM): stop quietly
                if rclpy.ok(context=self.context):
                    raise
                break
            self._trace_step(stamp_ns, commands, measurement)
            deadline += period

    def _trace_step(self, stamp_ns: int, commands: int, measurement: Measurement) -> None:
        trace = self._step_trace
        if trace is not None:
            i = trace.next_row()
            if i >= 0:
                c = trace.columns
                c['stamp_ns'][i] = stamp_ns
                c['pub_ns'][i] = time.time_ns()
                c['commands'][i] = commands
                c['fresh'][i] = measurement.fresh
                c['q'][i] = measurement.q
                c['v'][i] = measurement.v
                c['effort'][i] = measurement.effort

    def _publish_measurement(self, measurement: Measurement, stamp_ns: int | None = None) -> None:
        """Publish the joint state, stamped ``stamp_ns`` [ns] or the simulated time."""
        if stamp_ns is None:
            stamp_ns = int(round(measurement.time * 1e9))
        self._js_stamp_ns = stamp_ns
        sec, nanosec = divmod(stamp_ns, 1_000_000_000)
        self._js_pub.publish(
            self._js_encoder.encode(sec, nanosec, measurement.q, measurement.v, measurement.effort)
        )
        if self._clock_pub is not None:
            self._clock_pub.publish(Clock(clock=seconds_to_time(measurement.time)))

    # ------------------------------------------------------------ callbacks
    def _on_command(self, raw: bytes) -> None:
        """Executor callback of a command (lockstep, or when it cannot be polled)."""
        self._apply_command(raw, time.time_ns())

    def _take_commands(self) -> None:
        """Physics thread, before a step: apply the commands that arrived since the last."""
        sub = self._cmd_sub
        while True:
            with sub.handle:
                taken = sub.handle.take_message(sub.msg_type, True)
            if taken is None:
                return
            raw, info = taken
            self._apply_command(raw, int(info.get('received_timestamp') or time.time_ns()))

    def _apply_command(self, raw: bytes, rx_ns: int) -> None:
        """A serialized Float64MultiArray, received at ``rx_ns`` (system clock): its data,
        checked by ``set_command`` (length, finiteness), is the next command; a buffer that
        does not parse is rejected too. In lockstep, one physics step follows."""
        if self._up_time is not None:  # once: how long discovery kept the commands away
            waited = time.monotonic() - self._up_time
            self._up_time = None
            self.get_logger().info(f'first command {1e3 * waited:.0f} ms after up')
        with self._lock:
            try:
                tau = self._cmd_decoder.decode(raw).data
                self.emulator.set_command(tau)
            except MalformedInputError as exc:
                self._rejected += 1
                rejected: MalformedInputError | None = exc
            else:
                rejected = None
                self._last_command_wall = time.monotonic()
                self._n_commands += 1
                commands = self._n_commands
                measurement = self.emulator.step() if self._lockstep else None
        if rejected is not None:
            self.get_logger().warn(f'rejected command: {rejected}', throttle_duration_sec=1.0)
            return
        trace = self._cmd_trace
        if trace is not None:
            i = trace.next_row()
            if i >= 0:
                trace.columns['rx_ns'][i] = rx_ns
                trace.columns['tau'][i] = tau
        if measurement is not None:
            self._publish_measurement(measurement)
            self._trace_step(self._js_stamp_ns, commands, measurement)

    def _on_idle(self) -> None:
        """Lockstep: republish the current state while no command arrives (late starters)."""
        if time.monotonic() - self._last_command_wall >= self._idle_period:
            with self._lock:
                measurement = self.emulator.measure()
            self._publish_measurement(measurement)

    def _on_wrench(self, msg: WrenchStamped) -> None:
        force = msg.wrench.force
        reason = ''
        if msg.header.frame_id not in ('', 'world'):
            reason = (
                f'external force in frame {msg.header.frame_id!r} rejected: it must be in '
                "'world' (no TF transform is done here)"
            )
        elif not all(abs(f) <= MAX_EXTERNAL_FORCE for f in (force.x, force.y, force.z)):
            reason = f'external force rejected: beyond ±{MAX_EXTERNAL_FORCE:g} N or not finite'
        else:
            try:
                with self._lock:
                    self.emulator.set_external_force([force.x, force.y, force.z])
            except MalformedInputError as exc:
                reason = f'external force rejected: {exc}'
        if reason:
            with self._lock:
                self._rejected_wrenches += 1
                self._last_wrench_rejection = reason
            self.get_logger().error(reason, throttle_duration_sec=1.0)

    def _on_fail(
        self, name: str, request: SetBool.Request, response: SetBool.Response
    ) -> SetBool.Response:
        with self._lock:
            changed = self.emulator.fail_joint(name, bool(request.data))
            if changed and request.data:
                self._failed_after_ns[name] = self._js_stamp_ns
            elif changed:
                self._failed_after_ns.pop(name, None)
        state = 'failed (un-actuated)' if request.data else 'actuated'
        response.success = True
        response.message = f'{name} {"now" if changed else "already"} {state}'
        if changed:
            self.get_logger().info(response.message)
            self._publish_fault_mask()
        return response

    def _on_restore_all(self, request: Trigger.Request, response: Trigger.Response) -> Any:
        with self._lock:
            restored = self.emulator.restore_all()
            self._failed_after_ns.clear()
        response.success = True
        response.message = f'restored {restored}' if restored else 'no joint was failed'
        if restored:
            self.get_logger().info(response.message)
            self._publish_fault_mask()
        return response

    # ----------------------------------------------------------- reporting
    def _publish_fault_mask(self) -> None:
        """The failed joints, or all zero when failures are not announced."""
        with self._lock:
            mask = self.emulator.fault_mask
        if not self.announce_faults:
            mask[:] = 0.0
        self._mask_pub.publish(array_to_float64_multiarray(mask))

    def _publish_diagnostics(self) -> None:
        now = time.monotonic()
        with self._lock:
            emu = self.emulator
            mark_time, mark_steps = self._rate_mark
            if now - mark_time >= RATE_WINDOW or self._rate == 0.0:
                self._rate = (emu.step_count - mark_steps) / max(now - mark_time, 1e-9)
                self._rate_mark = (now, emu.step_count)
            values = {
                'clock_mode': str(self.clock_mode),
                'brakes_engaged': str(emu.brakes_engaged),
                'stale_steps': str(emu.stale_steps),
                'fresh_share': f'{emu.fresh_share:.3f}',
                'physics_rate_hz': f'{self._rate:.1f}',
                'overruns': str(self._overruns),
                'skipped_steps': str(self._skipped),
                'rejected_commands': str(self._rejected),
                'rejected_wrenches': str(self._rejected_wrenches),
                'external_force': str(emu.external_force.tolist()),
                'steps': str(emu.step_count),
                'steps_without_command': str(self._steps_without_command),
                'longest_stale_run': str(self._longest_stale_run),  # since the last report
                'sim_time': f'{emu.time:.3f}',
                'fault_mask': str(emu.fault_mask.tolist()),
                'announce_faults': str(self.announce_faults),
                'failed_joints': ','.join(emu.failed_joints),
            }
            for joint, stamp_ns in self._failed_after_ns.items():
                values[f'failed_after_stamp.{joint}'] = f'{stamp_ns * 1e-9:.9f}'
            if self._last_wrench_rejection:
                values['last_wrench_rejection'] = self._last_wrench_rejection
            brakes, failed = emu.brakes_engaged, bool(emu.failed_joints)
            self._longest_stale_run = 0
        status = DiagnosticStatus(
            name=f'{self.get_fully_qualified_name()[1:]}: arm', hardware_id=self.hardware_id
        )
        status.level = DiagnosticStatus.WARN if brakes or failed else DiagnosticStatus.OK
        status.message = 'brakes engaged (no fresh command)' if brakes else 'running'
        if failed:
            status.message += f'; failed joints: {values["failed_joints"]}'
        status.values = [KeyValue(key=k, value=v) for k, v in values.items()]
        diag = DiagnosticArray(status=[status])
        diag.header.stamp = self.get_clock().now().to_msg()
        self._diag_pub.publish(diag)

    def make_executor_realtime(self) -> None:
        """Realtime mode: real-time scheduling for the calling (executor) thread, one
        priority below the physics thread. Lockstep has no deadlines, and a lockstep loop
        at real-time priority would take the CPUs from everything else: left as it is."""
        if self.clock_mode is ClockMode.REALTIME:
            grant = make_realtime(self._realtime.lower(), label='executor')
            self.get_logger().info(describe_all([grant]))

    def shutdown(self) -> None:
        """Stop the physics thread, write the timing traces if recorded, release pybullet."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        for trace in (self._step_trace, self._cmd_trace):
            if trace is not None:
                trace.save()
        if self._cmd_polled:
            self._cmd_sub.destroy()
        with self._lock:
            self.emulator.close()


def _start(node: EmulatorNode) -> Any:
    executor = make_executor(node.executor_kind)
    executor.add_node(node)
    freeze_startup_objects()  # (again, for lockstep, which has no physics thread)
    node.make_executor_realtime()
    return executor


def _close(node: EmulatorNode) -> None:
    node.shutdown()


def main(args: list[str] | None = None) -> None:
    """Entry point of ``ros2 run uosc_ros emulator``."""
    run_node(NODE_NAME, EmulatorNode, _start, _close, args)


if __name__ == '__main__':
    main()
