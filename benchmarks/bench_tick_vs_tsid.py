"""Time per control tick: the package's controller against TSID and a naive NumPy OSC.

States: a closed loop of ``ControllerCore`` in ``osc`` mode on the pybullet emulator, 20 s
at 1 kHz from q₀ = (0.56, −0.2, 0, −1.0, 0, 0, 0) holding the start point, with RShSag
failed at t = 0.3 s (the recoverable start posture of the paper notes); every measured
(q, q̇) is one state (``--source random`` draws uniform states inside the joint limits
instead). Each row then runs open loop over the same states, with the mask given:

- ``ours osc`` / ``ours qp`` / ``ours dynamics_qp`` (if ``uosc_ros.dynamics_qp`` exists):
  ``ControllerCore.step`` (model update, eq. 4–16, eq. 25, clipping), wall time outside;
- ``tsid``: TSID 1.7.1 in ``.venv-tsid``, time measured inside the server around
  computeProblemData + solve + getActuatorForces (``tsid round trip`` adds the pipes);
- ``naive numpy``: ``uosc_ros.peers.naive_osc.NaiveOsc.compute``.

The ratio column is each row's p50 over TSID's p50 for the same mask. The TSID env is
built on first use (``scripts/setup_tsid_env.sh``).

Usage: ``python benchmarks/bench_tick_vs_tsid.py [--states 20000] [--source emulator]``
"""

from __future__ import annotations

import argparse
import gc
import importlib.util
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

if __package__ in (None, ''):  # run as a script from a source checkout
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from uosc_ros.config import COMAN_JOINTS, load_controller_config
from uosc_ros.core.controller import ControllerCore
from uosc_ros.peers.naive_osc import NaiveOsc
from uosc_ros.peers.tsid_client import TsidPeer, TsidSettings, ensure_tsid_env
from uosc_ros.types import TaskTarget

Q0 = np.array([0.56, -0.2, 0.0, -1.0, 0.0, 0.0, 0.0])  # [rad] RShSag … RWrj2
FAILED_JOINT = 'RShSag'
T_FAIL = 0.3  # [s]
WARMUP = 200  # calls per row not counted


def record_states(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(q, q̇) of n ticks of the failure run on the emulator, and the held point x₀."""
    from uosc_ros.emulator.arm import ArmEmulator
    from uosc_ros.emulator.config import EmulatorConfig

    core = ControllerCore(load_controller_config(mode='osc', osc={'posture': tuple(Q0)}))
    core.warm_up()
    qs, vs = np.zeros((n, Q0.size)), np.zeros((n, Q0.size))
    with ArmEmulator(EmulatorConfig(initial_q=tuple(Q0))) as emu:
        meas = emu.reset(Q0)
        target = TaskTarget(emu.ee_position())
        for i in range(n):
            if i == int(round(T_FAIL / emu.config.dt)):
                emu.fail_joint(FAILED_JOINT)
                core.set_fault_mask(emu.fault_mask)
            qs[i], vs[i] = meas.q, meas.v
            emu.set_command(core.step(meas.q, meas.v, target, meas.time).tau)
            meas = emu.step()
    return qs, vs, target.x


def random_states(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """n uniform states inside the joint limits (|q̇| ≤ 1 rad/s), and x₀ of Q0."""
    core = ControllerCore(load_controller_config())
    core.warm_up()
    lim = core.model.limits
    rng = np.random.default_rng(seed)
    qs = rng.uniform(lim.lower, lim.upper, size=(n, Q0.size))
    vs = rng.uniform(-1.0, 1.0, size=(n, Q0.size))
    return qs, vs, core.model.ee_position(Q0)


def time_row(call: Callable[[int], float | None], n: int) -> np.ndarray:
    """Seconds per call; ``call(i)`` may return its own measured time (else wall time)."""
    for i in range(min(WARMUP, n)):
        call(i)
    gc.collect()
    out = np.zeros(n)
    for i in range(n):
        t0 = time.perf_counter()
        inner = call(i)
        out[i] = time.perf_counter() - t0 if inner is None else inner
    return out


def core_row(
    mode: str, mask: np.ndarray, qs: np.ndarray, vs: np.ndarray, target: TaskTarget
) -> np.ndarray:
    """Wall time of ``ControllerCore.step`` in ``mode`` over the states."""
    core = ControllerCore(load_controller_config(mode=mode, osc={'posture': tuple(Q0)}))
    core.warm_up()
    core.set_fault_mask(mask)

    def call(i: int) -> None:
        core.step(qs[i], vs[i], target)

    return time_row(call, qs.shape[0])


def naive_row(mask: np.ndarray, qs: np.ndarray, vs: np.ndarray, target: TaskTarget) -> np.ndarray:
    """Wall time of the naive NumPy OSC over the states."""
    naive = NaiveOsc(posture=Q0)

    def call(i: int) -> None:
        naive.compute(qs[i], vs[i], target, mask)

    return time_row(call, qs.shape[0])


def tsid_row(
    mask: np.ndarray, qs: np.ndarray, vs: np.ndarray, target: TaskTarget
) -> tuple[np.ndarray, np.ndarray, dict[str, int]]:
    """TSID's time inside the server, the client's round trip, and the status counts."""
    n = qs.shape[0]
    round_trip = np.zeros(n)
    statuses: dict[str, int] = {}
    with TsidPeer(TsidSettings(joints=COMAN_JOINTS, posture=tuple(Q0))) as peer:

        def call(i: int) -> float:
            _, inner = peer.solve(qs[i], vs[i], target, mask)
            round_trip[i] = peer.round_trip_time
            statuses[peer.status] = statuses.get(peer.status, 0) + 1
            return inner

        inner = time_row(call, n)
    return inner, round_trip, statuses


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--states', type=int, default=20000)
    parser.add_argument('--source', choices=('emulator', 'random'), default='emulator')
    args = parser.parse_args()
    ensure_tsid_env()
    n = args.states
    t0 = time.perf_counter()
    qs, vs, x0 = record_states(n) if args.source == 'emulator' else random_states(n)
    print(f'{n} states from {args.source} ({time.perf_counter() - t0:.1f} s to make)')
    target = TaskTarget(x0)
    masks = {'none': np.zeros(Q0.size), FAILED_JOINT: np.eye(Q0.size)[0]}
    modes = ['osc', 'qp'] + (
        ['dynamics_qp'] if importlib.util.find_spec('uosc_ros.dynamics_qp') else []
    )
    rows: list[tuple[str, str, np.ndarray]] = []
    for mask_name, mask in masks.items():
        for mode in modes:
            try:
                rows.append((f'ours {mode}', mask_name, core_row(mode, mask, qs, vs, target)))
            except Exception as exc:  # a mode under development must not stop the others
                print(f'ours {mode} (mask {mask_name}) skipped: {exc!r}')
        rows.append(('naive numpy', mask_name, naive_row(mask, qs, vs, target)))
        inner, round_trip, statuses = tsid_row(mask, qs, vs, target)
        rows.append(('tsid', mask_name, inner))
        rows.append(('tsid round trip', mask_name, round_trip))
        print(f'TSID statuses, mask {mask_name} (warm-up included): {statuses}')
    tsid_p50 = {m: float(np.median(t)) for name, m, t in rows if name == 'tsid'}
    header = ('row', 'failed', 'p50 µs', 'p99 µs', 'max µs', '/tsid p50')
    print('\n{:18s} {:7s} {:>8s} {:>8s} {:>9s} {:>9s}'.format(*header))
    for name, mask_name, t in rows:
        p50, p99, mx = (float(np.percentile(t, p)) for p in (50, 99, 100))
        print(
            f'{name:18s} {mask_name:7s} {p50 * 1e6:8.1f} {p99 * 1e6:8.1f} {mx * 1e6:9.1f} '
            f'{p50 / tsid_p50[mask_name]:9.2f}'
        )


if __name__ == '__main__':
    main()
