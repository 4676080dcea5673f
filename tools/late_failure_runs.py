#!/usr/bin/env python3
"""The recovery when a failure is known late: offline, deterministic.

COMAN+ at rest at q₀ (the recovery tests' posture), one joint failing at 0.3 s, the core
told ``delay`` later (the fault mask's trip, a detector's delay), re-plans arriving a fixed
``--latency`` after their request (``InlineRecovery``: the results do not depend on this
machine's speed). Prints, per joint and delay, the hand's RMS, peak and final distance
[cm] from the target over ``--seconds`` after the failure, and whether the plan
precomputed at rest was taken late (``uosc_ros.reactions.late_failure``) — with
``--from-scratch`` it never is, as before that module: a first plan from the state the
failure is known in, after its solve time. docs/recovery.md § "A failure known late".

    python tools/late_failure_runs.py --joints RElbj RWrj1 --delays 0 0.02 0.05 0.1
"""

from __future__ import annotations

import argparse

import numpy as np

from uosc_ros.config import load_controller_config
from uosc_ros.emulator.arm import ArmEmulator
from uosc_ros.emulator.config import EmulatorConfig
from uosc_ros.factory import build_core
from uosc_ros.reactions import late_failure
from uosc_ros.reactions.plan_clock import FixedLatency
from uosc_ros.reactions.recovery_policy import RecoveryPolicy
from uosc_ros.reactions.sources import InlineRecovery
from uosc_ros.types import TaskTarget

Q0 = (0.56, -0.2, 0.0, -1.0, 0.0, 0.0, 0.0)  # [rad]
FAIL_AT = 0.3  # [s]
DT = 1e-3  # [s]


def run(joint: str, delay: float, latency: float, seconds: float) -> tuple[np.ndarray, str]:
    """Hand errors [m] after the failure, and what the source did at the announcement."""
    config = load_controller_config(
        mode='dynamics_qp', osc={'kpj': 0.0}, fault_plan={'enabled': True, 'kind': 'recovery'},
        dynamics_qp={'task_weight': (100.0, 100.0, 100.0)},
    )  # fmt: skip
    core = build_core(config, reactions='none')
    source = InlineRecovery(RecoveryPolicy(config, core.model), clock=FixedLatency(latency))
    core.set_reaction_source(source)
    emu = ArmEmulator(EmulatorConfig(initial_q=Q0, watchdog_steps=0))
    x0 = core.model.ee_position(np.array(Q0))
    target = TaskTarget(x0)
    mask = np.zeros(core.model.nv)
    mask[core.model.joint_names.index(joint)] = 1.0
    fail, told = round(FAIL_AT / DT), round((FAIL_AT + delay) / DT)
    errors = []
    from_scratch = False
    try:
        for i in range(round((FAIL_AT + seconds) / DT)):
            if i == fail:
                emu.fail_joint(joint)
            if i == told:
                core.set_fault_mask(mask)
            m = emu.measure()
            emu.set_command(core.step(m.q, m.v, target, i * DT).tau)
            if i == told:
                from_scratch = source.waiting  # no plan in force: the QP alone until it comes
            emu.step()
            if i >= fail:
                errors.append(float(np.linalg.norm(emu.ee_position() - x0)))
    finally:
        emu.close()
    late = source.late
    what = (
        ('from scratch' if from_scratch else 'the plan precomputed at rest, on time')
        if late is None
        else f'precomputed plan taken {1e3 * late.late:.0f} ms late (swing {late.swing:.1f}, '
        f'all joints {late.distance:.1f} tolerances off)'
    )
    return np.array(errors), what


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--joints', nargs='+', default=['RElbj', 'RWrj1'])
    parser.add_argument('--delays', nargs='+', type=float, default=[0.0, 0.02, 0.05, 0.1])
    parser.add_argument('--latency', type=float, default=0.5, help='re-plan latency [s]')
    parser.add_argument('--seconds', type=float, default=3.0)
    parser.add_argument(
        '--from-scratch',
        action='store_true',
        help='never take the precomputed plan late (the behaviour before)',
    )
    args = parser.parse_args()
    if args.from_scratch:
        late_failure.LateStart.usable = lambda self, basin=0.0: False  # type: ignore[method-assign]
    print('| joint | delay [ms] | RMS [cm] | peak [cm] | final [cm] | at the announcement |')
    print('|---|---|---|---|---|---|')
    for joint in args.joints:
        for delay in args.delays:
            e, what = run(joint, delay, args.latency, args.seconds)
            rms = 100 * float(np.sqrt(np.mean(e**2)))
            print(f'| {joint} | {1e3 * delay:.0f} | {rms:.2f} | {100 * e.max():.2f} | '
                  f'{100 * e[-1]:.2f} | {what} |', flush=True)  # fmt: skip


if __name__ == '__main__':
    main()
