"""Live false-alarm run of the failure detector (not in CI): both nodes, no failure, pushes.

The emulator (realtime, 1 kHz wall clock) and the controller (``fault_source`` both, the
default) run as subprocesses on a private ROS domain. No joint fails; pushes act at the
hand at random times through ``/arm_emulator/external_force`` (gaps U(0.3, 2.5) s, lengths
U(0.05, 0.5) s, magnitudes U(2, ``--max-force``) N, directions uniform on the sphere), the
Fig. 5 triangle is started every ``--triangle-period`` s, and the mode alternates between
osc and dynamics_qp every ``--mode-period`` s (a parameter change). Every joint that
appears on ``/uosc_controller/detected_fault_mask`` is a false alarm.

Printed: minutes run, pushes (count, largest force), triangles, mode switches, false alarms
(detected joints, with the time of the first), the controller's loop rate and the
residual patterns it reported last.

    python benchmarks/live_false_alarms.py [--minutes 2] [--seed 0] [--max-force 30]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
if __package__ in (None, ''):  # run as a script from a source checkout
    sys.path.insert(0, str(REPO))

from uosc_ros.nodes.processes import (  # noqa: E402
    claim_domain_id,
    domain_lock_fds,
    stop_process_group,
)


def start(module: str, log: Path, *ros_args: str) -> subprocess.Popen[bytes]:
    """``python -m module --ros-args ...`` in its own process group, output to ``log``."""
    env = dict(os.environ, PYTHONUNBUFFERED='1')
    env['PYTHONPATH'] = str(REPO) + os.pathsep + env.get('PYTHONPATH', '')
    args = [sys.executable, '-m', module, '--ros-args', *ros_args]
    return subprocess.Popen(
        args, stdout=log.open('wb'), stderr=subprocess.STDOUT, env=env, start_new_session=True,
        pass_fds=domain_lock_fds(),
    )  # fmt: skip


def pushes(duration: float, seed: int, max_force: float) -> list[tuple[float, float, np.ndarray]]:
    """(start [s], end [s], force [N]) of random pushes over ``duration`` seconds."""
    rng = np.random.default_rng(seed)
    out: list[tuple[float, float, np.ndarray]] = []
    t = 5.0
    while True:
        t += rng.uniform(0.3, 2.5)
        length = rng.uniform(0.05, 0.5)
        if t + length > duration:
            return out
        direction = rng.normal(size=3)
        force = rng.uniform(2.0, max_force) * direction / np.linalg.norm(direction)
        out.append((t, t + length, force))
        t += length


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--minutes', type=float, default=2.0)
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--max-force', type=float, default=30.0)
    parser.add_argument('--triangle-period', type=float, default=10.0)
    parser.add_argument('--mode-period', type=float, default=30.0)
    args = parser.parse_args()
    os.environ.setdefault('ROS_DOMAIN_ID', str(claim_domain_id()))
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'

    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import WrenchStamped
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters
    from std_msgs.msg import Float64MultiArray
    from std_srvs.srv import Trigger

    from uosc_ros.config import COMAN_JOINTS
    from uosc_ros.nodes.ros_util import fault_mask_qos

    logs = Path(tempfile.mkdtemp(prefix='uosc-false-alarms-'))
    procs = [
        start('uosc_ros.nodes.emulator_node', logs / 'emulator.log'),
        start('uosc_ros.nodes.controller_node', logs / 'controller.log'),
    ]
    rclpy.init()
    node = rclpy.create_node('false_alarm_probe')
    detected: list[tuple[float, list[float]]] = []
    diag: dict[str, str] = {}

    def on_diag(m: DiagnosticArray) -> None:
        for status in m.status:
            if status.name.startswith('uosc_controller'):
                diag.clear()
                diag.update({kv.key: kv.value for kv in status.values})

    def on_detected(m: Float64MultiArray) -> None:
        detected.append((time.monotonic(), list(m.data)))

    node.create_subscription(
        Float64MultiArray, '/uosc_controller/detected_fault_mask', on_detected, fault_mask_qos()
    )
    node.create_subscription(DiagnosticArray, '/diagnostics', on_diag, 10)
    wrench = node.create_publisher(WrenchStamped, '/arm_emulator/external_force', 10)
    triangle = node.create_client(Trigger, '/uosc_controller/start_triangle')
    params = node.create_client(SetParameters, '/uosc_controller/set_parameters')
    duration = 60.0 * args.minutes
    plan = pushes(duration, args.seed, args.max_force)
    triangles = switches = 0
    try:
        start_wait = time.monotonic()
        while not diag.get('rate_hz') and time.monotonic() - start_wait < 120.0:
            rclpy.spin_once(node, timeout_sec=0.1)
        t0 = time.monotonic()
        next_push, pushing = 0, False
        next_triangle, next_switch, mode = args.triangle_period, args.mode_period, 'osc'
        while (now := time.monotonic() - t0) < duration:
            rclpy.spin_once(node, timeout_sec=0.005)
            msg = WrenchStamped()
            msg.header.frame_id = 'world'
            if not pushing and next_push < len(plan) and now >= plan[next_push][0]:
                f = plan[next_push][2]
                msg.wrench.force.x, msg.wrench.force.y, msg.wrench.force.z = map(float, f)
                wrench.publish(msg)
                pushing = True
            elif pushing and now >= plan[next_push][1]:
                wrench.publish(msg)  # zero wrench: the push ends
                pushing, next_push = False, next_push + 1
            if now >= next_triangle:
                triangle.call_async(Trigger.Request())
                triangles, next_triangle = triangles + 1, next_triangle + args.triangle_period
            if now >= next_switch:
                mode = 'dynamics_qp' if mode == 'osc' else 'osc'
                value = ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=mode)
                params.call_async(
                    SetParameters.Request(parameters=[Parameter(name='mode', value=value)])
                )
                switches, next_switch = switches + 1, next_switch + args.mode_period
        wrench.publish(WrenchStamped())
    finally:
        for proc in procs:
            stop_process_group(proc)
        node.destroy_node()
        rclpy.try_shutdown()
    alarms = [(t - t0, m) for t, m in detected if any(m)]
    joints = sorted({COMAN_JOINTS[i] for _, m in alarms for i, x in enumerate(m) if x})
    largest = max((float(np.linalg.norm(p[2])) for p in plan), default=0.0)
    print(f'{args.minutes:.1f} min live, seed {args.seed}: {len(plan)} pushes (largest '
          f'{largest:.1f} N), {triangles} triangles, {switches} mode switches')  # fmt: skip
    print(f'false alarms: {len(joints)} joints {joints}'
          + (f', first at {alarms[0][0]:.1f} s' if alarms else ''))  # fmt: skip
    print(f'controller: rate {diag.get("rate_hz")} Hz, compute p50 '
          f'{diag.get("compute_p50_us")} us, p99 {diag.get("compute_p99_us")} us, last '
          f'pattern {diag.get("detection.residual_pattern")}, mode {diag.get("mode")}; logs '
          f'in {logs}')  # fmt: skip
    return 1 if alarms else 0


if __name__ == '__main__':
    sys.exit(main())
