"""One more process on the loop's topics, as ``ros2 topic echo`` or a recorder adds it.

Subscribes ``/joint_states`` and ``/effort_controller/commands`` with typed messages (each
one deserialized into Python, as ``ros2 topic echo`` does) on QoS compatible with the
publishers (best effort for the states, reliable for the commands, depth 10), until SIGINT
or SIGTERM; then prints one JSON line with the messages received per topic and the seconds
it listened. With ``--side`` it also subscribes to the controller's optional topics (the
eq. 25 terms, the hand position and reference, the QP cost), counted as ``side``.

    python benchmarks/listener.py [--side]     (bench_e2e.py --listener [--listen-side])
"""

from __future__ import annotations

import json
import signal
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
if __package__ in (None, ''):  # run as a script from a source checkout
    sys.path.insert(0, str(REPO))


def main() -> int:
    import rclpy
    from geometry_msgs.msg import PointStamped, Vector3Stamped
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64, Float64MultiArray

    side = '--side' in sys.argv[1:]
    rclpy.init(args=[a for a in sys.argv if a != '--side'])
    node = rclpy.create_node('bench_listener')
    counts = {'joint_states': 0, 'commands': 0, 'side': 0}

    def on_side(msg: object) -> None:
        counts['side'] += 1

    def on_state(msg: JointState) -> None:
        counts['joint_states'] += 1

    def on_command(msg: Float64MultiArray) -> None:
        counts['commands'] += 1

    best_effort = QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)
    reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    node.create_subscription(JointState, '/joint_states', on_state, best_effort)
    node.create_subscription(Float64MultiArray, '/effort_controller/commands', on_command,
                             reliable)  # fmt: skip
    if side:
        for term in ('x_a', 'x_u1', 'x_u2', 'jdot_qdot', 'x_dd_predicted'):
            node.create_subscription(Vector3Stamped, f'/uosc_controller/disturbance/{term}',
                                     on_side, best_effort)  # fmt: skip
        for name in ('ee_position', 'ee_reference'):
            node.create_subscription(PointStamped, f'/uosc_controller/{name}', on_side,
                                     best_effort)  # fmt: skip
        node.create_subscription(Float64, '/uosc_controller/qp/cost', on_side, best_effort)
    signal.signal(signal.SIGTERM, signal.default_int_handler)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    t0 = time.monotonic()
    try:
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    print(json.dumps({**counts, 'seconds': time.monotonic() - t0}), flush=True)
    rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
