"""Cost of the recovery (``fault_plan.kind: recovery``): the worker's plans and the 1 kHz tick.

Worker figures. The real fault-reaction worker process (``ReactionWorker``, niced as the
node starts it) serves the factory's ``dynamics_qp`` core, which closes the loop on the
pybullet ``ArmEmulator`` at rest at q₀, paced to 1 kHz of wall time (simulated time =
tick count × 1 ms). Measured: the wall time from starting the worker until all 7
single-joint recoveries are precomputed at rest; then, after ``--joint`` fails and
``--seconds`` of the loop after it, whether the first plan was ready at the failure, every
re-plan's latency as the core sees it (request sent → re-plan taken, wall and simulated
time; the core looks at the pipe every 5th tick), the child's solve time, and the
achieved re-plan rate.

Tick figures, same run. The states the live run logged (from 0.3 s before the failure to
the end) are replayed through fresh cores, the whole sequence each time so that warm
starts see the same history, ``--repeats`` rounds with the three variants' order rotated
per round (drift of the shared machine cancels), the per-tick minimum over rounds kept:
(a) ``dynamics_qp`` alone (``fault_plan.enabled: false``); (b) ``dynamics_qp`` tracking the
recovery plans the live run took, handed over at the ticks it took them (``PlanTracker``);
(c) ``dynamics_qp`` tracking today's fault plan (``kind: plan``, rollouts off so that the
plan is tracked), solved once from the state at the failure. Ticks after the failure are
reported. The worker is closed before the replays; a replay's reaction source answers from
the log, so the worker's own per-tick cost (a counter, a pipe poll every 5th tick) is not
in them (it is in the live figures).

    python benchmarks/bench_recovery.py [--seconds 3] [--repeats 5] [--joint RElbj]
"""

from __future__ import annotations

import argparse
import gc
import os
import sys
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

if __package__ in (None, ''):  # run as a script from a source checkout
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from uosc_ros.config import ControllerConfig, load_controller_config
from uosc_ros.core.controller import ControllerCore
from uosc_ros.core.reaction import NoReactions, Reaction, ReactionQuery, ReactionSource
from uosc_ros.emulator.arm import ArmEmulator
from uosc_ros.emulator.config import EmulatorConfig
from uosc_ros.factory import build_core
from uosc_ros.model import RobotModel
from uosc_ros.reactions.policy import ReactionPolicy
from uosc_ros.reactions.sources import LoggedReactions
from uosc_ros.reactions.worker import ReactionWorker
from uosc_ros.types import TaskTarget

Q0 = (0.56, -0.2, 0.0, -1.0, 0.0, 0.0, 0.0)  # [rad] the documented rest posture
DT = 1e-3  # [s]
BEFORE = 300  # ticks at rest logged before the failure
VARIANTS = ('a: QP alone', 'b: recovery plan', 'c: fault plan')


def variant_config(variant: str) -> ControllerConfig:
    """The configuration of a variant; the task gains and weights are the recovery tests'."""
    fault_plan: dict[str, object] = {'enabled': True, 'kind': 'recovery'}
    if variant.startswith('a'):
        fault_plan = {'enabled': False}
    elif variant.startswith('c'):
        fault_plan = {'enabled': True, 'kind': 'plan', 'select': False}
    return load_controller_config(
        mode='dynamics_qp',
        osc={'kpj': 0.0},
        fault_plan=fault_plan,
        dynamics_qp={'task_weight': (100.0, 100.0, 100.0)},
    )


@dataclass
class LiveRun:
    """What the closed loop with the worker measured and logged."""

    ready_time: float = np.nan  # [s] wall, worker start → 7/7 recoveries ready
    ready: int = 0
    first_plan_ticks: int = -1  # ticks from the failure until a reaction was taken (0: at once)
    first_has_recovery_plan: bool = False  # that reaction carries a plan to track
    recoverable: str = ''
    miss: str = ''
    replans_sent: int = 0
    latency_wall: list[float] = field(default_factory=list)  # [s] request → taken
    latency_sim: list[float] = field(default_factory=list)  # [s] in simulated time
    solve: list[float] = field(default_factory=list)  # [s] the child's wall time per re-plan
    fail_wall: float = 0.0  # [s] wall time of the loop after the failure
    rest_ticks: list[float] = field(default_factory=list)  # [s] live compute, worker working
    fault_ticks: list[float] = field(default_factory=list)  # [s] live compute, after failure
    final_error: float = np.nan  # [m] the emulator's hand from the target at the end
    # The replay log: states from BEFORE ticks before the failure, the reactions taken.
    q: list[np.ndarray] = field(default_factory=list)
    v: list[np.ndarray] = field(default_factory=list)
    stamps: list[float] = field(default_factory=list)
    taken: list[tuple[float, Reaction]] = field(default_factory=list)  # (stamp, reaction)


def pace(start: float, i: int) -> None:
    """Sleep until tick i's deadline of a 1 kHz clock that began at ``start``."""
    wait = start + i * DT - time.perf_counter()
    if wait > 0.0:
        time.sleep(wait)


def live_run(joint: str, seconds: float, rest_timeout: float) -> LiveRun:
    """The worker at rest until its 7 recoveries are ready, then ``joint`` fails."""
    config = variant_config('b')
    core = build_core(config, reactions='none')
    model = core.model
    j = list(config.joints).index(joint)
    x0 = model.ee_position(np.array(Q0))
    target = TaskTarget(x0)
    run = LiveRun()
    spawned = time.perf_counter()
    worker = ReactionWorker(config)
    core.set_reaction_source(worker)
    emu = ArmEmulator(EmulatorConfig(initial_q=Q0, watchdog_steps=0))
    rest: deque[tuple[np.ndarray, np.ndarray, float]] = deque(maxlen=BEFORE)
    try:
        i, start = 0, time.perf_counter()

        def tick(log: deque[tuple[np.ndarray, np.ndarray, float]]) -> float:
            nonlocal i
            pace(start, i)
            m = emu.measure()
            log.append((m.q.copy(), m.v.copy(), i * DT))
            out = core.step(m.q, m.v, target, i * DT)
            emu.set_command(out.tau)
            emu.step()
            i += 1
            return out.compute_time

        while time.perf_counter() - spawned < rest_timeout:
            run.rest_ticks.append(tick(rest))
            if i % 50 == 0 and len(worker.ready) == len(config.joints):
                run.ready_time = time.perf_counter() - spawned
                break
        run.ready = len(worker.ready)
        for _ in range(BEFORE):  # 0.3 s more at rest
            tick(rest)
        log: deque[tuple[np.ndarray, np.ndarray, float]] = deque(rest)
        emu.fail_joint(joint)
        mask = np.zeros(len(config.joints))
        mask[j] = 1.0
        core.set_fault_mask(mask)
        fail_tick, fail_start = i, time.perf_counter()
        sent_wall: dict[float, float] = {}
        last: Reaction | None = None
        sent = taken = 0
        for _ in range(int(round(seconds / DT))):
            stamp = i * DT
            run.fault_ticks.append(tick(log))
            now = time.perf_counter()
            if worker.replans_sent > sent:
                sent = worker.replans_sent
                sent_wall[stamp] = now
            reaction = core.failure_reactions.last
            if reaction is not None and reaction is not last:
                last = reaction
                run.taken.append((stamp, reaction))
                if run.first_plan_ticks < 0:
                    run.first_plan_ticks = i - 1 - fail_tick
                    run.first_has_recovery_plan = reaction.recovery_plan is not None
                    if reaction.recovery is not None:
                        run.recoverable = reaction.recovery.recoverable
            if worker.replans_taken > taken:
                taken = worker.replans_taken
                assert reaction is not None
                run.latency_sim.append(worker.replan_latency[-1])
                run.latency_wall.append(now - sent_wall.get(reaction.stamp, np.nan))
                run.solve.append(reaction.compute_time)
        run.fail_wall = time.perf_counter() - fail_start
        run.q = [q for q, _, _ in log]
        run.v = [v for _, v, _ in log]
        run.stamps = [t for _, _, t in log]
        run.replans_sent = worker.replans_sent
        run.miss = worker.last_miss
        run.final_error = float(np.linalg.norm(emu.ee_position() - x0))
    finally:
        emu.close()
        worker.close()
    return run


class LoggedRecovery:
    """Hands over the reactions a live run took, each at the stamp it was taken."""

    def __init__(self, taken: list[tuple[float, Reaction]]) -> None:
        self.taken = taken
        self._next = 0

    def _due(self, query: ReactionQuery) -> Reaction | None:
        if self._next < len(self.taken) and query.stamp >= self.taken[self._next][0] - 1e-9:
            self._next += 1
            return self.taken[self._next - 1][1]
        return None

    def observe(self, query: ReactionQuery) -> None:
        pass

    request = poll = refresh = _due

    def diagnostics(self) -> dict[str, str]:
        return {}


def fault_plan_reaction(run: LiveRun, model: RobotModel, joint: str) -> Reaction:
    """Today's fault plan (rollouts off) from the logged state at the failure."""
    config = variant_config('c')
    una = np.array([name == joint for name in config.joints])
    i = BEFORE
    x = model.ee_position(np.array(Q0))
    query = ReactionQuery(run.q[i], run.v[i], x, np.array(run.q[0]), una, run.stamps[i])
    return ReactionPolicy(config, model).react(query)


def replay(
    config: ControllerConfig,
    model: RobotModel,
    source: ReactionSource,
    run: LiveRun,
    joint: str,
) -> tuple[np.ndarray, int]:
    """Compute time [s] of every tick of the logged states through a fresh core, and the
    number of ticks that tracked a plan."""
    core = ControllerCore(config, model, source)
    core.warm_up()
    mask = np.array([float(name == joint) for name in config.joints])
    target = TaskTarget(model.ee_position(np.array(Q0)))
    times = np.empty(len(run.stamps))
    tracked = 0
    for i, (q, v, stamp) in enumerate(zip(run.q, run.v, run.stamps, strict=True)):
        if i == BEFORE:
            core.set_fault_mask(mask)
        out = core.step(q, v, target, stamp)
        times[i] = out.compute_time
        tracked += int(out.plan_active)
    return times, tracked


@dataclass
class TickFigures:
    """Per variant: the per-tick minimum over rounds [s] and each round's p99 [s], both
    after the failure, and the ticks that tracked a plan in the last round."""

    best: dict[str, np.ndarray]
    p99s: dict[str, list[float]]
    tracked: dict[str, int]


def replay_rounds(run: LiveRun, joint: str, repeats: int) -> TickFigures:
    """The three variants replayed in ``repeats`` rounds, their order rotated per round."""
    model = RobotModel(
        variant_config('a').resolved_urdf(), 'RBall', list(variant_config('a').joints)
    )
    plan = fault_plan_reaction(run, model, joint)
    configs = {name: variant_config(name) for name in VARIANTS}
    best = {name: np.full(len(run.stamps), np.inf) for name in VARIANTS}
    p99s: dict[str, list[float]] = {name: [] for name in VARIANTS}
    tracked = dict.fromkeys(VARIANTS, 0)
    gc.collect()
    gc.freeze()
    try:
        for r in range(repeats):
            for k in range(len(VARIANTS)):
                name = VARIANTS[(r + k) % len(VARIANTS)]
                source: ReactionSource | None = None
                if name.startswith('b'):
                    source = LoggedRecovery(run.taken)
                elif name.startswith('c'):
                    source = LoggedReactions(plan)
                times, tracked[name] = replay(
                    configs[name], model, source or NoReactions(), run, joint
                )
                np.minimum(best[name], times, out=best[name])
                p99s[name].append(float(np.percentile(times[BEFORE:], 99)))
    finally:
        gc.unfreeze()
    return TickFigures({name: b[BEFORE:] for name, b in best.items()}, p99s, tracked)


def ms(values: list[float] | np.ndarray, q: float) -> float:
    a = np.asarray(values, dtype=float)
    a = a[np.isfinite(a)]
    return float(np.percentile(a, q)) * 1e3 if a.size else float('nan')


def us(values: list[float] | np.ndarray, q: float) -> float:
    return ms(values, q) * 1e3


def load() -> str:
    return ' / '.join(f'{x:.2f}' for x in os.getloadavg())


def report_live(run: LiveRun, joint: str, seconds: float) -> None:
    print(f'## Worker ({joint} fails at q0, {seconds:g} s closed loop on the emulator)\n')
    rate = len(run.latency_wall) / seconds
    first = (
        f'ready at the failure (taken {run.first_plan_ticks} ticks after it)'
        if run.first_plan_ticks == 0
        else f'taken {run.first_plan_ticks} ticks after the failure'
    )
    print('| figure | value |')
    print('| --- | --- |')
    print(f'| 7 recoveries precomputed at rest, worker start → ready [s] | '
          f'{run.ready_time:.1f} ({run.ready}/7) |')  # fmt: skip
    notes = '; '.join(x for x in (run.recoverable, run.miss) if x)
    print(f'| first plan | {first}; tracks a plan: {run.first_has_recovery_plan}; {notes} |')
    print(f'| re-plans taken / sent | {len(run.latency_wall)} / {run.replans_sent} |')
    print(f'| re-plan rate [Hz] (taken per simulated s; loop {seconds / run.fail_wall:.2f} '
          f'× realtime) | {rate:.1f} |')  # fmt: skip
    for label, values in (
        ('re-plan latency, wall [ms]', run.latency_wall),
        ('re-plan latency, simulated [ms]', run.latency_sim),
        ('re-plan solve in the child [ms]', run.solve),
    ):
        print(f'| {label} p50 / p99 / max | {ms(values, 50):.0f} / {ms(values, 99):.0f} / '
              f'{ms(values, 100):.0f} |')  # fmt: skip
    for label, values in (
        ('live tick at rest, worker precomputing', run.rest_ticks),
        ('live tick after the failure, worker re-planning', run.fault_ticks),
    ):
        print(f'| {label}, p50 / p99 [µs] | {us(values, 50):.0f} / {us(values, 99):.0f} |')
    print(f'| final hand error [cm] | {100 * run.final_error:.2f} |\n')


def report_ticks(figures: TickFigures) -> None:
    best, p99s = figures.best, figures.p99s
    n = best[VARIANTS[0]].size
    print(f'## Tick, replayed ({n} ticks after the failure, per-tick minimum of '
          f'{len(p99s[VARIANTS[0]])} rounds)\n')  # fmt: skip
    print('| variant | ticks on a plan | p50 [µs] | p99 [µs] | max [µs] | p99 per round [µs] '
          '| p50 / a | p99 / a |')  # fmt: skip
    print('| --- | --- | --- | --- | --- | --- | --- | --- |')
    base = best[VARIANTS[0]]
    for name in VARIANTS:
        b = best[name]
        rounds = ', '.join(f'{1e6 * p:.0f}' for p in p99s[name])
        print(f'| {name} | {figures.tracked[name]} | {us(b, 50):.1f} | {us(b, 99):.1f} | '
              f'{us(b, 100):.0f} | {rounds} | {us(b, 50) / us(base, 50):.2f} | '
              f'{us(b, 99) / us(base, 99):.2f} |')  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--seconds', type=float, default=3.0, help='[s] after the failure')
    parser.add_argument('--repeats', type=int, default=5, help='replay rounds per variant')
    parser.add_argument('--joint', default='RElbj', help='the joint that fails')
    parser.add_argument('--rest-timeout', type=float, default=600.0, help='[s] wall')
    args = parser.parse_args(argv)
    print(f'load average (1 / 5 / 15 min) {load()} at the start, {os.cpu_count()} CPUs')
    run = live_run(args.joint, args.seconds, args.rest_timeout)
    print(f'load average {load()} after the live run\n')
    report_live(run, args.joint, args.seconds)
    report_ticks(replay_rounds(run, args.joint, args.repeats))
    print(f'\nload average {load()} at the end')
    return 0


if __name__ == '__main__':
    sys.exit(main())
