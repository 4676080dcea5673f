"""Soak test (not in CI): emulator and controller in realtime for N minutes, faults on a timer.

Both nodes run as subprocesses (each in its own process group, on a private ROS domain with
localhost discovery) with the emulator on the wall clock at 1 kHz. Every ``--period``
seconds one joint (``--joint``, default the paper's RShSag) is failed through
``/arm_emulator/fail/<joint>``, and restored the next period. This process listens to
``/diagnostics`` and ``/effort_controller/commands`` and samples both processes with psutil.

Printed at the end:

* lost ticks: physics steps that reused a command because no fresh one had arrived
  (``steps_without_command`` of the emulator's diagnostics, counted at every step), their
  share, and the longest run of them (the largest ``longest_stale_run``, which each
  report gives since the previous one) as the max gap [steps = ms];
* missed physics deadlines (``skipped_steps``) and the controller's rate;
* safe-mode entries: transitions into safe mode seen in the controller's 10 Hz
  diagnostics, and its 'safe mode:' warnings (throttled to 1/s);
* the largest gap between two commands as received here (includes this process' own
  scheduling) and commands that were not finite or beyond the effort limits (must be 0);
* RSS of both processes after a 10 s settling time and at the end, the growth, and the
  slope of a least-squares line through the samples [MiB/min];
* CPU share of each process [% of one core] and of the whole machine.

    python benchmarks/soak.py [--minutes 10] [--period 30] [--joint RShSag]
"""

from __future__ import annotations

import argparse
import os
import re
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import psutil

REPO = Path(__file__).resolve().parents[1]
if __package__ in (None, ''):  # run as a script from a source checkout
    sys.path.insert(0, str(REPO))

from uosc_ros.nodes.processes import claim_domain_id  # noqa: E402

SETTLE = 10.0  # [s] before the first RSS sample counts as the baseline
SAMPLE_PERIOD = 5.0  # [s] psutil sampling


def start(module: str, log: Path, *ros_args: str) -> subprocess.Popen[bytes]:
    """``python -m module --ros-args ...`` in its own process group, output to ``log``."""
    env = dict(os.environ, PYTHONUNBUFFERED='1')
    env['PYTHONPATH'] = str(REPO) + os.pathsep + env.get('PYTHONPATH', '')
    args = [sys.executable, '-m', module, '--ros-args', *ros_args]
    return subprocess.Popen(
        args, stdout=log.open('wb'), stderr=subprocess.STDOUT, env=env, start_new_session=True
    )


def stop(proc: subprocess.Popen[bytes]) -> None:
    """SIGINT, wait 5 s, then SIGKILL the process group."""
    for sig in (signal.SIGINT, signal.SIGKILL):
        if proc.poll() is not None:
            return
        try:
            os.killpg(proc.pid, sig)
            proc.wait(timeout=5.0)
        except (subprocess.TimeoutExpired, ProcessLookupError):
            pass


class Sampler:
    """RSS and CPU time of one process over the run."""

    def __init__(self, pid: int) -> None:
        self.proc = psutil.Process(pid)
        self.samples: list[tuple[float, float]] = []  # (t [s], RSS [MiB])
        self.cpu0 = self._cpu()
        self.t0 = time.monotonic()
        self.cpu = 0.0

    def _cpu(self) -> float:
        t = self.proc.cpu_times()
        return t.user + t.system

    def sample(self, t: float) -> None:
        try:
            self.samples.append((t, self.proc.memory_info().rss / 2**20))
            self.cpu = (self._cpu() - self.cpu0) / (time.monotonic() - self.t0)
        except psutil.Error:
            pass

    def memory(self) -> tuple[float, float, float]:
        """Baseline RSS after SETTLE, final RSS [MiB], slope [MiB/min]."""
        settled = [(t, m) for t, m in self.samples if t >= SETTLE] or self.samples
        t, m = np.array(settled).T
        slope = float(np.polyfit(t / 60.0, m, 1)[0]) if len(t) > 2 else 0.0
        return float(m[0]), float(m[-1]), slope


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--minutes', type=float, default=10.0)
    parser.add_argument('--period', type=float, default=30.0, help='[s] fail / restore period')
    parser.add_argument('--joint', default='RShSag')
    args = parser.parse_args(argv)

    os.environ.setdefault('ROS_DOMAIN_ID', str(claim_domain_id()))
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    os.environ.setdefault('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp')
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.node import Node
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Float64MultiArray
    from std_srvs.srv import SetBool

    from uosc_ros.model import RobotModel
    from uosc_ros.resources import urdf_path

    effort = RobotModel(urdf_path(), 'RBall').limits.effort
    logs = Path(tempfile.mkdtemp(prefix='uosc_soak_'))
    emulator = start(
        'uosc_ros.nodes.emulator_node', logs / 'emulator.log',
        '-p', 'clock_mode:=realtime', '-p', 'node.diagnostics_period:=0.1',
    )  # fmt: skip
    controller = start(
        'uosc_ros.nodes.controller_node', logs / 'controller.log',
        '-p', 'node.diagnostics_period:=0.1',
    )  # fmt: skip
    rclpy.init()
    node = Node('soak_probe')
    state: dict[str, Any] = {
        'emu': {}, 'ctl': {}, 'safe_entries': 0, 'in_safe': False, 'reasons': {},
        'commands': 0, 'bad_commands': 0, 'last_rx': None, 'max_gap': 0.0, 'max_run': 0,
    }  # fmt: skip

    def on_diag(msg: DiagnosticArray) -> None:
        for status in msg.status:
            values = {kv.key: kv.value for kv in status.values}
            if status.name.startswith('arm_emulator'):
                state['emu'] = values
                if state['started']:
                    run = int(values.get('longest_stale_run', '0'))
                    state['max_run'] = max(state['max_run'], run)
            elif status.name.startswith('uosc_controller'):
                state['ctl'] = values
                reason = values.get('safe_mode_reason', '')
                if reason and not state['in_safe']:
                    state['safe_entries'] += 1
                    key = reason.split(':')[0]
                    state['reasons'][key] = state['reasons'].get(key, 0) + 1
                state['in_safe'] = bool(reason)

    def on_command(msg: Float64MultiArray) -> None:
        now = time.monotonic()
        tau = np.asarray(msg.data)
        state['commands'] += 1
        if (
            tau.shape != effort.shape
            or not np.all(np.isfinite(tau))
            or np.any(np.abs(tau) > effort)
        ):
            state['bad_commands'] += 1
        if state['last_rx'] is not None and state['started']:
            state['max_gap'] = max(state['max_gap'], now - state['last_rx'])
        state['last_rx'] = now

    state['started'] = False
    node.create_subscription(DiagnosticArray, '/diagnostics', on_diag, 100)
    node.create_subscription(
        Float64MultiArray,
        '/effort_controller/commands',
        on_command,
        QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE),
    )
    fail = node.create_client(SetBool, f'/arm_emulator/fail/{args.joint}')
    try:
        deadline = time.monotonic() + 60.0
        while not (state['ctl'] and state['emu'] and state['commands'] > 100):
            rclpy.spin_once(node, timeout_sec=0.05)
            if time.monotonic() > deadline:
                raise SystemExit(f'nodes did not come up; logs in {logs}')
        samplers = {'emulator': Sampler(emulator.pid), 'controller': Sampler(controller.pid)}
        machine0 = psutil.cpu_times()
        emu0 = {k: int(state['emu'][k]) for k in ('steps', 'steps_without_command')}
        safe0, state['started'], state['max_gap'] = state['safe_entries'], True, 0.0
        state['reasons'] = {}
        t0 = time.monotonic()
        duration = 60.0 * args.minutes
        next_sample, next_toggle, failed, toggles = 0.0, args.period, False, 0
        print(f'soak: {args.minutes:g} min, {args.joint} failed/restored every '
              f'{args.period:g} s; logs in {logs}', flush=True)  # fmt: skip
        while (t := time.monotonic() - t0) < duration:
            rclpy.spin_once(node, timeout_sec=0.05)
            if t >= next_sample:
                for sampler in samplers.values():
                    sampler.sample(t)
                next_sample += SAMPLE_PERIOD
            if t >= next_toggle:
                failed = not failed
                future = fail.call_async(SetBool.Request(data=failed))
                rclpy.spin_until_future_complete(node, future, timeout_sec=5.0)
                toggles += 1
                next_toggle += args.period
                lost = int(state['emu']['steps_without_command']) - emu0['steps_without_command']
                print(f'  t={t:6.1f} s  {args.joint} {"failed" if failed else "restored"}; '
                      f'lost ticks so far {lost} (longest run {state["max_run"]}), '
                      f'safe-mode entries {state["safe_entries"] - safe0}, '
                      f'controller {state["ctl"].get("rate_hz")} Hz', flush=True)  # fmt: skip
            if emulator.poll() is not None or controller.poll() is not None:
                raise SystemExit(f'a node died; logs in {logs}')
        for _ in range(10):  # the last reports
            rclpy.spin_once(node, timeout_sec=0.05)
        for sampler in samplers.values():
            sampler.sample(time.monotonic() - t0)
        machine1 = psutil.cpu_times()
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
        stop(controller)
        stop(emulator)
    emu, ctl = state['emu'], state['ctl']
    steps = int(emu['steps']) - emu0['steps']
    lost = int(emu['steps_without_command']) - emu0['steps_without_command']
    warnings = len(
        re.findall(r'safe mode:', (logs / 'controller.log').read_text(errors='replace'))
    )
    busy = (sum(machine1) - machine1.idle - machine1.iowait) - (
        sum(machine0) - machine0.idle - machine0.iowait
    )
    wall = time.monotonic() - t0
    print(f'\nresult over {wall / 60:.1f} min ({toggles} fail/restore toggles):')
    print(f'  physics steps {steps}, lost ticks {lost} ({lost / max(steps, 1):.2%}), '
          f'max gap {state["max_run"]} steps (= ms; brakes at 20), missed deadlines '
          f'{emu["skipped_steps"]} in {emu["overruns"]} overruns')  # fmt: skip
    print(f'  controller: rate {ctl.get("rate_hz")} Hz, compute p50 {ctl.get("compute_p50_us")} '
          f'µs p99 {ctl.get("compute_p99_us")} µs, rejected inputs '
          f'{ {k: v for k, v in ctl.items() if k.startswith("rejected.")} }')  # fmt: skip
    print(
        f'  safe-mode entries {state["safe_entries"] - safe0} in the 10 Hz diagnostics '
        f'{state["reasons"]}, {warnings} "safe mode" warnings in the log (1/s at most)'
    )
    print(f'  commands received here {state["commands"]}, largest gap between two '
          f'{state["max_gap"] * 1e3:.1f} ms, not finite or beyond limits: '
          f'{state["bad_commands"]}')  # fmt: skip
    for name, sampler in samplers.items():
        base, end, slope = sampler.memory()
        print(f'  {name}: RSS {base:.1f} → {end:.1f} MiB (growth {end - base:+.1f} MiB, '
              f'slope {slope:+.2f} MiB/min), CPU {sampler.cpu:.0%} of one core')  # fmt: skip
    print(f'  machine: {busy / wall / psutil.cpu_count():.0%} of {psutil.cpu_count()} cores '
          f'busy (all processes)')  # fmt: skip
    return 0 if state['bad_commands'] == 0 else 1


if __name__ == '__main__':
    raise SystemExit(main())
