"""Record the demo as an MCAP file and describe what the file holds (docs/recordings/).

``record``: the emulator (realtime, 1 kHz), the controller and the recorder as separate
processes, as ``ros2 launch uosc_ros uosc.launch.py record:=true`` starts them; the arm
holds its start position, RShSag (the paper's ShP) is failed through
``/arm_emulator/fail/RShSag`` at ``--fail-at`` seconds of the recording, which stops after
``--seconds``. The recorder takes its default topics, each at most at ``--max-rate`` (the
recorder's ``max_rate``, 100 Hz: the file stays small; the loop runs at 1 kHz), and the
controller publishes its eq. 25 and hand topics every ``--terms-every`` (10th) tick.

``describe``: a Markdown page from the file alone (read back with the ``mcap`` reader and
rclpy's deserializer): every topic with its type, count and rate, what happens (the
failure, the hand error before and after it, the largest ẍ_u2), and how to open it.

    python tools/record_demo.py record --out docs/recordings/demo.mcap
    python tools/record_demo.py describe docs/recordings/demo.mcap > docs/recordings/demo.md
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from uosc_ros.nodes.processes import claim_domain_id  # noqa: E402
from uosc_ros.recording.mcap_read import read_messages  # noqa: E402

NS = 1_000_000_000


def record(args: argparse.Namespace) -> int:
    os.environ.setdefault('ROS_DOMAIN_ID', str(claim_domain_id()))
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    os.environ['PYTHONPATH'] = str(REPO) + os.pathsep + os.environ.get('PYTHONPATH', '')
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.executors import SingleThreadedExecutor
    from std_srvs.srv import SetBool

    sys.path.insert(0, str(REPO / 'test'))
    from rosproc import start_node, stop_node

    out = Path(args.out).resolve()
    if out.exists():
        out.unlink()
    logs = Path(args.logs)
    logs.mkdir(parents=True, exist_ok=True)
    procs = [
        start_node('uosc_ros.nodes.emulator_node', '-p', 'clock_mode:=realtime',
                   log=logs / 'demo_emulator.log'),
        start_node('uosc_ros.nodes.controller_node', '-p', f'mode:={args.mode}',
                   '-p', f'node.publish_terms_every:={args.terms_every}',
                   log=logs / 'demo_controller.log'),
    ]  # fmt: skip
    rclpy.init()
    node = rclpy.create_node('demo_recording')
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    ticks = {'n': 0}

    def on_diag(msg: DiagnosticArray) -> None:
        for s in msg.status:
            if s.name.endswith('control loop'):
                ticks['n'] = int({kv.key: kv.value for kv in s.values}.get('ticks', '0'))

    node.create_subscription(DiagnosticArray, '/diagnostics', on_diag, 10)
    fail = node.create_client(SetBool, '/arm_emulator/fail/RShSag')
    try:
        deadline = time.monotonic() + 180.0
        while ticks['n'] < 1000 and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.1)
        if ticks['n'] < 1000:
            raise RuntimeError('the loop does not run')
        procs.append(start_node('uosc_ros.nodes.recorder_node', '-p', f'output:={out}',
                                '-p', f'max_rate:={args.max_rate}',
                                log=logs / 'demo_recorder.log'))  # fmt: skip
        time.sleep(3.0)  # the recorder discovers and subscribes (0.5 s polls)
        t0 = time.monotonic()
        while time.monotonic() - t0 < args.fail_at:
            executor.spin_once(timeout_sec=0.05)
        future = fail.call_async(SetBool.Request(data=True))
        while time.monotonic() - t0 < args.seconds:
            executor.spin_once(timeout_sec=0.05)
        assert future.done() and future.result().success, 'the failure was not applied'
    finally:
        for proc in reversed(procs):  # the recorder first: it finishes the file
            stop_node(proc)
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
    print(f'{out}: {out.stat().st_size / 1024:.0f} KiB')
    return 0


def _stamp(msg: Any) -> float:
    return float(msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec)


def _xyz(point: Any) -> np.ndarray:
    return np.array([point.x, point.y, point.z])


def describe(args: argparse.Namespace) -> int:
    path = Path(args.file)
    contents = read_messages(path)  # decoded with the schemas in the file
    topics: dict[str, list[Any]] = {}
    for m in contents.messages:
        topics.setdefault(m.topic, []).append(m)
    t_first = min(m.log_time_ns for m in contents.messages)
    span = (max(m.log_time_ns for m in contents.messages) - t_first) / NS

    def decoded(topic: str) -> list[Any]:
        return [m.message for m in topics[topic]]

    failed = [
        m for m, msg in zip(topics['/fault_mask'], decoded('/fault_mask'), strict=True)
        if any(msg.data)
    ]  # fmt: skip
    fail_t = (failed[0].log_time_ns - t_first) / NS if failed else None
    pos = {_stamp(p): _xyz(p.point) for p in decoded('/uosc_controller/ee_position')}
    ref = {_stamp(p): _xyz(p.point) for p in decoded('/uosc_controller/ee_reference')}
    # The controller publishes its optional topics on staggered ticks (SidePublisher): the
    # reference of each position is the last one published at or before its stamp.
    ref_stamps = np.array(sorted(ref))
    stamps = np.array([s for s in sorted(pos) if s >= ref_stamps[0]])
    last_ref = ref_stamps[np.searchsorted(ref_stamps, stamps, side='right') - 1]
    err = np.array(
        [np.linalg.norm(pos[s] - ref[r]) for s, r in zip(stamps, last_ref, strict=True)]
    )
    x_u2 = [np.linalg.norm(_xyz(v.vector)) for v in decoded('/uosc_controller/disturbance/x_u2')]
    mode = next(
        kv.value for d in decoded('/diagnostics') for status in d.status
        if status.name.endswith('control loop') for kv in status.values if kv.key == 'mode'
    )  # fmt: skip
    happens = (
        f'the emulator (realtime, 1 kHz) and the controller (`mode:={mode}`) hold the arm at '
        'its start posture'
    )
    if fail_t is not None:
        fail_stamp = failed[0].log_time_ns / NS
        before, after = err[stamps < fail_stamp], err[stamps >= fail_stamp]
        happens += (
            f"; at {fail_t:.2f} s of the recording RShSag (the paper's ShP) loses actuation "
            '(`/fault_mask` changes; in the markers its sphere turns red and is labelled) and '
            'the controller goes on with six joints. Hand position error |x − x_ref| (from '
            '`ee_position` and the latest `ee_reference`): median '
            f'{1e3 * np.median(before):.2f} mm '
            f'before the failure, largest {1e3 * after.max():.1f} mm after it, '
            f'{1e3 * err[-1]:.1f} mm at the end; largest |ẍ_u2| {max(x_u2):.2f} m/s² (the '
            'disturbance the free joint causes at the hand, eq. 25)'
        )
        if mode == 'osc':
            happens += (
                '. Eq. 16 leaves ẍ_u2 + J̇q̇ uncompensated, so the hand drifts: offline, the '
                'same failure drifts by 25 mm in 7 s (`uosc-experiments regulation '
                '--duration 7`), README "Reproducing the paper"'
            )
    diag = [
        {kv.key: kv.value for kv in status.values}
        for d in decoded('/diagnostics') for status in d.status
    ]  # fmt: skip
    rates = [float(v['rate_hz']) for v in diag if 'rate_hz' in v]
    fresh = [float(v['fresh_share']) for v in diag if 'fresh_share' in v]
    safe = sum(1 for v in diag if v.get('safe_mode_reason'))
    loop = (
        'The loop during the recording (from `/diagnostics`; the nodes ran on a shared, '
        'loaded 2-core machine): the controller '
        f'answered {min(rates):.0f}–{max(rates):.0f} joint states a second, the emulator '
        f'applied a fresh command in {100 * min(fresh):.0f}–{100 * max(fresh):.0f} % of its '
        f'steps, and {safe} of {len(rates)} controller statuses reported safe mode (a joint '
        'state more than 20 ms late). The live error is larger than the offline one; the '
        'live loop applies each command one physics step after the state it answers (the '
        'offline loop in the same step) and misses some steps; which of the two accounts '
        'for the difference was not measured.'
    )
    lines = [
        f'# The demo recording: `{path.name}`',
        '',
        'Regenerate with `python tools/record_demo.py record --out '
        f'docs/recordings/{path.name}` and this page with `python tools/record_demo.py '
        f'describe docs/recordings/{path.name} > docs/recordings/{path.stem}.md`; every '
        'figure below is read from the file.',
        '',
        f'{len(contents.messages)} messages on {len(topics)} topics over {span:.2f} s, '
        f'{path.stat().st_size / 1024:.0f} KiB (zstd chunks), '
        f'{"finished" if contents.complete else "cut short"}. As `record` runs them by '
        'default, the nodes ran at 1 kHz, the controller published its eq. 25 and hand '
        'topics every tenth tick (`-p node.publish_terms_every:=10`, which keeps the loop '
        'light beside the recorder, docs/performance.md) and the recorder kept each topic '
        'at most every 10 ms (`-p max_rate:=100.0`, by reception time), so the 1 kHz topics '
        'are here at ≤ 100 Hz and the file stays small. '
        "Log times are the recorder's reception times (system clock); headers carry the "
        "emulator's stamps.",
        '',
        f'What happens: {happens}.',
        '',
        loop,
        '',
        '| topic | type | messages | rate [Hz] |',
        '| --- | --- | --- | --- |',
    ]
    for topic in sorted(topics):
        ms = topics[topic]
        if len(ms) > 1:
            rate = f'{(len(ms) - 1) / ((ms[-1].log_time_ns - ms[0].log_time_ns) / NS):.0f}'
        else:
            rate = 'once'
        lines.append(f'| `{topic}` | {ms[0].type_name} | {len(ms)} | {rate} |')
    lines += [
        '',
        'Open it in Foxglove (*Open local file*; a *3D* panel with display frame `world` and '
        '`/uosc_controller/markers`; a *Plot* of `/uosc_controller/disturbance/x_u2.vector.z` '
        'and `/uosc_controller/ee_position.point.x`), in PlotJuggler, or read it in Python '
        'with `uosc_ros.recording.mcap_read.read_messages` (docs/visualization.md).',
    ]
    print('\n'.join(lines))
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest='command', required=True)
    r = sub.add_parser('record')
    r.add_argument('--out', type=Path, default=REPO / 'docs' / 'recordings' / 'demo.mcap')
    r.add_argument('--seconds', type=float, default=10.0)
    r.add_argument('--logs', type=Path, default=Path('/tmp'), help='where the nodes log')
    r.add_argument('--fail-at', type=float, default=3.0)
    r.add_argument('--mode', default='osc')
    r.add_argument('--terms-every', type=int, default=10)
    r.add_argument('--max-rate', type=float, default=100.0, help="the recorder's max_rate")
    d = sub.add_parser('describe')
    d.add_argument('file', type=Path)
    args = parser.parse_args(argv)
    return record(args) if args.command == 'record' else describe(args)


if __name__ == '__main__':
    sys.exit(main())
