"""Time per control tick of the pose task (6 rows) against the position task (3 rows) and
against TSID's SE3 task on 3 and 6 rows, in the same run.

States: uniform inside the joint limits shrunk by 15 % (|q̇| ≤ 0.5 rad/s), every joint
actuated (the pose task runs only then), the target the hand's pose at q₀ = (0.56, −0.2,
0, −1, 0, 0, 0). Rows, each over the same states: ``ControllerCore.step`` in ``osc``,
``qp`` and ``dynamics_qp`` with ``task.space`` position and pose, and pose with
``task.rows`` x y z rx ry (``upright``) (wall time outside the call: model update, the
law, eq. 25, clipping), and TSID 1.7.1 (``.venv-tsid``) with the linear mask, all six rows
and the upright mask (time inside its server: computeProblemData + solve +
getActuatorForces). The rows run interleaved over ``--rounds`` rounds, so that a change
of the machine's load touches every row alike; the ratios are of p50s over the same
states.

Usage: ``python benchmarks/bench_pose_tick.py [--states 4000] [--rounds 5]``
"""

from __future__ import annotations

import argparse
import gc
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

if __package__ in (None, ''):  # run as a script from a source checkout
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from uosc_ros.config import COMAN_JOINTS, load_controller_config
from uosc_ros.core.controller import ControllerCore
from uosc_ros.peers.tsid_client import TsidPeer, TsidSettings, ensure_tsid_env
from uosc_ros.types import TaskTarget

Q0 = np.array([0.56, -0.2, 0.0, -1.0, 0.0, 0.0, 0.0])
MASK = np.zeros(7)
WARMUP = 100


def states(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray, TaskTarget]:
    core = ControllerCore(load_controller_config())
    lim = core.model.limits
    lo, up = lim.lower + 0.15 * (lim.upper - lim.lower), lim.upper - 0.15 * (lim.upper - lim.lower)
    rng = np.random.default_rng(seed)
    placement = core.model.ee_placement(Q0)
    target = TaskTarget(placement.translation, rotation=placement.rotation)
    return rng.uniform(lo, up, (n, 7)), rng.uniform(-0.5, 0.5, (n, 7)), target


Call = Callable[[np.ndarray, np.ndarray], float | None]


UPRIGHT = ['x', 'y', 'z', 'rx', 'ry']  # task.rows of the "upright" rows (5 of the pose)


def core_call(mode: str, space: str, target: TaskTarget) -> Call:
    task: dict[str, object] = (
        {'space': 'pose', 'rows': UPRIGHT} if space == 'upright' else {'space': space}
    )
    config = load_controller_config(mode=mode, task=task, osc={'posture': tuple(Q0)},
                                    fault_plan={'enabled': False})  # fmt: skip
    core = ControllerCore(config)
    core.warm_up()

    def call(q: np.ndarray, v: np.ndarray) -> None:
        core.step(q, v, target)

    return call


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--states', type=int, default=4000)
    parser.add_argument('--rounds', type=int, default=5)
    args = parser.parse_args()
    ensure_tsid_env()
    qs, vs, target = states(args.states)
    calls: dict[str, Call] = {}
    for mode in ('osc', 'qp', 'dynamics_qp'):
        for space in ('position', 'pose', 'upright'):
            calls[f'{mode} {space}'] = core_call(mode, space, target)
    mask = {'position': (), 'pose': (), 'upright': (1.0, 1.0, 1.0, 1.0, 1.0, 0.0)}
    peers = {
        task: TsidPeer(
            TsidSettings(
                joints=COMAN_JOINTS,
                posture=tuple(Q0),
                task='position' if task == 'position' else 'pose',
                mask=mask[task],
            )
        )  # fmt: skip
        for task in ('position', 'pose', 'upright')
    }
    for task, peer in peers.items():
        calls[f'tsid {task}'] = lambda q, v, p=peer: p.solve(q, v, target, MASK)[1]
    times: dict[str, list[float]] = {name: [] for name in calls}
    try:
        for call in calls.values():
            for i in range(WARMUP):
                call(qs[i], vs[i])
        for r in range(args.rounds):
            for name, call in calls.items():
                gc.collect()
                for i in range(qs.shape[0]):
                    t0 = time.perf_counter()
                    inner = call(qs[i], vs[i])
                    times[name].append(time.perf_counter() - t0 if inner is None else inner)
            print(f'round {r + 1}/{args.rounds} done', flush=True)
    finally:
        for peer in peers.values():
            peer.close()
    p50 = {name: float(np.median(t)) for name, t in times.items()}
    print(f'\n{args.states} states x {args.rounds} rounds, every joint actuated')
    print(f'{"row":22s} {"p50 µs":>8s} {"p99 µs":>8s} {"/position":>10s} {"/tsid pose":>11s}')
    for name, t in times.items():
        base = name.rsplit(' ', 1)[0] + ' position'
        p99 = float(np.percentile(t, 99))
        print(f'{name:22s} {p50[name] * 1e6:8.1f} {p99 * 1e6:8.1f} '
              f'{p50[name] / p50[base]:10.2f} {p50[name] / p50["tsid pose"]:11.2f}')  # fmt: skip


if __name__ == '__main__':
    main()
