"""Time of one control tick of the core on random COMAN+ arm states.

A tick is what the controller does per measurement in ``osc`` mode:
``RobotModel.update`` (CRBA, RNEA, Jacobian, J̇q̇) then ``UnderactuatedOsc.terms`` (eq. 4–14),
``torque`` (eq. 16) and ``decompose`` (eq. 25). The parts are timed separately inside the
same loop, with one preallocated state reused as in the controller. Random q uniform within
the joint limits, q̇ ~ U(−2, 2) rad/s, ẍ* ~ U(−5, 5) m/s², q̈₀ ~ U(−5, 5) rad/s²; a warm-up
(compilation of the numba kernels, caches) is excluded. Reported [µs]: p50 / p99 / max, for
all joints actuated and with the shoulder pitch (RShSag) failed.

``--idle-us D`` waits D µs between ticks, as the controller node does between two joint
states (``--idle sleep``, the core may go idle) or spinning (``--idle busy``): on this VM a
tick after a 1 ms sleep takes about twice as long as one right after the previous.

    python benchmarks/bench_tick.py [--n 10000] [--seed 0] [--idle-us 900 --idle sleep]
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
from uosc_ros.model import RobotModel
from uosc_ros.osc.terms import UnderactuatedOsc
from uosc_ros.types import Actuation

WARMUP = 500  # ticks run before timing


def percentiles(ns: np.ndarray) -> tuple[float, float, float]:
    """p50, p99, max in µs of durations given in ns."""
    us = ns * 1e-3
    return float(np.percentile(us, 50)), float(np.percentile(us, 99)), float(us.max())


def run(
    model: RobotModel,
    osc: UnderactuatedOsc,
    actuation: Actuation,
    n: int,
    seed: int,
    idle_us: float = 0.0,
    idle: str = 'sleep',
) -> dict[str, np.ndarray]:
    """Time n ticks; per tick durations [ns] of update, OSC (terms + torque + decompose), total."""
    rng = np.random.default_rng(seed)
    k = model.nv
    q = rng.uniform(model.limits.lower, model.limits.upper, (n + WARMUP, k))
    v = rng.uniform(-2.0, 2.0, (n + WARMUP, k))
    x_dd_ref = rng.uniform(-5.0, 5.0, (n + WARMUP, model.task_dim))
    q_dd_null = rng.uniform(-5.0, 5.0, (n + WARMUP, k))
    state = model.new_state()
    update = np.empty(n, dtype=np.int64)
    control = np.empty(n, dtype=np.int64)
    clock = time.perf_counter_ns
    for i in range(n + WARMUP):
        if idle_us > 0.0:
            if idle == 'sleep':
                time.sleep(idle_us * 1e-6)
            else:
                until = clock() + int(idle_us * 1e3)
                while clock() < until:
                    pass
        t0 = clock()
        model.update(state, q[i], v[i], 0.0)
        t1 = clock()
        terms = osc.terms(state, actuation)
        tau = osc.torque(terms, x_dd_ref[i], q_dd_null[i])
        osc.decompose(state, terms, x_dd_ref[i], tau)
        t2 = clock()
        if i >= WARMUP:
            update[i - WARMUP] = t1 - t0
            control[i - WARMUP] = t2 - t1
    return {'update': update, 'osc': control, 'tick': update + control}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--n', type=int, default=10000, help='timed ticks per case')
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--idle-us', type=float, default=0.0, help='[µs] between ticks')
    parser.add_argument('--idle', choices=['sleep', 'busy'], default='sleep')
    args = parser.parse_args(argv)
    cfg = load_controller_config()
    model = RobotModel(cfg.resolved_urdf(), cfg.ee_frame, list(cfg.joints))
    osc = UnderactuatedOsc(cfg.osc.rcond)
    k = model.nv
    failed = np.zeros(k)
    failed[list(cfg.joints).index('RShSag')] = 1.0
    cases = {
        'all actuated': Actuation.full(k),
        'RShSag failed': Actuation.from_mask(failed, k),
    }
    load = ', '.join(f'{x:.2f}' for x in os.getloadavg())
    print(f'{args.n} random COMAN+ states per case, {WARMUP} warm-up ticks excluded', end='')
    print(f'; {args.idle} {args.idle_us:.0f} µs between ticks' if args.idle_us else '')
    print(f'load average {load} on {os.cpu_count()} CPUs (p99 and max include preemption)\n')
    print('| case | part | p50 [µs] | p99 [µs] | max [µs] |')
    print('| --- | --- | --- | --- | --- |')
    for name, actuation in cases.items():
        times = run(model, osc, actuation, args.n, args.seed, args.idle_us, args.idle)
        for part, label in (
            ('tick', 'tick (update + OSC)'),
            ('update', 'RobotModel.update'),
            ('osc', 'terms + torque + decompose'),
        ):
            p50, p99, worst = percentiles(times[part])
            print(f'| {name} | {label} | {p50:.1f} | {p99:.1f} | {worst:.0f} |')
    return 0


if __name__ == '__main__':
    sys.exit(main())
