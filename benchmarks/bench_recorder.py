"""CPU of the MCAP recorder per recorded message, and what it writes.

Starts ``uosc_ros.nodes.recorder_node`` on a domain of its own, publishes ``--messages``
messages from this process at ``--rate`` Hz (JointState of the 7-joint arm and the five
Vector3Stamped eq. 25 terms, round robin: the mix of a controller run), waits until the file
holds them all, and prints the recorder's CPU time (user + system) per message, the file
size per message and how many were recorded. The recorder's cost beside the real nodes is
``benchmarks/bench_e2e.py --record`` (run it with and without ``--record``).

    python benchmarks/bench_recorder.py [--messages 30000] [--rate 6000]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import psutil

REPO = Path(__file__).resolve().parents[1]
if __package__ in (None, ''):
    sys.path.insert(0, str(REPO))

from uosc_ros.nodes.processes import claim_domain_id  # noqa: E402

TOPICS = ['/joint_states'] + [
    f'/uosc_controller/disturbance/{n}'
    for n in ('x_a', 'x_u1', 'x_u2', 'jdot_qdot', 'x_dd_predicted')
]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--messages', type=int, default=30_000)
    parser.add_argument('--rate', type=float, default=6000.0, help='[Hz] all topics together')
    parser.add_argument('--recorder-args', default='', help="e.g. '-p compression:=none'")
    args = parser.parse_args(argv)
    os.environ['ROS_DOMAIN_ID'] = str(claim_domain_id())
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    import rclpy
    from geometry_msgs.msg import Vector3Stamped
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState

    from uosc_ros.config import COMAN_JOINTS
    from uosc_ros.nodes.processes import stop_process_group
    from uosc_ros.recording.mcap_read import read_messages

    sys.path.insert(0, str(REPO / 'test'))
    from rosproc import start_node  # type: ignore[import-not-found]

    with tempfile.TemporaryDirectory(prefix='bench_recorder_') as tmp:
        out = Path(tmp) / 'bench.mcap'
        topics = "topics:=['/joint_states', '/uosc_controller/disturbance/*']"
        extra = args.recorder_args.split()
        proc = start_node(
            'uosc_ros.nodes.recorder_node',
            '-p',
            f'output:={out}',
            '-p',
            topics,
            *extra,
            log=Path(tmp) / 'recorder.log',
        )
        rclpy.init()
        node = rclpy.create_node('bench_recorder')
        qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        pubs = [
            node.create_publisher(JointState if t == '/joint_states' else Vector3Stamped, t, qos)
            for t in TOPICS
        ]
        try:
            deadline = time.monotonic() + 60.0
            while time.monotonic() < deadline:
                infos = node.get_subscriptions_info_by_topic(TOPICS[-1])
                if any(i.node_name == 'uosc_recorder' for i in infos):
                    break
                time.sleep(0.1)
            time.sleep(1.0)  # (the other topics)
            recorder = psutil.Process(proc.pid)
            cpu0 = sum(recorder.cpu_times()[:2])
            js = JointState(name=list(COMAN_JOINTS), position=[0.1] * 7, velocity=[0.0] * 7)
            js.effort = [1.0] * 7
            vec = Vector3Stamped()
            period = 1.0 / args.rate
            start = time.perf_counter()
            for i in range(args.messages):
                k = i % len(pubs)
                msg = js if k == 0 else vec
                msg.header.stamp.nanosec = i
                pubs[k].publish(msg)
                while time.perf_counter() < start + (i + 1) * period:
                    pass
            sent_s = time.perf_counter() - start
            deadline = time.monotonic() + 60.0
            count = 0
            while time.monotonic() < deadline:
                count = len(read_messages(out, decode=False).messages) if out.exists() else 0
                if count >= args.messages:
                    break
                time.sleep(0.5)
            cpu = sum(recorder.cpu_times()[:2]) - cpu0
        finally:
            stop_process_group(proc, 20.0)
            node.destroy_node()
            rclpy.try_shutdown()
        size = out.stat().st_size
        load = ', '.join(f'{x:.2f}' for x in os.getloadavg())
        print(
            f'{args.messages} messages at {args.messages / sent_s:.0f} Hz (load {load}): '
            f'{count} recorded; recorder CPU {1e6 * cpu / max(count, 1):.1f} µs per message '
            f'({100 * cpu / sent_s:.0f} % of a core while publishing); '
            f'file {size / max(count, 1):.0f} B per message'
        )
    return 0


if __name__ == '__main__':
    sys.exit(main())
