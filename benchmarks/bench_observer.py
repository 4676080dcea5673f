"""Cost per 1 kHz tick of the failure detector (uosc_ros.detection), beside the controller.

The states come from a closed loop recorded first (ControllerCore ``osc`` on the pybullet
arm at q0, no timing): 1 s quiet, a 20 N push at the hand for 0.5 s, then RShSag failing
silently (the detector tells the core). The timed loop replays it: ``RobotModel.update``
fills the state as the controller does (not timed), then each part is timed on that state:

- ``MomentumObserver.update``: the residual alone;
- ``FaultDetector.step``: residual, smoothing, thresholds, isolation, persistence, and on
  the latch tick the change-point fit of the delivered fraction.

Reported [µs]: p50 / p99 / max over the quiet ticks, the push ticks (the isolation's least
squares run every tick) and all ticks, after a warm-up pass over the whole recording.

    python benchmarks/bench_observer.py [--repeat 5]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

if __package__ in (None, ''):  # run as a script from a source checkout
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from uosc_ros.config import load_controller_config
from uosc_ros.core.controller import ControllerCore
from uosc_ros.detection import DetectionConfig, FaultDetector, MomentumObserver
from uosc_ros.emulator.arm import ArmEmulator
from uosc_ros.emulator.config import EmulatorConfig
from uosc_ros.trajectory import HoldPosition

DT = 1e-3
Q0 = (0.56, -0.2, 0.0, -1.0, 0.0, 0.0, 0.0)
PUSH_ON, PUSH_OFF, T_FAIL, T_END = 1.0, 1.5, 2.0, 2.5  # [s]


def record() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """q, v, the command of each tick and whether a push acts (closed loop, not timed)."""
    core = ControllerCore(load_controller_config(mode='osc', fault_plan={'enabled': False}))
    core.warm_up()
    detector = FaultDetector(core.model.nv, core.model.limits, DetectionConfig())
    n = int(round(T_END / DT))
    q, v, tau = np.zeros((n, 7)), np.zeros((n, 7)), np.zeros((n, 7))
    push = np.zeros(n, dtype=bool)
    target = HoldPosition(core.model.ee_position(np.array(Q0))).sample(0.0)
    with ArmEmulator(EmulatorConfig(initial_q=Q0)) as emu:
        tau_prev = np.zeros(7)
        for i in range(n):
            t = i * DT
            if i == int(round(T_FAIL / DT)):
                emu.fail_joint('RShSag')
            push[i] = PUSH_ON <= t < PUSH_OFF
            emu.set_external_force((0.0, 12.0, -16.0) if push[i] else (0.0, 0.0, 0.0))
            q[i], v[i] = emu.true_q_v()
            out = core.step(q[i], v[i], target, stamp=t)
            result = detector.step(core.state, tau_prev, t)
            if result.new_failure is not None:
                core.set_fault_mask(result.mask)
            tau[i] = tau_prev = out.tau
            emu.set_command(out.tau)
            emu.advance()
    return q, v, tau, push


def replay(q: np.ndarray, v: np.ndarray, tau: np.ndarray) -> dict[str, np.ndarray]:
    """Durations [ns] per tick of the observer alone and of the whole detector step."""
    core = ControllerCore(load_controller_config(mode='osc', fault_plan={'enabled': False}))
    core.warm_up()
    model, state = core.model, core.state
    observer = MomentumObserver(model.nv, DetectionConfig().observer_gain, DT)
    detector = FaultDetector(model.nv, model.limits, DetectionConfig())
    n = q.shape[0]
    out = {'observer': np.zeros(n, dtype=np.int64), 'detector': np.zeros(n, dtype=np.int64)}
    clock = time.perf_counter_ns
    zero = np.zeros(model.nv)
    for i in range(n):
        model.update(state, q[i], v[i], i * DT)
        tau_prev = tau[i - 1] if i else zero
        t0 = clock()
        observer.update(state, tau_prev)
        t1 = clock()
        detector.step(state, tau_prev, i * DT)
        t2 = clock()
        out['observer'][i] = t1 - t0
        out['detector'][i] = t2 - t1
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--repeat', type=int, default=5, help='timed passes over the run')
    args = parser.parse_args(argv)
    q, v, tau, push = record()
    replay(q, v, tau)  # warm-up pass
    runs = [replay(q, v, tau) for _ in range(args.repeat)]
    times = {part: np.concatenate([r[part] for r in runs]) for part in runs[0]}
    quiet = np.tile(~push & (np.arange(push.size) < int(T_FAIL / DT)), args.repeat)
    pushed = np.tile(push, args.repeat)
    load = ', '.join(f'{x:.2f}' for x in os.getloadavg())
    print(
        f'{push.size} ticks × {args.repeat} passes; load average {load} on {os.cpu_count()} CPUs'
    )
    print('| part | ticks | p50 [µs] | p99 [µs] | max [µs] |')
    print('| --- | --- | --- | --- | --- |')
    for part in ('observer', 'detector'):
        for label, sel in (('quiet', quiet), ('push', pushed), ('all', np.ones_like(quiet))):
            us = times[part][sel] * 1e-3
            p50, p99 = np.percentile(us, [50, 99])
            print(f'| {part} | {label} | {p50:.1f} | {p99:.1f} | {us.max():.0f} |')
    return 0


if __name__ == '__main__':
    sys.exit(main())
