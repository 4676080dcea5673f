"""Live failure runs (not in CI): both nodes realtime, a joint failed through the service.

For each case (posture × joint) the emulator (realtime, 1 kHz wall clock, started at the
posture) and the controller (``--controller-args``, default none: the packaged defaults)
run as subprocesses on a private ROS domain. Once the controller commands (and, when it has
fault reactions, once they are all ready) and the arm has settled for ``--settle`` s, the
joint is failed through ``/arm_emulator/fail/<joint>``; ``--seconds`` of joint-state stamps
are recorded after the failure took effect. Printed per run:

- false latches: every joint on ``/uosc_controller/detected_fault_mask`` that the emulator
  did not fail (the issue's bar: none, ever);
- with ``--silent`` (``announce_faults:=false``) the delay from the last state before the
  failure (the emulator's ``failed_after_stamp``) to the detection time the controller
  reports, and whether the failed joint alone was latched;
- the hand's RMS and final distance [cm] from where it was at the failure (forward
  kinematics of the recorded positions, this script's own model); with ``--triangle T``
  the Fig. 5 triangle is started (``~/start_triangle``) after the settling and the joint
  fails T s into it (a failure while moving), and the distance is to the controller's
  reference at each state (``~/ee_reference``, the newest sample at or before it);
- the mask delay [ms]: from the failure's state to the first state the controller answered
  with exactly 0 N·m on the failed joint (its per-tick trace, ``UOSC_TRACE_DIR``): how late
  the controller knew, the offline grid's ``--announce-delay``.

    python benchmarks/live_failures.py [--postures q0,raised,wrist] [--joints all]
        [--silent] [--seconds 3] [--triangle 1.5] [--controller-args "-p mode:=osc"]
        [--record DIR] [--out runs.json]

With ``--record DIR`` the recorder node (``uosc_recorder``, its default topics) writes each
run to ``DIR/<posture>-<joint>.mcap``.

Exit status 1 if any run had a false latch (or, silent, missed the failed joint).
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import sys
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
if __package__ in (None, ''):  # run as a script from a source checkout
    sys.path.insert(0, str(REPO))

from live_false_alarms import start  # noqa: E402 (the same node launcher)

from uosc_ros.nodes.processes import claim_domain_id, stop_process_group  # noqa: E402

POSTURES: dict[str, tuple[float, ...]] = {  # tools/detection_runs.py's named postures
    'q0': (0.56, -0.2, 0.0, -1.0, 0.0, 0.0, 0.0),
    'panda': (0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.8),  # the recovery grid's Panda posture
    'panda-side': (0.8, -0.1, 0.3, -2.0, 0.4, 1.8, 0.0),
    'raised': (0.88, -0.8, -0.5, -1.5, 0.0, 0.0, 0.0),
    'wrist': (0.55, -0.6, -0.4, -1.0, -0.8, 0.5, 0.0),
    'wide': (0.95, -1.2, 0.0, -1.2, 0.5, 0.0, -0.5),
    'yawed': (0.25, -0.5, 0.6, -1.2, 0.6, -0.4, 0.5),
}


@dataclass
class LiveRun:
    """What one live failure gave (lengths in cm, times in ms)."""

    posture: str
    joint: str
    silent: bool
    false_latches: list[str]
    detected: list[str]
    delay_ms: float | None  # silent: detection time − last state before the failure
    mask_delay_ms: float | None  # first state answered with 0 on the joint − the failure's
    rms_cm: float
    final_cm: float
    peak_cm: float
    states: int  # joint states recorded over the window
    reaction: str  # the controller's fault_reaction diagnostics value at the end
    miss: str  # why no precomputed reaction was taken at the failure, if none was
    disagreements: str  # the controller's detection.disagreement value at the end
    triangle: float | None = None  # [s] into the triangle the joint failed (None: at rest)
    what_if: str = ''  # the controller's fault_reactions_what_if (taken / sent) at the end

    @property
    def lost(self) -> bool:
        return bool(self.false_latches) or (self.silent and self.joint not in self.detected)


def run_case(  # noqa: PLR0915 (one live run, read top to bottom)
    posture: str, joint: str, args: argparse.Namespace, logs: Path
) -> LiveRun:
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PointStamped
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray
    from std_srvs.srv import SetBool, Trigger

    from uosc_ros.experiments.robots import robot_description
    from uosc_ros.nodes.ros_util import fault_mask_qos

    robot = robot_description(args.robot)
    joints = list(robot.joints)
    q0 = POSTURES[posture]
    tag = f'{posture}-{joint}'
    emu_args = ['-p', f'initial_q:={list(q0)}', '-p', 'clock_mode:=realtime']
    ctl_args = shlex.split(args.controller_args)
    if args.robot != 'coman':
        which = [f'urdf:={robot.urdf()}', f'joints:={joints}']
        emu_args += ['-p', which[0], '-p', which[1], '-p', f'ee_link:={robot.hand_frame}']
        ctl_args += ['-p', which[0], '-p', which[1], '-p', f'ee_frame:={robot.hand_frame}']
    if args.silent:
        emu_args += ['-p', 'announce_faults:=false']
    traces = logs / f'{tag}-trace'
    os.environ['UOSC_TRACE_DIR'] = str(traces)  # the controller's per-tick trace
    procs = []
    if args.record is not None:  # first: the recorder hears the whole run
        args.record.mkdir(parents=True, exist_ok=True)
        mcap = args.record / f'{tag}{"" if args.triangle is None else "-triangle"}.mcap'
        mcap.unlink(missing_ok=True)  # the recorder never overwrites
        recorder = ['-p', f'output:={mcap}']
        procs.append(
            start('uosc_ros.nodes.recorder_node', logs / f'{tag}-recorder.log', *recorder)
        )
    procs += [
        start('uosc_ros.nodes.emulator_node', logs / f'{tag}-emulator.log', *emu_args),
        start('uosc_ros.nodes.controller_node', logs / f'{tag}-controller.log', *ctl_args),
    ]
    os.environ.pop('UOSC_TRACE_DIR')
    node = rclpy.create_node('live_failure_probe')
    deep = QoSProfile(depth=1000, reliability=ReliabilityPolicy.BEST_EFFORT)
    js: list[tuple[int, np.ndarray, np.ndarray]] = []  # stamp [ns], q, effort
    detected: set[int] = set()
    loop: dict[str, str] = {}
    arm: dict[str, str] = {}

    refs: list[tuple[int, np.ndarray]] = []  # stamp [ns], the controller's hand reference

    def on_ref(m: PointStamped) -> None:
        stamp = int(m.header.stamp.sec) * 1_000_000_000 + int(m.header.stamp.nanosec)
        refs.append((stamp, np.array([m.point.x, m.point.y, m.point.z])))

    def on_js(m: JointState) -> None:
        stamp = int(m.header.stamp.sec) * 1_000_000_000 + int(m.header.stamp.nanosec)
        js.append((stamp, np.array(m.position), np.array(m.effort)))

    def on_detected(m: Float64MultiArray) -> None:
        detected.update(i for i, x in enumerate(m.data) if x)

    def on_diag(m: DiagnosticArray) -> None:
        for status in m.status:
            values = {kv.key: kv.value for kv in status.values}
            if status.name.startswith('uosc_controller'):
                loop.clear()
                loop.update(values)
            elif status.name.startswith('arm_emulator'):
                arm.update(values)

    node.create_subscription(JointState, '/joint_states', on_js, deep)
    node.create_subscription(
        Float64MultiArray, '/uosc_controller/detected_fault_mask', on_detected, fault_mask_qos()
    )
    node.create_subscription(DiagnosticArray, '/diagnostics', on_diag, 10)
    node.create_subscription(PointStamped, '/uosc_controller/ee_reference', on_ref, deep)
    fail = node.create_client(SetBool, f'/arm_emulator/fail/{joint}')
    k = joints.index(joint)
    try:

        def ready() -> bool:
            if not loop.get('rate_hz'):
                return False
            text = loop.get('fault_reactions_ready', '')
            if '/' in text:
                done, total = text.split('/')
                return done == total
            return True

        deadline = time.monotonic() + args.ready_timeout
        while not ready() and time.monotonic() < deadline:
            rclpy.spin_once(node, timeout_sec=0.05)
        if not ready():
            raise RuntimeError(f'{tag}: controller not ready: {loop}')
        settle = time.monotonic() + args.settle
        while time.monotonic() < settle:
            rclpy.spin_once(node, timeout_sec=0.05)
        if not fail.wait_for_service(timeout_sec=30.0):
            raise RuntimeError(f'{tag}: no fail service')
        if args.triangle is not None:
            start_triangle = node.create_client(Trigger, '/uosc_controller/start_triangle')
            if not start_triangle.wait_for_service(timeout_sec=30.0):
                raise RuntimeError(f'{tag}: no start_triangle service')
            started = start_triangle.call_async(Trigger.Request())
            rclpy.spin_until_future_complete(node, started, timeout_sec=30.0)
            answer = started.result()
            if answer is None or not answer.success:
                raise RuntimeError(f'{tag}: the triangle did not start: {answer}')
            moving = time.monotonic() + args.triangle
            while time.monotonic() < moving:
                rclpy.spin_once(node, timeout_sec=0.01)
        future = fail.call_async(SetBool.Request(data=True))
        rclpy.spin_until_future_complete(node, future, timeout_sec=30.0)
        key = f'failed_after_stamp.{joint}'
        deadline = time.monotonic() + 30.0
        while key not in arm and time.monotonic() < deadline:
            rclpy.spin_once(node, timeout_sec=0.05)
        t_fail = round(float(arm[key]) * 1e9)
        deadline = time.monotonic() + args.seconds * 20 + 30.0
        while (not js or js[-1][0] - t_fail < args.seconds * 1e9) and time.monotonic() < deadline:
            rclpy.spin_once(node, timeout_sec=0.01)
        end = time.monotonic() + 1.2  # one more diagnostics period
        while time.monotonic() < end:
            rclpy.spin_once(node, timeout_sec=0.05)
    finally:
        for proc in procs:
            stop_process_group(proc)
        node.destroy_node()
    model = robot.model()
    rows = sorted({row[0]: row for row in js}.values(), key=lambda row: row[0])
    before = [row for row in rows if row[0] <= t_fail]
    after = [row for row in rows if t_fail < row[0] <= t_fail + args.seconds * 1e9]
    hold = model.ee_position(before[-1][1])
    if args.triangle is None:
        err = np.array([np.linalg.norm(model.ee_position(row[1]) - hold) for row in after])
    else:  # the reference the controller had at each state
        ref_stamps = np.array([r[0] for r in refs])
        newest = np.clip(np.searchsorted(ref_stamps, [row[0] for row in after], 'right') - 1,
                         0, len(refs) - 1)  # fmt: skip
        err = np.array([np.linalg.norm(model.ee_position(row[1]) - refs[i][1])
                        for row, i in zip(after, newest, strict=True)])  # fmt: skip
    detected_names = [joints[i] for i in sorted(detected)]
    mask_delay = None
    trace_file = traces / 'uosc_controller.npz'
    if trace_file.is_file():
        trace = np.load(trace_file)
        stamps, tau = trace['stamp_ns'], trace['tau']
        zero = np.flatnonzero((stamps > t_fail) & (tau[:, k] == 0.0))
        if zero.size:
            mask_delay = 1e-6 * float(stamps[zero[0]] - t_fail)
    delay = None
    if args.silent and loop.get('detection.joint') == joint:
        delay = 1e3 * (float(loop['detection.time_s']) - t_fail * 1e-9)
    return LiveRun(
        posture=posture,
        joint=joint,
        silent=args.silent,
        false_latches=[joints[i] for i in sorted(detected) if i != k],
        detected=detected_names,
        delay_ms=delay,
        mask_delay_ms=mask_delay,
        rms_cm=100 * float(np.sqrt(np.mean(err**2))),
        final_cm=100 * float(err[-1]),
        peak_cm=100 * float(err.max()),
        states=len(after),
        reaction=loop.get('fault_reaction', ''),
        miss=loop.get('fault_reaction_miss', ''),
        disagreements=loop.get('detection.disagreement', ''),
        triangle=args.triangle,
        what_if=loop.get('fault_reactions_what_if', ''),
    )


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--postures', default='q0,raised,wrist')
    parser.add_argument('--joints', default='all', help='comma-separated names, or all')
    parser.add_argument('--silent', action='store_true', help='announce_faults:=false')
    parser.add_argument('--robot', default='coman', help='coman or panda (experiments/robots.py)')
    parser.add_argument('--seconds', type=float, default=3.0, help='recorded after the failure')
    parser.add_argument('--settle', type=float, default=1.5, help='[s] held before the failure')
    parser.add_argument(
        '--triangle', type=float, default=None, metavar='T',
        help='[s] start the Fig. 5 triangle and fail the joint T s into it',
    )  # fmt: skip
    parser.add_argument('--controller-args', default='', help='ROS args of the controller')
    parser.add_argument('--ready-timeout', type=float, default=400.0)
    parser.add_argument('--out', type=Path, default=None, help='JSON of every run')
    parser.add_argument('--record', type=Path, default=None, help='MCAP of each run in this dir')
    args = parser.parse_args()
    os.environ.setdefault('ROS_DOMAIN_ID', str(claim_domain_id()))
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    import rclpy

    from uosc_ros.experiments.robots import robot_description

    every = list(robot_description(args.robot).joints)
    joints = every if args.joints == 'all' else args.joints.split(',')
    logs = Path(tempfile.mkdtemp(prefix='uosc-live-failures-'))
    runs: list[LiveRun] = []
    rclpy.init()
    try:
        for posture in args.postures.split(','):
            for joint in joints:
                run = run_case(posture, joint, args, logs)
                runs.append(run)
                delay = '' if run.delay_ms is None else f' delay {run.delay_ms:.1f} ms'
                if run.mask_delay_ms is not None:
                    delay += f' mask {run.mask_delay_ms:.0f} ms late'
                print(f'{posture:7s} {joint:14s} false latches {run.false_latches or "none"}'
                      f'{delay}; hand RMS {run.rms_cm:.2f} cm, final {run.final_cm:.2f} cm, '
                      f'peak {run.peak_cm:.2f} cm; {run.states} states; reaction '
                      f'{run.reaction or "-"} {run.miss}'
                      f'{"; what-if plans " + run.what_if if run.what_if else ""}',
                      flush=True)  # fmt: skip
                if args.out is not None:  # after every run: an interrupted set keeps its runs
                    args.out.write_text(json.dumps([asdict(r) for r in runs], indent=1))
    finally:
        rclpy.try_shutdown()
    lost = [r for r in runs if r.lost]
    falses = sum(bool(r.false_latches) for r in runs)
    print(
        f'{len(runs)} runs ({args.controller_args or "defaults"}'
        f'{", silent" if args.silent else ""}): {falses} with false latches; logs in {logs}'
    )
    if args.silent:
        delays = [r.delay_ms for r in runs if r.delay_ms is not None]
        if delays:
            print(f'detection delay p50 {np.percentile(delays, 50):.1f} ms, p99 '
                  f'{np.percentile(delays, 99):.1f} ms over {len(delays)} runs')  # fmt: skip
    masks = [r.mask_delay_ms for r in runs if r.mask_delay_ms is not None]
    if masks:
        print(f'mask delay (failure -> the controller answering with 0 on the joint) p50 '
              f'{np.percentile(masks, 50):.0f} ms, max {max(masks):.0f} ms over '
              f'{len(masks)} runs')  # fmt: skip
    return 1 if lost else 0


if __name__ == '__main__':
    sys.exit(main())
