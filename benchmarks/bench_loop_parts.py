"""CPU per call of the two halves of the 1 kHz loop, in one process, no ROS.

``ArmEmulator.set_command`` + ``step`` (what the emulator node does per physics step, less
the publish) and ``ControllerSupervisor.on_joint_state`` (the controller node's callback,
less the message and the publish), in closed loop from the arm at rest, regulation.

    python benchmarks/bench_loop_parts.py [--n 5000]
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

from uosc_ros.config import COMAN_JOINTS, load_controller_config
from uosc_ros.core.controller import ControllerCore
from uosc_ros.emulator.arm import ArmEmulator
from uosc_ros.supervision.supervisor import ControllerSupervisor

WARMUP = 500  # ticks left out of the percentiles


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--n', type=int, default=5000, help='ticks (500 of them warm-up)')
    args = parser.parse_args(argv)
    emu = ArmEmulator()
    sup = ControllerSupervisor(ControllerCore(load_controller_config()))
    sup.warm_up()
    names = list(COMAN_JOINTS)
    n = max(args.n, WARMUP + 10)
    t_emu, t_sup = np.zeros(n), np.zeros(n)
    tau = np.zeros(len(names))
    for i in range(n):
        t0 = time.perf_counter()
        emu.set_command(tau.tolist())  # a message's data field is a sequence
        m = emu.step()
        t1 = time.perf_counter()
        command = sup.on_joint_state(names, m.q.tolist(), m.v.tolist(), m.time)
        t2 = time.perf_counter()
        if command is None:
            raise RuntimeError(f'joint state rejected: {sup.last_rejection}')
        tau = command.tau
        t_emu[i], t_sup[i] = t1 - t0, t2 - t1
    load = ', '.join(f'{x:.2f}' for x in os.getloadavg())
    print(f'load average {load}; {n - WARMUP} ticks after {WARMUP} warm-up\n')
    print('| part | p50 [µs] | p99 [µs] | max [µs] |')
    print('| --- | --- | --- | --- |')
    for name, t in (('ArmEmulator.set_command + step', t_emu),
                    ('ControllerSupervisor.on_joint_state', t_sup)):  # fmt: skip
        p50, p99 = np.percentile(t[WARMUP:], [50, 99]) * 1e6
        print(f'| {name} | {p50:.1f} | {p99:.1f} | {t[WARMUP:].max() * 1e6:.0f} |')
    return 0


if __name__ == '__main__':
    sys.exit(main())
