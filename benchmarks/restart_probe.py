"""Emulator kill-and-restart probe (not in CI): does control come back whole after a restart?

The controller (realtime, ``--controller-args``, default the packaged defaults) runs once;
the emulator (realtime) is started, killed with SIGKILL after ``--seconds`` of control and
started again, ``--tries`` times, all on a private ROS domain. From the emulator's own
``/diagnostics`` (2 Hz: cumulative ``steps`` and ``steps_without_command``, and the
``longest_stale_run`` since the previous report), per try and per ``--window`` s window
after control resumed (the first report with a fresh command): the share of physics steps
that applied a fresh command and the longest run of steps without one [ms at 1 kHz].
The issue's bar: every window ≥ 95 % fresh and no stale run > 20 ms.

    python benchmarks/restart_probe.py [--tries 10] [--seconds 12] [--window 6]
"""

from __future__ import annotations

import argparse
import os
import shlex
import signal
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
if __package__ in (None, ''):  # run as a script from a source checkout
    sys.path.insert(0, str(REPO))

from live_false_alarms import start  # noqa: E402 (the same node launcher)

from uosc_ros.nodes.processes import claim_domain_id, stop_process_group  # noqa: E402


def windows(reports: list[tuple[int, int, int]], width: float) -> list[tuple[float, int]]:
    """(fresh share, longest stale run [steps]) per ``width`` s of reports, from the first
    report after control resumed; reports are (steps, steps_without_command, longest run).
    The report in which the first fresh command arrived is left out: its steps and its
    longest stale run are the wait for the controller before control resumed."""
    out: list[tuple[float, int]] = []
    resumed = next((i for i in range(1, len(reports)) if _fresh(reports, i) > 0), None)
    if resumed is None:
        return out
    start = resumed + 1
    per = max(int(round(width / 0.5)), 1)  # reports every 0.5 s
    for a in range(start, len(reports) - per + 1, per):
        b = a + per
        steps = reports[b - 1][0] - reports[a - 1][0]
        stale = reports[b - 1][1] - reports[a - 1][1]
        longest = max(r[2] for r in reports[a:b])
        out.append((1.0 - stale / steps if steps else 0.0, longest))
    return out


def _fresh(reports: list[tuple[int, int, int]], i: int) -> int:
    return (reports[i][0] - reports[i - 1][0]) - (reports[i][1] - reports[i - 1][1])


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--tries', type=int, default=10)
    parser.add_argument('--seconds', type=float, default=12.5, help='[s] of control per try')
    parser.add_argument('--window', type=float, default=6.0, help='[s]')
    parser.add_argument('--controller-args', default='', help='ROS args of the controller')
    args = parser.parse_args()
    os.environ.setdefault('ROS_DOMAIN_ID', str(claim_domain_id()))
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray

    logs = Path(tempfile.mkdtemp(prefix='uosc-restart-'))
    controller = start(
        'uosc_ros.nodes.controller_node',
        logs / 'controller.log',
        *shlex.split(args.controller_args),
    )
    rclpy.init()
    node = rclpy.create_node('restart_probe')
    reports: list[tuple[int, int, int]] = []

    def on_diag(m: DiagnosticArray) -> None:
        for status in m.status:
            if status.name.startswith('arm_emulator'):
                v = {kv.key: kv.value for kv in status.values}
                if 'steps_without_command' in v:
                    reports.append(
                        (int(v['steps']), int(v['steps_without_command']),
                         int(v['longest_stale_run']))
                    )  # fmt: skip

    node.create_subscription(DiagnosticArray, '/diagnostics', on_diag, 10)
    results: list[list[tuple[float, int]]] = []
    failed = 0
    try:
        for k in range(args.tries):
            reports.clear()
            emulator = start(
                'uosc_ros.nodes.emulator_node',
                logs / f'emulator-{k}.log',
                '-p',
                'clock_mode:=realtime',
            )
            deadline = time.monotonic() + args.seconds + 120.0
            while time.monotonic() < deadline:
                rclpy.spin_once(node, timeout_sec=0.05)
                resumed = [i for i in range(1, len(reports)) if _fresh(reports, i) > 0]
                if resumed and len(reports) - resumed[0] >= 2 * args.seconds:
                    break
            os.killpg(emulator.pid, signal.SIGKILL)  # the kill: no clean shutdown
            emulator.wait()
            got = windows(list(reports), args.window)
            results.append(got)
            bad = not got or any(share < 0.95 or run > 20 for share, run in got)
            failed += bad
            text = ', '.join(f'{100 * share:.1f} % / {run} ms' for share, run in got)
            print(f'try {k + 1}: windows (fresh share / longest stale run): {text or "none"}'
                  f'{"  <- below the bar" if bad else ""}', flush=True)  # fmt: skip
            time.sleep(1.0)
    finally:
        stop_process_group(controller)
        node.destroy_node()
        rclpy.try_shutdown()
    print(f'{args.tries} restarts: {args.tries - failed} met the bar (every {args.window:g} s '
          f'window >= 95 % fresh, no stale run > 20 ms); logs in {logs}')  # fmt: skip
    return 1 if failed else 0


if __name__ == '__main__':
    sys.exit(main())
