"""The fault-reaction worker's load while what-if plans are kept fresh (not in CI).

The real worker process (``ReactionWorker``, niced as the node starts it, the packaged
defaults: ``fault_plan.kind: recovery``) is fed healthy ticks at 1 kHz of wall time:
``--seconds`` at rest at q₀ (after its precomputation at rest has finished), then
``--seconds`` of a motion (the shoulder pitch swinging ±0.1 rad at 1 Hz, the hand target
following by forward kinematics). Printed for each phase: the child's CPU time per wall
second (from ``/proc``: 1.0 is one core busy) and, while moving, the what-if requests sent
and answered and the age of each joint's newest what-if plan at the end.

    python benchmarks/bench_what_if_load.py [--seconds 10]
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

from uosc_ros.config import load_controller_config  # noqa: E402
from uosc_ros.core.reaction import ReactionQuery  # noqa: E402
from uosc_ros.model import RobotModel  # noqa: E402
from uosc_ros.reactions.worker import ReactionWorker  # noqa: E402

Q0 = np.array([0.56, -0.2, 0.0, -1.0, 0.0, 0.0, 0.0])


def cpu_seconds(pid: int) -> float:
    """utime + stime of a process [s]."""
    fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def feed(worker: ReactionWorker, model: RobotModel, seconds: float, moving: bool,
         t0: float) -> float:  # fmt: skip
    """Healthy ticks at 1 kHz of wall time; returns the last stamp."""
    healthy = np.zeros(7, dtype=bool)
    start = time.perf_counter()
    stamp = t0
    i = 0
    while time.perf_counter() - start < seconds:
        i += 1
        stamp = t0 + i * 1e-3
        q, v = Q0.copy(), np.zeros(7)
        if moving:
            w = 2.0 * np.pi
            q[0] += 0.1 * np.sin(w * (stamp - t0))
            v[0] = 0.1 * w * np.cos(w * (stamp - t0))
        worker.observe(ReactionQuery(q, v, model.ee_position(q), Q0, healthy, stamp))
        time.sleep(max(0.0, start + i * 1e-3 - time.perf_counter()))
    return stamp


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--seconds', type=float, default=10.0)
    args = parser.parse_args()
    config = load_controller_config()
    model = RobotModel(config.resolved_urdf(), config.ee_frame, list(config.joints))
    worker = ReactionWorker(config)
    try:
        pid = worker._process.pid
        assert pid is not None
        stamp, begin = 0.0, time.perf_counter()
        while worker.diagnostics()['fault_reactions_ready'] != '7/7':
            stamp = feed(worker, model, 1.0, False, stamp)
            if time.perf_counter() - begin > 600:
                raise RuntimeError(f'not ready: {worker.diagnostics()}')
        print(f'precomputed at rest in {time.perf_counter() - begin:.1f} s')
        for phase, moving in (('at rest', False), ('moving', True)):
            cpu, wall = cpu_seconds(pid), time.perf_counter()
            stamp = feed(worker, model, args.seconds, moving, stamp)
            load = (cpu_seconds(pid) - cpu) / (time.perf_counter() - wall)
            print(f'{phase}: worker CPU {load:.2f} core(s) over {args.seconds:.0f} s')
        rotation = worker.rotation
        ages = {
            name: round(stamp - r.stamp, 2)
            for name, single in zip(config.joints, worker.singles(), strict=True)
            if (r := worker.ready.get(single.tobytes())) is not None and np.max(np.abs(r.v)) > 0.05
        }
        print(f'what-if requests sent {rotation.sent}; newest what-if plan age [s]: {ages}')
    finally:
        worker.close()
    return 0


if __name__ == '__main__':
    sys.exit(main())
