"""The floor under the end-to-end latency: a DDS round trip between two Python processes.

Process A publishes a 7-joint ``sensor_msgs/JointState`` every 1 ms (wall-clock deadlines,
as the emulator's realtime mode) on the nodes' joint-state QoS; process B answers each one
at once with a ``std_msgs/Float64MultiArray`` of 7 values on the command QoS, from the same
executor the controller node uses (``uosc_ros.nodes.ros_util``), doing nothing else. A
records when each answer arrives. This is the end-to-end loop of ``bench_e2e.py`` with the
physics and the controller taken out: no controller can answer faster than this.

    python benchmarks/bench_dds_floor.py [--seconds 20] [--executor events|single]

``benchmarks/bench_e2e.py`` runs it too (:func:`run_floor`), beside the nodes' loop.

Prints the round-trip time p50/p99/max [µs], the share of answers received within 1 ms
(before the next state), and the CPU of each process.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parents[1]
if __package__ in (None, ''):  # run as a script from a source checkout
    sys.path.insert(0, str(REPO))

PERIOD_NS = 1_000_000  # [ns] 1 kHz


def echo(executor_kind: str, seconds: float) -> None:
    """Process B: answer every joint state with a command, in its callback."""
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    from uosc_ros.nodes.ros_util import command_qos, make_executor, sensor_qos

    rclpy.init()
    node = rclpy.create_node('dds_floor_echo')
    pub = node.create_publisher(Float64MultiArray, 'floor_command', command_qos())
    out = Float64MultiArray()

    def on_state(msg: JointState) -> None:
        out.data = list(msg.position)  # the stamp travels in the header: echo positions
        pub.publish(out)

    node.create_subscription(JointState, 'floor_state', on_state, sensor_qos())
    executor = make_executor(executor_kind)
    executor.add_node(node)
    end = time.monotonic() + seconds
    try:
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.1)
    except ExternalShutdownException:  # SIGTERM from the main process
        return
    rclpy.try_shutdown()


def run_floor(seconds: float, executor_kind: str = 'events') -> dict[str, Any]:
    """Run the floor for ``seconds`` and return its figures (round trips in µs, shares)."""
    import threading

    import psutil
    import rclpy
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    from uosc_ros.nodes.processes import claim_domain_id
    from uosc_ros.nodes.ros_util import command_qos, make_executor, sensor_qos

    env = dict(os.environ)
    env.setdefault('ROS_DOMAIN_ID', str(claim_domain_id()))
    env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    env['PYTHONPATH'] = str(REPO) + os.pathsep + env.get('PYTHONPATH', '')
    os.environ.update({k: env[k] for k in ('ROS_DOMAIN_ID', 'ROS_AUTOMATIC_DISCOVERY_RANGE')})
    child = subprocess.Popen(
        [sys.executable, __file__, '--role', 'echo', '--executor', executor_kind,
         '--seconds', str(seconds)],
        env=env,
    )  # fmt: skip
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node('dds_floor_main', context=context)
    pub = node.create_publisher(JointState, 'floor_state', sensor_qos())
    n = int(seconds * 1000)
    sent = np.zeros(n, dtype=np.int64)
    got = np.zeros(n, dtype=np.int64)

    def on_command(msg: Float64MultiArray) -> None:
        i = int(msg.data[0])
        if 0 <= i < n and got[i] == 0:
            got[i] = time.time_ns()

    node.create_subscription(Float64MultiArray, 'floor_command', on_command, command_qos())
    executor = make_executor(executor_kind, context=context)
    executor.add_node(node)
    stop = threading.Event()

    def spin() -> None:
        while not stop.is_set():
            executor.spin_once(timeout_sec=0.05)

    spinner = threading.Thread(target=spin, daemon=True)
    spinner.start()
    try:
        t_wait = time.monotonic()
        while pub.get_subscription_count() == 0 or node.count_publishers('floor_command') == 0:
            if time.monotonic() - t_wait > 30.0:
                raise RuntimeError('the echo process was not discovered in 30 s')
            time.sleep(0.05)
        time.sleep(1.0)  # let the echo's executor settle
        msg = JointState()
        msg.name = [f'j{i}' for i in range(7)]
        msg.velocity = [0.0] * 7
        cpu_child = psutil.Process(child.pid)
        cpu_self = psutil.Process()
        load = os.getloadavg()
        c0 = cpu_child.cpu_times()
        s0 = cpu_self.cpu_times()
        start = time.monotonic_ns() + PERIOD_NS
        for i in range(n):
            deadline = start + i * PERIOD_NS
            while (now := time.monotonic_ns()) < deadline:
                if deadline - now > 200_000:
                    time.sleep((deadline - now - 150_000) * 1e-9)
            msg.position = [float(i)] + [0.0] * 6
            sent[i] = time.time_ns()
            pub.publish(msg)
        time.sleep(0.2)
        c1 = cpu_child.cpu_times()
        s1 = cpu_self.cpu_times()
    finally:
        stop.set()
        spinner.join(timeout=1.0)
        child.terminate()
        child.wait(timeout=10)
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)
    ok = got > 0
    rtt = (got[ok] - sent[ok]) * 1e-3
    return {
        'seconds': seconds,
        'executor': executor_kind,
        'load': load,
        'received_share': float(ok.mean()),
        'rtt_p50_us': float(np.median(rtt)) if rtt.size else float('nan'),
        'rtt_p99_us': float(np.percentile(rtt, 99)) if rtt.size else float('nan'),
        'rtt_max_us': float(rtt.max()) if rtt.size else float('nan'),
        'within_1ms_share': float(np.mean(rtt < 1000) * ok.mean()) if rtt.size else 0.0,
        'over_700us_share': float(np.mean(rtt > 700)) if rtt.size else float('nan'),
        'cpu_publisher': (sum(s1[:2]) - sum(s0[:2])) / seconds,
        'cpu_echo': (sum(c1[:2]) - sum(c0[:2])) / seconds,
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--seconds', type=float, default=20.0)
    parser.add_argument('--executor', default='events', choices=['events', 'single'])
    parser.add_argument('--role', default='main', help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.role == 'echo':
        echo(args.executor, args.seconds + 10.0)
        return 0
    f = run_floor(args.seconds, args.executor)
    print(f'{int(args.seconds * 1000)} states at 1 kHz for {args.seconds:.0f} s, executor '
          f'{args.executor}, load {f["load"][0]:.2f}')  # fmt: skip
    print('\n| figure | value |\n| --- | --- |')
    print(f'| answers received | {100 * f["received_share"]:.2f} % |')
    print(
        f'| round trip p50 / p99 / max [µs] | {f["rtt_p50_us"]:.0f} / '
        f'{f["rtt_p99_us"]:.0f} / {f["rtt_max_us"]:.0f} |'
    )
    print(
        f'| answered within 1 ms (before the next state) | {100 * f["within_1ms_share"]:.2f} % |'
    )
    print(f'| round trips > 700 µs | {100 * f["over_700us_share"]:.2f} % |')
    print(
        f'| CPU, publisher / echo [% of one core] | {100 * f["cpu_publisher"]:.0f} / '
        f'{100 * f["cpu_echo"]:.0f} |'
    )
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
