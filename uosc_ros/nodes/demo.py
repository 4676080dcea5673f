"""Demo: the shoulder-pitch failure of section 3.2.2, live, with the terms of eq. 25.

Starts the emulator (realtime, 1 kHz) and the controller as separate processes, waits
until joint states and commands flow, lets the arm hold its start position for
``--hold`` seconds, fails RShSag through ``/arm_emulator/fail/RShSag``, and prints about
10 lines a second: time since the failure, ẍ_u2, J̇q̇, the predicted end-effector
acceleration (the controller's ``x_dd_predicted``) against the one measured from two
consecutive joint states, ẍ_k = J(q_k)(v_{k+1} − v_k)/dt + J̇q̇, and the position error.
Both processes are stopped with SIGINT (SIGKILL after a timeout).

    python -m uosc_ros.nodes.demo --duration 5
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from collections import OrderedDict
from collections.abc import Callable
from pathlib import Path

import numpy as np
import rclpy
from geometry_msgs.msg import PointStamped, Vector3Stamped
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_srvs.srv import SetBool

from uosc_ros.config import COMAN_JOINTS
from uosc_ros.model import RobotModel
from uosc_ros.nodes.processes import domain_lock_fds, stop_process_group
from uosc_ros.nodes.ros_util import sensor_qos, time_to_seconds
from uosc_ros.resources import urdf_path

DT = 1e-3  # [s] emulator physics step
KEEP = 200  # stamps remembered for matching predictions with measurements


def _start(module: str, *ros_args: str) -> subprocess.Popen[bytes]:
    env = dict(os.environ)
    root = str(Path(__file__).resolve().parents[2])
    env['PYTHONPATH'] = root + os.pathsep + env.get('PYTHONPATH', '')
    args = [sys.executable, '-m', module, *(['--ros-args', *ros_args] if ros_args else [])]
    return subprocess.Popen(args, env=env, start_new_session=True, pass_fds=domain_lock_fds())


class DemoMonitor(Node):
    """Collects the joint states and the controller's terms, matched by stamp."""

    def __init__(self, joint: str) -> None:
        super().__init__('uosc_demo')
        self.model = RobotModel(urdf_path(), 'RBall', list(COMAN_JOINTS))
        self.state = self.model.new_state()
        self.js: OrderedDict[int, tuple[np.ndarray, np.ndarray]] = OrderedDict()
        self.terms: dict[str, OrderedDict[int, np.ndarray]] = {
            n: OrderedDict() for n in ('x_u2', 'jdot_qdot', 'x_dd_predicted')
        }
        self.x = np.full(3, np.nan)
        self.x_ref = np.full(3, np.nan)
        qos = sensor_qos()
        qos.depth = 50
        self.create_subscription(JointState, '/joint_states', self._on_js, qos)
        for name, table in self.terms.items():
            self.create_subscription(
                Vector3Stamped, f'/uosc_controller/disturbance/{name}', self._storer(table), qos
            )
        self.create_subscription(PointStamped, '/uosc_controller/ee_position', self._on_x, qos)
        self.create_subscription(PointStamped, '/uosc_controller/ee_reference', self._on_ref, qos)
        self.fail = self.create_client(SetBool, f'/arm_emulator/fail/{joint}')

    @staticmethod
    def _key(stamp: object) -> int:
        return int(round(time_to_seconds(stamp) * 1e6))  # [µs]

    def _storer(self, table: OrderedDict[int, np.ndarray]) -> Callable[[Vector3Stamped], None]:
        return lambda m: self._store(table, m)

    def _store(self, table: OrderedDict[int, np.ndarray], m: Vector3Stamped) -> None:
        table[self._key(m.header.stamp)] = np.array([m.vector.x, m.vector.y, m.vector.z])
        while len(table) > KEEP:
            table.popitem(last=False)

    def _on_js(self, m: JointState) -> None:
        self.js[self._key(m.header.stamp)] = (np.array(m.position), np.array(m.velocity))
        while len(self.js) > KEEP:
            self.js.popitem(last=False)

    def _on_x(self, m: PointStamped) -> None:
        self.x = np.array([m.point.x, m.point.y, m.point.z])

    def _on_ref(self, m: PointStamped) -> None:
        self.x_ref = np.array([m.point.x, m.point.y, m.point.z])

    def latest_pair(self) -> tuple[np.ndarray, np.ndarray] | None:
        """(predicted, measured) for the newest consecutive pair of joint states."""
        keys = list(self.js)
        for k0, k1 in zip(reversed(keys[:-1]), reversed(keys[1:]), strict=True):
            if 500 < k1 - k0 < 1500 and k0 in self.terms['x_dd_predicted']:
                (q0, v0), (_, v1) = self.js[k0], self.js[k1]
                self.model.update(self.state, q0, v0)
                measured = self.state.J @ (v1 - v0) / DT + self.state.jdot_qdot
                return self.terms['x_dd_predicted'][k0], measured
        return None

    def flowing(self) -> bool:
        return len(self.js) > 20 and len(self.terms['x_dd_predicted']) > 20


def _fmt(v: np.ndarray) -> str:
    return '(' + ' '.join(f'{x:+7.3f}' for x in v) + ')'


def main(argv: list[str] | None = None) -> int:
    """Run the demo; return 0 on success."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--duration', type=float, default=5.0, help='run time after start [s]')
    parser.add_argument('--hold', type=float, default=1.0, help='hold before the failure [s]')
    parser.add_argument('--joint', default='RShSag', help='joint to fail')
    parser.add_argument('--rate', type=float, default=10.0, help='printed lines per second')
    parser.add_argument('--clock-mode', default='realtime', choices=('realtime', 'lockstep'))
    args = parser.parse_args(argv)
    procs = [
        _start('uosc_ros.nodes.emulator_node', '-p', f'clock_mode:={args.clock_mode}'),
        _start('uosc_ros.nodes.controller_node'),
    ]
    rclpy.init()
    node = DemoMonitor(args.joint)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    code = 0
    try:
        deadline = time.monotonic() + 60.0
        while not node.flowing():
            if time.monotonic() > deadline or any(p.poll() is not None for p in procs):
                print('demo: joint states / controller terms do not flow', file=sys.stderr)
                return 1
            executor.spin_once(timeout_sec=0.05)
        print(f'demo: running; holding {args.hold:.1f} s, then failing {args.joint}')
        print('   t [s]  x_u2 [m/s²]                 J̇q̇ [m/s²]                 '
              'predicted ẍ [m/s²]         measured ẍ [m/s²]          |e| [mm]')  # fmt: skip
        t0 = time.monotonic()
        t_fail: float | None = None
        next_line = t0
        while time.monotonic() - t0 < args.duration:
            executor.spin_once(timeout_sec=0.002)
            now = time.monotonic()
            if t_fail is None and now - t0 >= args.hold:
                node.fail.call_async(SetBool.Request(data=True))
                t_fail = now
                print(f'--- {args.joint} failed (un-actuated) ---')
            if now < next_line:
                continue
            next_line = max(next_line + 1.0 / args.rate, now)
            pair = node.latest_pair()
            if pair is None or not node.terms['x_u2']:
                continue
            # The newest tick whose two terms have both arrived (they are separate topics).
            key = next(
                (k for k in reversed(node.terms['x_u2']) if k in node.terms['jdot_qdot']), None
            )
            if key is None:
                continue
            x_u2 = node.terms['x_u2'][key]
            jdq = node.terms['jdot_qdot'][key]
            err = 1e3 * float(np.linalg.norm(node.x_ref - node.x))
            t = now - (t_fail if t_fail is not None else t0 + args.hold)
            print(f'{t:+7.2f}  {_fmt(x_u2)}  {_fmt(jdq)}  {_fmt(pair[0])}  {_fmt(pair[1])}  '
                  f'{err:7.2f}')  # fmt: skip
    except KeyboardInterrupt:
        code = 130
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
        for proc in procs:
            stop_process_group(proc)
    return code


if __name__ == '__main__':
    sys.exit(main())
