"""Offline false-alarm run of the failure detector through the node's own supervisor.

The controller node's stack (``factory.build_stack`` with inline reactions: the
``ControllerSupervisor`` with its ``fault_source`` and detector, the core, the reference)
closes the loop on the pybullet arm at 1 kHz in simulated time, fed what the node is fed:
joint states with the drives' reported effort, and the announced ``fault_mask`` after
``--announce-delay`` (the live trip of the mask, default 20 ms). The arm carries an
unmodelled payload (``--payload``, 0.5 kg at the hand) and, with ``--mismatch``, the
robustness experiment's model mismatch and sensor noise.

Episodes of ``--episode`` s follow each other without a reset: random pushes at the hand,
a Fig. 5 triangle in every other episode, one joint failed (announced) a third of the way
in — falls onto stops included — and restored two thirds of the way in, then the operator's
``~/reset``; with ``--silent`` nothing is announced (the drives report their command) and
the latch delay of each failure is printed; the mode alternates between ``osc`` and
``dynamics_qp`` with ``fault_plan.kind: recovery`` (``--modes``). A latch of a joint that
the emulator has not failed at that moment is a false latch. Printed: simulated minutes,
failures, restores, pushes, stop arrivals, and every false latch (time, joint, mode,
episode).

    python tools/false_alarm_run.py [--minutes 10] [--seed 0] [--mismatch] [--payload 0.5]

The recovery's delayed plans arrive after the modelled latency of ``uosc-experiments
recovery`` (``--timing``), so a run repeats tick for tick whatever the machine's load.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

if __package__ in (None, ''):  # run as a script from a source checkout
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from uosc_ros.config import COMAN_JOINTS, load_controller_config  # noqa: E402
from uosc_ros.emulator.arm import ArmEmulator  # noqa: E402
from uosc_ros.emulator.config import EmulatorConfig, ModelMismatch  # noqa: E402
from uosc_ros.experiments.execution_cli import TIMINGS, plan_clock  # noqa: E402
from uosc_ros.factory import build_stack  # noqa: E402
from uosc_ros.reactions.sources import InlineRecovery  # noqa: E402

DT = 1e-3
Q0 = (0.56, -0.2, 0.0, -1.0, 0.0, 0.0, 0.0)
ROBUSTNESS = ModelMismatch(  # the robustness experiment's mismatch and sensor noise
    mass_scale_spread=0.1,
    joint_friction=0.2,
    joint_damping=0.05,
    encoder_noise=1e-4,
    velocity_noise=0.01,
)


@dataclass
class Tally:
    """What one run saw."""

    failures: int = 0
    restores: int = 0
    pushes: int = 0
    triangles: int = 0
    stop_arrivals: int = 0
    true_latches: int = 0
    delays: list[float] = field(default_factory=list)  # [ms] failure to latch
    false_latches: list[dict[str, object]] = field(default_factory=list)


def episode_events(rng: np.random.Generator, length: float) -> dict[str, object]:
    """One episode's schedule: failed joint, failure and restore times, pushes."""
    pushes = []
    t = 0.5
    while True:
        t += rng.uniform(0.3, 2.5)
        span = rng.uniform(0.05, 0.5)
        if t + span > length - 0.5:
            break
        direction = rng.normal(size=3)
        force = rng.uniform(2.0, 30.0) * direction / np.linalg.norm(direction)
        pushes.append((t, t + span, force))
        t += span
    return {
        'joint': int(rng.integers(len(COMAN_JOINTS))),
        'fail': length / 3.0,
        'restore': 2.0 * length / 3.0,
        'pushes': pushes,
    }


def run(args: argparse.Namespace) -> Tally:  # noqa: PLR0915 (one loop, read top to bottom)
    rng = np.random.default_rng(args.seed)
    modes = args.modes.split(',')
    law = {m: 'dynamics_qp' if m == 'recovery' else m for m in modes}
    config = load_controller_config(
        mode=law[modes[0]],
        fault_plan={'enabled': 'recovery' in modes, 'kind': 'recovery'},
        detection=dict(args.detection),
    )
    stack = build_stack(config, reactions='inline')  # one stack: the node's, never rebuilt
    stack.warm_up()
    if isinstance(stack.core.reactions, InlineRecovery):  # the same run on any machine load
        stack.core.reactions.clock = plan_clock(args)[0]
    sup = stack.supervisor
    emu = ArmEmulator(
        EmulatorConfig(initial_q=Q0, mismatch=ROBUSTNESS if args.mismatch else ModelMismatch())
    )
    emu.reset(np.array(Q0))
    emu.set_payload(args.payload)
    emu.silent_drives = args.silent  # unannounced: a failed drive reports its command
    names = list(COMAN_JOINTS)
    n_episodes = int(np.ceil(60.0 * args.minutes / args.episode))
    steps = int(round(args.episode / DT))
    delay = int(round(args.announce_delay / DT))
    tally = Tally()
    at_stop_before = np.zeros(7, dtype=bool)
    bar = tqdm(total=n_episodes * steps, unit='tick', unit_scale=True, disable=args.quiet)
    t_global = 0.0
    try:
        for e in range(n_episodes):
            mode = modes[e % len(modes)]
            if sup.mode != law[mode]:
                sup.set_mode(law[mode])  # ramped, as a parameter change on the node
            events = episode_events(rng, args.episode)
            joint = int(events['joint'])  # type: ignore[call-overload]
            i_fail = int(round(float(events['fail']) / DT))  # type: ignore[arg-type]
            i_restore = int(round(float(events['restore']) / DT))  # type: ignore[arg-type]
            pushes = events['pushes']
            tally.pushes += len(pushes)  # type: ignore[arg-type]
            if e % 2 == 1:
                stack.reference.start_triangle(t_global + 0.2)
                tally.triangles += 1
            failed = np.zeros(7, dtype=bool)
            mask = np.zeros(7)
            for i in range(steps):
                t = t_global + i * DT
                if i == i_fail:
                    emu.fail_joint(names[joint])
                    failed[joint] = True
                    tally.failures += 1
                if i == i_restore:
                    emu.fail_joint(names[joint], False)
                    failed[joint] = False
                    tally.restores += 1
                if i == i_fail + delay and not args.silent:
                    mask[joint] = 1.0
                    sup.on_fault_mask(mask)
                if i == i_restore + delay and not args.silent:
                    mask[joint] = 0.0
                    sup.on_fault_mask(mask)
                if i == i_restore + delay + int(round(1.0 / DT)):
                    sup.reset()  # the operator releases what the detector latched
                force = np.zeros(3)
                for start, end, f in pushes:  # type: ignore[attr-defined]
                    if start <= i * DT < end:
                        force = f
                emu.set_external_force(force)
                m = emu.measure()
                at_stop = emu.limit_contacts(m.q, 0.02)
                tally.stop_arrivals += int(np.sum(at_stop & ~at_stop_before))
                at_stop_before = at_stop
                before = len(sup.faults.failures)
                command = sup.on_joint_state(names, m.q, m.v, t, m.effort)
                for failure in sup.faults.failures[before:]:
                    if failed[failure.joint]:
                        tally.true_latches += 1
                        tally.delays.append(round(1e3 * (i - i_fail) * DT, 1))
                    else:
                        tally.false_latches.append(
                            {
                                'time': round(t, 3),
                                'joint': names[failure.joint],
                                'mode': mode,
                                'episode': e,
                                'failed': [names[j] for j in np.flatnonzero(failed)],
                                'fraction': round(failure.fraction, 3),
                            }
                        )
                        print(f'false latch: {tally.false_latches[-1]}', flush=True)
                if command is not None:
                    emu.set_command(command.tau)
                emu.step()
                bar.update(1)
            t_global += args.episode
    finally:
        bar.close()
        emu.close()
        stack.close()
    return tally


def _setting(text: str) -> tuple[str, object]:
    """NAME=VALUE of ``--detection``, the value read as YAML (a number, a list, a bool)."""
    import yaml

    name, sep, value = text.partition('=')
    if not sep or not name:
        raise argparse.ArgumentTypeError(f'expected NAME=VALUE, got {text!r}')
    return name, yaml.safe_load(value)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--minutes', type=float, default=10.0, help='simulated minutes')
    parser.add_argument('--episode', type=float, default=15.0, help='[s] per episode')
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--mismatch', action='store_true', help='the robustness mismatch')
    parser.add_argument('--payload', type=float, default=0.5, help='[kg] at the hand')
    parser.add_argument('--announce-delay', type=float, default=0.02, help='[s]')
    parser.add_argument(
        '--silent', action='store_true', help='failures not announced (the detector alone)'
    )
    parser.add_argument('--modes', default='osc,recovery', help='osc, qp, dynamics_qp, recovery')
    parser.add_argument(
        '--timing', choices=TIMINGS, default='modelled',
        help="when the recovery's delayed plans reach the loop (uosc-experiments recovery "
        '--timing): modelled (default, repeatable), fixed (--latency), wall (the load decides)',
    )  # fmt: skip
    parser.add_argument('--latency', type=float, default=None, help='[s] with --timing fixed')
    parser.add_argument(
        '--detection', type=_setting, action='append', default=[], metavar='NAME=VALUE',
        help='a detection setting other than its default (repeatable), e.g. persistence=10',
    )  # fmt: skip
    parser.add_argument('--out', type=Path, default=None, help='JSON of the tally')
    parser.add_argument('--quiet', action='store_true', help='no progress bar')
    args = parser.parse_args()
    t0 = time.perf_counter()
    tally = run(args)
    wall = time.perf_counter() - t0
    print(f'{args.minutes:.1f} simulated min (seed {args.seed}, mismatch {args.mismatch}, '
          f'payload {args.payload} kg, modes {args.modes}) in {wall / 60:.1f} min: '
          f'{tally.failures} failures, {tally.restores} restores, {tally.pushes} pushes, '
          f'{tally.triangles} triangles, {tally.stop_arrivals} stop arrivals, '
          f'{tally.true_latches} latches of failed joints, '
          f'{len(tally.false_latches)} false latches')  # fmt: skip
    if tally.delays:
        print(f'latch delays [ms]: p50 {np.percentile(tally.delays, 50):.1f}, p99 '
              f'{np.percentile(tally.delays, 99):.1f}, max {max(tally.delays):.1f} over '
              f'{len(tally.delays)}; failures never latched: '
              f'{tally.failures - tally.true_latches}')  # fmt: skip
    if args.out is not None:
        args.out.write_text(json.dumps(tally.__dict__, indent=1))
    return 1 if tally.false_latches else 0


if __name__ == '__main__':
    sys.exit(main())
