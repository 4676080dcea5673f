"""End-to-end loop of the two ROS nodes: rates, state→command latency, freshness, CPU, memory.

The emulator (``clock_mode:=realtime``, physics at 1 kHz on wall-clock deadlines) and the
controller run as separate processes, as on the robot; RShSag is failed through
``/arm_emulator/fail/RShSag`` at ``--fail-at`` seconds into the measured window (the paper's
section 3.2 scenario). This process only calls that service and listens to ``/diagnostics``
(2 Hz) to see that the loop runs; it does not subscribe to the 1 kHz topics.

How the latency is measured without touching the loop or the message formats: with
``UOSC_TRACE_DIR`` set, both nodes keep a per-tick record in preallocated arrays
(``uosc_ros.nodes.ros_util.TickTrace``, a few array stores per tick) and write it at
shutdown:

* controller, per answered joint state: the state's header stamp, the receive time, the
  time after the command was published, the time after the eq. 25 topics, the torque sent;
* emulator, per physics step: the stamp of the state it published (system clock, taken
  right after the step), the time after publishing, how many commands had arrived before
  the step, whether the step applied a fresh one; per received command: receive time and
  torque.

A command is matched to the tick that computed it by its seven float64 torques (compared
bit for bit; ambiguous duplicates are left out and counted). The state → command latency is
then ``receive time at the emulator − stamp of the state``, on one clock (both processes
read CLOCK_REALTIME), and a physics step "used the preceding state" when it applied a
fresh command computed from the state published by the step before it.

    python benchmarks/bench_e2e.py [--seconds 30] [--fail-at 10] [--pin] [--listener]
        [--floor-seconds 20] [--controller-args '-p mode:=qp'] [--emulator-args ...]
        [--nodes-from OTHER_CHECKOUT] [--profile DIR] [--markers] [--record] [--json out.json]

``--markers`` subscribes this process to ``/uosc_controller/markers`` (serialized, never
deserialized), so the controller builds and publishes its live view (≤ 30 Hz) and reports
the time it takes. ``--record`` runs the MCAP recorder (``uosc_ros.nodes.recorder_node``,
default topics, markers among them) beside the nodes, writing into the trace directory, and
reports its CPU and the file. The same command with and without each gives its cost on the
loop (the recorder's includes the topics the controller publishes only when subscribed).

The same invocation first runs the DDS floor (``bench_dds_floor.run_floor``: two Python
processes, empty callbacks) and reports each figure beside the floor's, so that the targets
(issue 15) are ratios that hold on a noisy machine:

* share of steps using the preceding state's command ≥ the floor's share answered within
  1 ms − 1 point (− 2 points with ``--listener``: one more process subscribed to
  ``/joint_states`` and the commands for the whole run, as ``ros2 topic echo`` or a
  recorder, ``benchmarks/listener.py``);
* state → command latency p99 ≤ 1.3 × the floor's round-trip p99;
* no gap > 5 ms without a fresh command;
* CPU ≤ 200 µs per answered state in the controller and ≤ 150 µs per step in the emulator
  (``osc`` mode);
* resident memory growth < 1 MB over the window.

A wake-up probe (``benchmarks/wakeup_probe.py``) runs through the window: a thread at the
nodes' SCHED_FIFO priority doing nothing but sleeping to 1 ms deadlines. Its longest
lateness is the machine's own floor under the longest-gap figure.

``--nodes-from`` runs the nodes of another source tree (e.g. ``git worktree add`` of an
older commit) with this script, for before/after tables. ``--profile DIR`` records both
nodes with py-spy (raw collapsed stacks, ``--nonblocking``) over the window.
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import psutil

REPO = Path(__file__).resolve().parents[1]
if __package__ in (None, ''):  # run as a script from a source checkout
    sys.path.insert(0, str(REPO))

from uosc_ros.nodes.processes import claim_domain_id, stop_process_group  # noqa: E402
from uosc_ros.nodes.ros_util import TRACE_DIR_ENV  # noqa: E402

STEP_NS = 1_000_000  # [ns] physics step of the emulator (1 kHz)
# Targets of issue 15, relative to the DDS floor measured in the same invocation.
SHARE_MARGIN = 0.01  # preceding-state share ≥ floor's share − this (0.02 with a listener)
SHARE_MARGIN_LISTENER = 0.02
LATENCY_RATIO = 1.3  # latency p99 ≤ this × the floor's round-trip p99
MAX_GAP_MS = 5.0
CPU_CONTROLLER_US = 200.0  # per answered state
CPU_EMULATOR_US = 150.0  # per physics step
RSS_GROWTH_MB = 1.0


def ros_environment(trace_dir: Path, nodes_repo: Path = REPO) -> dict[str, str]:
    """This process's environment for the nodes: own domain, localhost only, traces on."""
    env = dict(os.environ)
    env.setdefault('ROS_DOMAIN_ID', str(claim_domain_id()))
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env.setdefault('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp')
    env['PYTHONPATH'] = str(nodes_repo) + os.pathsep + env.get('PYTHONPATH', '')
    env['PYTHONUNBUFFERED'] = '1'
    env[TRACE_DIR_ENV] = str(trace_dir)
    return env


def start_node(
    module: str,
    ros_args: Sequence[str],
    env: dict[str, str],
    log: Path,
    cpu: int | None,
    extra: Sequence[str] = (),
) -> subprocess.Popen[bytes]:
    """``python -m module --ros-args ...`` in its own session, optionally pinned to ``cpu``.

    The affinity is set before the interpreter starts, so every thread inherits it.
    """
    args = [sys.executable, '-m', module, *extra]
    if ros_args:
        args += ['--ros-args', *ros_args]

    def pin() -> None:
        if cpu is not None:
            os.sched_setaffinity(0, {cpu})

    return subprocess.Popen(
        args,
        stdout=log.open('wb'),
        stderr=subprocess.STDOUT,
        env=env,
        start_new_session=True,
        preexec_fn=pin,
    )


def stop_node(proc: subprocess.Popen[bytes], timeout: float = 10.0) -> int | None:
    """SIGINT (the node writes its trace), wait, then SIGKILL its process group."""
    return stop_process_group(proc, timeout)


def process_sample(proc: psutil.Process) -> tuple[float, int]:
    """CPU seconds (user + system, all threads) and resident set size [B] of a process."""
    cpu = proc.cpu_times()
    return cpu.user + cpu.system, proc.memory_info().rss


def thread_sample(proc: psutil.Process) -> dict[str, float]:
    """CPU seconds per thread name (threads of one name summed) of a process."""
    out: dict[str, float] = {}
    for thread in proc.threads():
        try:
            name = Path(f'/proc/{proc.pid}/task/{thread.id}/comm').read_text().strip()
        except OSError:
            continue
        out[name] = out.get(name, 0.0) + thread.user_time + thread.system_time
    return out


def quantiles_us(ns: np.ndarray) -> dict[str, float]:
    """p50, p99, max [µs] of durations in ns (NaN when empty)."""
    if ns.size == 0:
        return {'p50': float('nan'), 'p99': float('nan'), 'max': float('nan')}
    us = ns.astype(float) * 1e-3
    return {
        'p50': float(np.percentile(us, 50)),
        'p99': float(np.percentile(us, 99)),
        'max': float(us.max()),
    }


def run_loop(args: argparse.Namespace, trace_dir: Path) -> dict[str, Any]:
    """Start both nodes, measure, fail RShSag, stop; return the window and process figures."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.executors import SingleThreadedExecutor
    from std_srvs.srv import SetBool

    env = ros_environment(trace_dir, args.nodes_from)
    os.environ['ROS_DOMAIN_ID'] = env['ROS_DOMAIN_ID']
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    cpus = (0, 1) if args.pin else (None, None)
    emu_args = ['-p', 'clock_mode:=realtime', *shlex.split(args.emulator_args)]
    ctl_args = shlex.split(args.controller_args)
    procs = {
        'emulator': start_node(
            'uosc_ros.nodes.emulator_node', emu_args, env, trace_dir / 'emulator.log', cpus[0]
        ),
        'controller': start_node(
            'uosc_ros.nodes.controller_node', ctl_args, env, trace_dir / 'controller.log', cpus[1]
        ),
    }
    if args.listener or args.listen_side:
        listener_env = {**env, 'PYTHONPATH': str(REPO) + os.pathsep + env['PYTHONPATH']}
        module = 'benchmarks.listener'
        log = trace_dir / 'listener.log'
        procs['listener'] = (
            start_node(module, [], listener_env, log, None, ['--side'])
            if args.listen_side
            else start_node(module, [], listener_env, log, None)
        )
    if args.record:
        rec_args = ['-p', f'output:={trace_dir / "recording.mcap"}',
                    *shlex.split(args.recorder_args)]  # fmt: skip
        procs['recorder'] = start_node(
            'uosc_ros.nodes.recorder_node', rec_args, env, trace_dir / 'recorder.log', None
        )
    rclpy.init()
    node = rclpy.create_node('bench_e2e')
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    diag: dict[str, dict[str, str]] = {}

    def on_diag(msg: DiagnosticArray) -> None:
        for status in msg.status:
            key = 'controller' if status.name.startswith('uosc_controller') else 'emulator'
            diag[key] = {kv.key: kv.value for kv in status.values}

    node.create_subscription(DiagnosticArray, '/diagnostics', on_diag, 10)
    markers = [0]
    if args.markers:
        from visualization_msgs.msg import MarkerArray

        from uosc_ros.nodes.live_view import markers_qos

        def on_markers(_: bytes) -> None:
            markers[0] += 1

        node.create_subscription(
            MarkerArray, '/uosc_controller/markers', on_markers, markers_qos(), raw=True
        )
    fail = node.create_client(SetBool, '/arm_emulator/fail/RShSag')

    def spin_for(seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=min(0.05, max(end - time.monotonic(), 0.0)))

    def flowing() -> bool:
        ctl, emu = diag.get('controller', {}), diag.get('emulator', {})
        return int(ctl.get('ticks', '0')) > 100 and float(emu.get('fresh_share', '0')) > 0.5

    out: dict[str, Any] = {}
    try:
        deadline = time.monotonic() + 90.0
        while not flowing():
            if time.monotonic() > deadline or any(p.poll() is not None for p in procs.values()):
                raise RuntimeError(f'the loop does not run; logs in {trace_dir}')
            spin_for(0.1)
        if not fail.wait_for_service(timeout_sec=10.0):
            raise RuntimeError('no /arm_emulator/fail/RShSag service')
        spin_for(args.warmup)
        ps = {name: psutil.Process(procs[name].pid) for name in (*NODES, 'recorder')
              if name in procs}  # fmt: skip
        start = {name: process_sample(p) for name, p in ps.items()}
        threads0 = {name: thread_sample(p) for name, p in ps.items()}
        profilers = start_profilers(args.profile, ps, args.seconds) if args.profile else []
        probe = subprocess.Popen(
            [sys.executable, str(REPO / 'benchmarks' / 'wakeup_probe.py'),
             '--seconds', str(args.seconds)],
            stdout=subprocess.PIPE,
        )  # fmt: skip
        t0_ns, t0 = time.time_ns(), time.monotonic()
        markers0 = markers[0]
        spin_for(args.fail_at)
        future = fail.call_async(SetBool.Request(data=True))
        fail_ns = time.time_ns()
        spin_for(max(args.seconds - (time.monotonic() - t0), 0.0))
        t1_ns, t1 = time.time_ns(), time.monotonic()
        end = {name: process_sample(p) for name, p in ps.items()}
        threads1 = {name: thread_sample(p) for name, p in ps.items()}
        if not (future.done() and future.result() is not None and future.result().success):
            raise RuntimeError('the fail service call did not succeed')
        wall = t1 - t0
        for profiler in profilers:
            profiler.wait(timeout=60.0)
        probe_out, _ = probe.communicate(timeout=60.0)
        out['probe'] = json.loads(probe_out.decode().strip().splitlines()[-1])
        for name in ps:
            out[name] = {
                'cpu_share': (end[name][0] - start[name][0]) / wall,
                'rss_start_mb': start[name][1] / 2**20,
                'rss_end_mb': end[name][1] / 2**20,
                'rss_growth_mb': (end[name][1] - start[name][1]) / 2**20,
                'threads': {
                    thread: (cpu - threads0[name].get(thread, 0.0)) / wall
                    for thread, cpu in sorted(threads1[name].items(), key=lambda kv: -kv[1])
                },
            }
        out['window_ns'] = (t0_ns, t1_ns)
        out['markers_hz'] = (markers[0] - markers0) / wall
        out['fail_ns'] = fail_ns
        out['diagnostics'] = diag
    finally:
        for proc in procs.values():
            stop_node(proc)
        executor.shutdown()
        if 'listener' in procs:
            out['listener'] = listener_counts(trace_dir / 'listener.log')
        node.destroy_node()
        rclpy.try_shutdown()
    return out


NODES = ('emulator', 'controller')


def start_profilers(
    directory: Path, ps: dict[str, psutil.Process], seconds: float
) -> list[subprocess.Popen[bytes]]:
    """py-spy on each node for ``seconds``: raw collapsed stacks per thread, sampled at
    250 Hz without pausing the process (``--nonblocking``), in ``directory/<node>.txt``;
    ``UOSC_PY_SPY_ARGS`` adds options (``--native`` for the C/C++ frames)."""
    directory.mkdir(parents=True, exist_ok=True)
    py_spy = Path(sys.executable).with_name('py-spy')
    extra = shlex.split(os.environ.get('UOSC_PY_SPY_ARGS', ''))  # e.g. '--native'
    procs = []
    for name, p in ps.items():
        cmd = [str(py_spy), 'record', '--format', 'raw', '--rate', '250', '--nonblocking',
               '--threads', '--duration', str(int(seconds)), '--pid', str(p.pid),
               '--output', str(directory / f'{name}.txt'), *extra]  # fmt: skip
        log = (directory / f'{name}.log').open('wb')
        procs.append(subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=log))
    return procs


def listener_counts(log: Path) -> dict[str, Any]:
    """The JSON line the listener printed at exit (empty if it printed none)."""
    for line in reversed(log.read_text(errors='replace').splitlines()):
        if line.startswith('{'):
            counts: dict[str, Any] = json.loads(line)
            return counts
    return {}


def analyse(trace_dir: Path, window_ns: tuple[int, int]) -> dict[str, Any]:
    """Rates, latency, freshness and gaps inside ``window_ns`` from the node traces."""
    t0, t1 = window_ns
    seconds = (t1 - t0) * 1e-9
    ctl = np.load(trace_dir / 'uosc_controller.npz')
    steps = np.load(trace_dir / 'arm_emulator_steps.npz')
    cmds = np.load(trace_dir / 'arm_emulator_commands.npz')
    # Torque → the controller tick that computed it (bit-exact; duplicates are ambiguous).
    source: dict[bytes, int] = {}
    ambiguous: set[bytes] = set()
    ctl_tau = np.ascontiguousarray(ctl['tau'])
    for i in range(ctl_tau.shape[0]):
        key = ctl_tau[i].tobytes()
        if key in source:
            ambiguous.add(key)
        source[key] = i
    cmd_tau = np.ascontiguousarray(cmds['tau'])
    cmd_tick = np.full(cmd_tau.shape[0], -1, dtype=np.int64)
    for j in range(cmd_tau.shape[0]):
        key = cmd_tau[j].tobytes()
        if key in source and key not in ambiguous:
            cmd_tick[j] = source[key]
    matched = cmd_tick >= 0
    cmd_stamp = np.where(matched, ctl['stamp_ns'][np.maximum(cmd_tick, 0)], -1)

    # Commands received in the window: latency and its parts.
    rx = cmds['rx_ns']
    in_cmd = (rx >= t0) & (rx < t1)
    sel = in_cmd & matched
    tick = cmd_tick[sel]
    latency = rx[sel] - cmd_stamp[sel]
    js_delivery = ctl['rx_ns'][tick] - ctl['stamp_ns'][tick]
    compute = ctl['cmd_ns'][tick] - ctl['rx_ns'][tick]
    cmd_delivery = rx[sel] - ctl['cmd_ns'][tick]
    terms = ctl['done_ns'][tick] - ctl['cmd_ns'][tick]
    callback = ctl['done_ns'][tick] - ctl['rx_ns'][tick]
    gaps = np.diff(rx[in_cmd])

    # Physics steps in the window: which state did the applied command come from?
    stamp = steps['stamp_ns']
    in_step = np.flatnonzero((stamp >= t0) & (stamp < t1))
    in_step = in_step[in_step >= 1]
    applied = steps['commands'][in_step] - 1  # index of the command applied at the step
    fresh = steps['fresh'][in_step] == 1
    has_cmd = (applied >= 0) & (applied < cmd_stamp.shape[0])
    src = np.where(has_cmd, cmd_stamp[np.clip(applied, 0, None)], -1)
    preceding = fresh & (src == stamp[in_step - 1])
    stale_run, longest_stale = 0, 0
    for f in fresh:
        stale_run = 0 if f else stale_run + 1
        longest_stale = max(longest_stale, stale_run)
    intervals = np.diff(stamp[in_step])
    ctl_in = (ctl['rx_ns'] >= t0) & (ctl['rx_ns'] < t1)
    return {
        'seconds': seconds,
        'physics_rate_hz': in_step.size / seconds,
        'controller_rate_hz': int(ctl_in.sum()) / seconds,
        'commands_rate_hz': int(in_cmd.sum()) / seconds,
        'steps': int(in_step.size),
        'commands': int(in_cmd.sum()),
        'unmatched_commands': int((in_cmd & ~matched).sum()),
        'ambiguous_torques': len(ambiguous),
        'preceding_share': float(preceding.mean()) if preceding.size else float('nan'),
        'fresh_share': float(fresh.mean()) if fresh.size else float('nan'),
        'longest_stale_steps': int(longest_stale),
        'max_gap_ms': float(gaps.max()) * 1e-6 if gaps.size else float('inf'),
        'gaps_over_5ms': int((gaps > 5 * STEP_NS).sum()),
        'step_interval_max_ms': float(intervals.max()) * 1e-6 if intervals.size else float('nan'),
        'late_steps': int((intervals > 1.5 * STEP_NS).sum()),
        'latency_us': quantiles_us(latency),
        'js_delivery_us': quantiles_us(js_delivery),
        'compute_us': quantiles_us(compute),
        'terms_us': quantiles_us(terms),
        'callback_us': quantiles_us(callback),
        'cmd_delivery_us': quantiles_us(cmd_delivery),
        'js_publish_us': quantiles_us(steps['pub_ns'][in_step] - stamp[in_step]),
    }


def verdicts(result: dict[str, Any]) -> dict[str, tuple[float, float, bool]]:
    """Target name → (value, limit, met) of issue 15, from the loop and the floor."""
    a, floor = result['analysis'], result.get('floor')
    per = {'emulator': a['physics_rate_hz'], 'controller': a['controller_rate_hz']}
    cpu = {n: 1e6 * result[n]['cpu_share'] / max(per[n], 1e-9) for n in NODES}
    out: dict[str, tuple[float, float, bool]] = {}
    if floor is not None:
        margin = SHARE_MARGIN_LISTENER if result['listener'] else SHARE_MARGIN
        share_min = floor['within_1ms_share'] - margin
        out['preceding_share'] = (a['preceding_share'], share_min,
                                  a['preceding_share'] >= share_min)  # fmt: skip
        p99_max = LATENCY_RATIO * floor['rtt_p99_us']
        p99 = a['latency_us']['p99']
        out['latency_p99_us'] = (p99, p99_max, p99 <= p99_max)
    out['max_gap_ms'] = (a['max_gap_ms'], MAX_GAP_MS, a['max_gap_ms'] <= MAX_GAP_MS)
    out['cpu_controller_us'] = (cpu['controller'], CPU_CONTROLLER_US,
                                cpu['controller'] <= CPU_CONTROLLER_US)  # fmt: skip
    out['cpu_emulator_us'] = (cpu['emulator'], CPU_EMULATOR_US,
                              cpu['emulator'] <= CPU_EMULATOR_US)  # fmt: skip
    growth = max(result[n]['rss_growth_mb'] for n in NODES)
    out['rss_growth_mb'] = (growth, RSS_GROWTH_MB, growth < RSS_GROWTH_MB)
    return out


def report(result: dict[str, Any]) -> str:
    """The figures as a Markdown block: the loop's, the floor's beside them, the targets."""
    a, floor = result['analysis'], result.get('floor') or {}
    met = verdicts(result)

    def mark(key: str) -> str:
        if key not in met:
            return ''
        value, limit, ok = met[key]
        return f'{"met" if ok else "**not met**"} (limit {limit:.4g})'

    nan = float('nan')
    lines = [
        f'window {a["seconds"]:.1f} s, RShSag failed at {result["fail_at"]:.1f} s; '
        f'load average before {result["load_before"]}, after {result["load_after"]}; '
        f'pinned: {result["pin"]}; listener: {result["listener"]} '
        f'(optional topics: {result.get("listen_side", False)}); '
        f'controller args: {result["controller_args"] or "-"}; '
        f'emulator args: {result["emulator_args"] or "-"}; nodes from: {result["nodes_from"]}; '
        f'markers subscribed here: {result["markers"]}; recorder: {result["record"]}',
        '',
        '| figure | loop | floor | target |',
        '| --- | --- | --- | --- |',
        f'| physics rate [Hz] | {a["physics_rate_hz"]:.1f} | | |',
        f'| controller rate (answered states) [Hz] | {a["controller_rate_hz"]:.1f} | | |',
        f'| commands received by the emulator [Hz] | {a["commands_rate_hz"]:.1f} | '
        f'{1e3 * floor.get("received_share", nan):.1f} | |',
        f"| steps using the preceding state's command (floor: answered within 1 ms) | "
        f'{a["preceding_share"]:.2%} | {floor.get("within_1ms_share", nan):.2%} | '
        f'{mark("preceding_share")} |',
        f'| steps applying a fresh command | {a["fresh_share"]:.2%} | | |',
        f'| longest gap without a fresh command [ms] | {a["max_gap_ms"]:.2f} | | '
        f'{mark("max_gap_ms")} |',
        f'| gaps > 5 ms | {a["gaps_over_5ms"]} | | |',
        f'| longest run of stale steps | {a["longest_stale_steps"]} | | |',
        f'| longest physics step interval [ms] | {a["step_interval_max_ms"]:.2f} | | |',
        f'| physics steps > 1.5 ms after the previous | {a["late_steps"]} | | |',
        f'| unmatched / ambiguous commands | {a["unmatched_commands"]} / '
        f'{a["ambiguous_torques"]} | | |',
    ]
    for label, key in (
        ('state → command at the emulator (floor: round trip)', 'latency_us'),
        ('  joint-state delivery', 'js_delivery_us'),
        ('  controller: receive → command published', 'compute_us'),
        ('  command delivery', 'cmd_delivery_us'),
        ('controller: after the command (eq. 25 topics, ...)', 'terms_us'),
        ('controller: whole callback', 'callback_us'),
        ('emulator: joint-state publish', 'js_publish_us'),
    ):
        q = a[key]
        ref = (
            f'{floor.get("rtt_p50_us", nan):.0f} / {floor.get("rtt_p99_us", nan):.0f} / '
            f'{floor.get("rtt_max_us", nan):.0f}'
            if key == 'latency_us'
            else ''
        )
        target = f' {mark("latency_p99_us")} (p99)' if key == 'latency_us' else ''
        lines.append(
            f'| {label} p50 / p99 / max [µs] | '
            f'{q["p50"]:.0f} / {q["p99"]:.0f} / {q["max"]:.0f} | {ref} |{target} |'
        )
    floor_cpu = {
        'emulator': floor.get('cpu_publisher', nan),
        'controller': floor.get('cpu_echo', nan),
    }
    for name in NODES:
        p = result[name]
        key = f'cpu_{name}_us'
        unit = 'step' if name == 'emulator' else 'answered state'
        lines += [
            f'| {name} CPU [% of one core] | {100 * p["cpu_share"]:.0f} | '
            f'{100 * floor_cpu[name]:.0f} | |',
            f'| {name} CPU per {unit} [µs] | {met[key][0]:.0f} | '
            f'{1e3 * floor_cpu[name]:.0f} | {mark(key)} |',
            f'| {name} RSS start → end [MB] (growth) | {p["rss_start_mb"]:.1f} → '
            f'{p["rss_end_mb"]:.1f} ({p["rss_growth_mb"]:+.2f}) | | < +{RSS_GROWTH_MB:g} |',
        ]
    if result['markers'] or result['record']:
        build = result['diagnostics'].get('controller', {}).get('marker_build_us', '-')
        lines.append(
            f'| markers received here [Hz], controller build mean [µs] | '
            f'{result["markers_hz"]:.1f}, {build} | | ≤ 30 Hz |'
        )
    if 'recorder' in result:
        p = result['recorder']
        lines += [
            f'| recorder CPU [% of one core] | {100 * p["cpu_share"]:.0f} | | |',
            f'| recorder RSS start → end [MB] (growth) | {p["rss_start_mb"]:.1f} → '
            f'{p["rss_end_mb"]:.1f} ({p["rss_growth_mb"]:+.2f}) | | |',
            f'| recording: messages, size [MB] | {result["recording"]} | | |',
        ]
    if result.get('listener_counts'):
        c = result['listener_counts']
        seconds = max(float(c.get('seconds', 0.0)), 1e-9)
        lines.append(
            f'| listener: joint states / commands / optional topics received [Hz] | '
            f'{c.get("joint_states", 0) / seconds:.0f} / '
            f'{c.get("commands", 0) / seconds:.0f} / {c.get("side", 0) / seconds:.0f} | | |'
        )
    for name in NODES:
        busy = [f'{t} {100 * c:.0f}' for t, c in result[name]['threads'].items() if c >= 0.005]
        lines.append(f'\n{name} threads [% of one core]: ' + ', '.join(busy))
    if result.get('probe'):
        p = result['probe']
        lines.append(
            f'\nwake-up probe (a thread at SCHED_FIFO: {p["fifo"]} sleeping to 1 ms deadlines '
            f'through the window): lateness p50 / p99 / max {p["p50_us"]:.0f} / '
            f'{p["p99_us"]:.0f} / {p["max_us"]:.0f} µs, {p["over_2ms"]} wake-ups > 2 ms, '
            f'{p["over_5ms"]} > 5 ms'
        )
    n_met = sum(ok for _, _, ok in met.values())
    lines.append(f'\ntargets met: {n_met} of {len(met)}')
    return '\n'.join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--seconds', type=float, default=30.0, help='measured window [s]')
    parser.add_argument('--fail-at', type=float, default=10.0, help='RShSag fails at [s]')
    parser.add_argument('--warmup', type=float, default=2.0, help='running before the window')
    parser.add_argument('--pin', action='store_true', help='emulator on CPU 0, controller on 1')
    parser.add_argument('--listener', action='store_true',
                        help='one more process on the states and the commands')  # fmt: skip
    parser.add_argument('--listen-side', action='store_true',
                        help='the listener also takes the optional topics')  # fmt: skip
    parser.add_argument('--floor-seconds', type=float, default=20.0,
                        help='DDS floor run before the loop [s]; 0 skips it')  # fmt: skip
    parser.add_argument('--controller-args', default='', help="e.g. '-p mode:=qp'")
    parser.add_argument('--emulator-args', default='')
    parser.add_argument('--nodes-from', type=Path, default=REPO,
                        help='source tree whose nodes run (default: this one)')  # fmt: skip
    parser.add_argument('--profile', type=Path, help='py-spy both nodes into this directory')
    parser.add_argument('--json', type=Path, help='also write the figures here')
    parser.add_argument('--keep', type=Path, help='keep traces and logs in this directory')
    parser.add_argument('--record', action='store_true', help='run the MCAP recorder beside')
    parser.add_argument('--recorder-args', default='', help="e.g. '-p compression:=none'")
    parser.add_argument('--markers', action='store_true', help='subscribe to ~/markers here')
    args = parser.parse_args(argv)
    args.nodes_from = args.nodes_from.resolve()
    floor = None
    if args.floor_seconds > 0:
        from benchmarks.bench_dds_floor import run_floor

        floor = run_floor(args.floor_seconds)
    load = ', '.join(f'{x:.2f}' for x in os.getloadavg())
    with tempfile.TemporaryDirectory(prefix='bench_e2e_') as tmp:
        trace_dir = args.keep or Path(tmp)
        trace_dir.mkdir(parents=True, exist_ok=True)
        loop = run_loop(args, trace_dir)
        recording = ''
        if args.record:
            from uosc_ros.recording.mcap_read import read_messages

            mcap_file = trace_dir / 'recording.mcap'
            contents = read_messages(mcap_file, decode=False)
            recording = (
                f'{len(contents.messages)}, {mcap_file.stat().st_size / 2**20:.1f}'
                f'{"" if contents.complete else " (not finished)"}'
            )
        result = {
            **loop,
            'recording': recording,
            'analysis': analyse(trace_dir, loop['window_ns']),
            'floor': floor,
            'fail_at': args.fail_at,
            'pin': args.pin,
            'markers': args.markers,
            'record': args.record,
            'listener': args.listener or args.listen_side,
            'listen_side': args.listen_side,
            'listener_counts': loop.get('listener'),
            'controller_args': args.controller_args,
            'emulator_args': args.emulator_args,
            'nodes_from': str(args.nodes_from),
            'load_before': load,
            'load_after': ', '.join(f'{x:.2f}' for x in os.getloadavg()),
        }
    result['verdicts'] = verdicts(result)
    print(report(result))
    if args.json:
        args.json.write_text(json.dumps(result, indent=2, default=str))
    return 0


if __name__ == '__main__':
    sys.exit(main())
