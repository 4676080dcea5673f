"""The recovery grid (``uosc-experiments recovery``): every joint failing at every posture.

``config/scenarios/recovery.yaml`` lists the rows (eq. 16, the paper's QP, the dynamics QP
with today's fault plan and alone, the recovery, TSID), the start postures and joints whose
product makes the regulation cases (the hand held at its start point, a joint failing at
``fail_time``, ``after`` seconds after it), and further cases (the triangle with a failure
mid-way). Each (case, row) runs through the comparison's loop (the factory's core with
inline reactions, :func:`uosc_ros.experiments.simulate.simulate`); the recovery row's
reactions are :class:`~uosc_ros.reactions.sources.InlineRecovery`, whose delayed plans
arrive when a plan clock says (:mod:`uosc_ros.reactions.plan_clock`: modelled from the work,
fixed, or the measured wall time, which lets the machine's load show). Each (case, row) is
one task of :mod:`uosc_ros.experiments.execution` (serial or on a Dask cluster).

Per case and row: the comparison's metrics (RMS, peak, final hand error from the failure
on, stop contacts, over-speed and clipped ticks), and for every row e*, the best hand error
a static equilibrium reaches (the yardstick: ``EquilibriumFinder`` from the state at the
failure for the target then held), and for the recovery its goal's kind, the first plan's
time, the re-plans' solve times and the re-plan rate.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from uosc_ros.errors import ConfigError
from uosc_ros.experiments.compare import CaseLog, CaseRecorder, run_case
from uosc_ros.experiments.compare_metrics import CaseMetrics, case_metrics
from uosc_ros.experiments.compare_spec import (
    CaseSpec,
    CompareSpec,
    RowSpec,
    compare_spec_from_mapping,
)
from uosc_ros.experiments.controllers import CoreController
from uosc_ros.experiments.execution import (
    ExecutionOptions,
    GridRun,
    GridTask,
    TaskOutcome,
    run_tasks,
)
from uosc_ros.experiments.random_grid import random_cases
from uosc_ros.experiments.robots import arm_model
from uosc_ros.experiments.runner import controller_config, make_trajectory
from uosc_ros.experiments.scenarios import RunSpec
from uosc_ros.experiments.simulate import Setup, simulate
from uosc_ros.factory import build_core
from uosc_ros.model import RobotModel
from uosc_ros.reactions.equilibrium import EquilibriumQuery
from uosc_ros.reactions.equilibrium_search import EquilibriumFinder
from uosc_ros.reactions.plan_clock import PlanClock
from uosc_ros.reactions.sources import InlineRecovery
from uosc_ros.resources import config_path
from uosc_ros.types import Controller

TOLERANCE = 0.01  # [m] a case is recovered when its final error is ≤ e* + this
# [s] from a failure to the controller's mask on the live nodes (the emulator's service,
# its fault_mask topic, the controller's next state): benchmarks/live_failures.py's mask
# delay, docs/recovery.md § 9; the CLI's default, so that the grid predicts live runs.
LIVE_ANNOUNCE_DELAY = 0.001  # p50 of 9 live runs on 2026-12-24 (max 2 ms)
# The robustness experiment's model mismatch (config/scenarios/robustness.yaml), seeded.
MISMATCH = {'mass_scale_spread': 0.1, 'joint_friction': 0.2, 'joint_damping': 0.05,
            'encoder_noise': 1e-4, 'velocity_noise': 0.01}  # fmt: skip


@dataclass
class RecoveryResult:
    """One (case, row) of the grid (SI units)."""

    case: str
    row: str
    e_star: float  # [m]
    rms: float
    peak: float
    final: float
    contact_actuated: int  # ticks
    overspeed: int  # ticks
    clipped: int  # ticks
    failed_torque: float  # [N·m] max |τ| on the failed joint after the failure
    kind: str = ''  # the recovery's goal: target / nearest, and its equilibrium's kind
    first_plan: float = 0.0  # [s] wall time of the first plan (search included)
    solves: list[float] = field(default_factory=list)  # [s] re-plans' wall times
    replans: int = 0  # re-plans taken
    rate: float = 0.0  # [Hz] re-plans taken per second after the failure

    @property
    def recovered(self) -> bool:
        return self.final <= self.e_star + TOLERANCE


def load_recovery_spec(
    path: str | Path | None = None, random: tuple[int, int] | None = None
) -> CompareSpec:
    """The grid of ``config/scenarios/recovery.yaml`` (or ``path``) as a comparison.

    :param random: (N, seed): instead of the file's postures and cases, N random
        single-joint cases (:mod:`uosc_ros.experiments.random_grid`) under its rows.
    """
    p = Path(path) if path is not None else config_path('scenarios') / 'recovery.yaml'
    data = dict(yaml.safe_load(p.read_text()) or {})
    if random is None:
        return compare_spec_from_mapping(expand(data), source=str(p))
    count, seed = random
    fixed = ('postures', 'joints', 'after', 'fail_time', 'robots', 'cases')
    out = {k: v for k, v in data.items() if k not in fixed}
    out['cases'] = random_cases(data, count, seed)
    return compare_spec_from_mapping(out, source=f'{p} (random: {count} cases, seed {seed})')


def expand(data: Mapping[str, Any]) -> dict[str, Any]:
    """postures × joints → regulation cases (the COMAN+ arm's, then those of each arm under
    ``robots``: name → {postures, joints}), before the listed cases."""
    grid = ('postures', 'joints', 'after', 'fail_time', 'robots')
    out = {k: v for k, v in data.items() if k not in grid}
    after, fail_time = float(data.get('after', 3.0)), float(data.get('fail_time', 0.3))
    arms = {'coman': data, **(data.get('robots') or {})}
    cases = []
    for robot, arm in arms.items():
        for posture, q in (arm.get('postures') or {}).items():
            for joint in arm.get('joints') or ():
                cases.append({
                    'name': f'{posture}-{joint}', 'group': 'failure', 'start_q': list(q),
                    'failure': {'joint': joint, 'time': fail_time}, 'after': after,
                    'robot': robot,
                })  # fmt: skip
    for case in data.get('cases') or ():
        case = dict(case)
        case.setdefault('after', after)
        cases.append(case)
    out['cases'] = cases
    return out


def e_star(case: CaseSpec, model: RobotModel, log: CaseLog) -> float:
    """e* of a case: the equilibrium search from the logged state at the failure for the
    target held at the end of the run [m]."""
    i = int(np.argmax(log.t >= log.t_fail - 0.5 * log.dt))
    query = EquilibriumQuery(log.failed, log.q[i], log.x_des[-1])
    return EquilibriumFinder(model).find(query).e_star


def run(
    case: CaseSpec,
    row: RowSpec,
    model: RobotModel,
    clock: PlanClock | None = None,
    mismatch: int | None = None,
    announce_delay: float = 0.0,
) -> RecoveryResult:
    """One (case, row): the comparison's run, and the recovery's figures for that row.

    :param clock: when the recovery's delayed plans arrive (None: their wall time).
    :param mismatch: seed of the robustness experiment's mismatch in the emulated arm (the
        controllers keep the nominal model); None: the perfect model. Not for TSID.
    :param announce_delay: [s] from the failure to the controller's mask (the live nodes'
        trip of the announcement, ``--announce-delay``); TSID is told on time.
    """
    source: InlineRecovery | None = None
    if row.is_peer:
        if mismatch is not None:
            raise ConfigError('recovery: the TSID row runs without a model mismatch only')
        log = run_case(case, row, model)
    else:
        log, source = _run_core(case, row, model, clock, mismatch, announce_delay)
    m: CaseMetrics = case_metrics(log)
    result = RecoveryResult(
        case.name, row.label, float('nan'), m.rms_norm, m.peak_norm, m.final_norm,
        m.contact_actuated, m.overspeed, m.clipped, m.failed_torque,
    )  # fmt: skip
    last = None if source is None else source.last
    note = None if last is None else last.recovery
    if source is not None and note is not None:
        result.e_star = note.e_star
        session = source.policy.sessions.get(last.key) if last is not None else None
        if session is not None and session.status is not None:
            status = session.status
            result.kind = f'{status.goal.value}/{status.equilibrium.kind.value}'
        result.first_plan = source.first_time
        result.solves = list(source.solve_times)
        result.replans = source.replans
        result.rate = source.replans / max(case.scenario.duration - case.scenario.fail_time, 1e-9)
    else:
        result.e_star = e_star(case, model, log)
    return result


def _run_core(
    case: CaseSpec,
    row: RowSpec,
    model: RobotModel,
    clock: PlanClock | None,
    mismatch: int | None,
    announce_delay: float = 0.0,
) -> tuple[CaseLog, InlineRecovery | None]:
    """:func:`uosc_ros.experiments.compare.run_case` for a core row, with the mismatch and
    the controller told of the failure ``announce_delay`` [s] after it, and the recovery's
    source when the row is the recovery."""
    sc = case.scenario
    if mismatch is not None:
        sc = replace(sc, mismatch={**MISMATCH, 'seed': mismatch})
    config = controller_config(sc, RunSpec(row.label, row.core_mode, row.controller))
    trajectory = make_trajectory(sc, model.ee_position(np.array(sc.start_q)))
    core = build_core(config, model, preview=trajectory.sample)
    source = core.reactions if isinstance(core.reactions, InlineRecovery) else None
    if source is not None and clock is not None:
        source.clock = clock
    log = CaseLog.allocate(case, row, model, (core.torque_lower, core.torque_upper))
    controller: Controller = CoreController(core)
    setup = Setup(sc, trajectory, mismatch=mismatch is not None, announce_delay=announce_delay)
    log.wall_time = simulate(setup, controller, CaseRecorder(log, model, None))
    return log, source


def run_task(
    case: CaseSpec,
    row: RowSpec,
    clock: PlanClock | None,
    mismatch: int | None,
    announce_delay: float = 0.0,
) -> RecoveryResult:
    """One (case, row) as a task of the execution layer (the arm's model built where it
    runs)."""
    return run(case, row, arm_model(case.scenario.robot), clock, mismatch, announce_delay)


def grid_tasks(
    spec: CompareSpec,
    rows: Sequence[str] | None = None,
    clock: PlanClock | None = None,
    mismatch: int | None = None,
    announce_delay: float = 0.0,
) -> list[GridTask[RecoveryResult]]:
    """Every case × row of ``spec`` (rows by label; None: all), case by case."""
    picked = [r for r in spec.rows if rows is None or r.label in rows]
    return [GridTask(f'{c.name}/{r.label}', run_task, (c, r, clock, mismatch, announce_delay))
            for c in spec.cases for r in picked]  # fmt: skip


def result_line(r: RecoveryResult) -> str:
    """One result as the grid prints it."""
    return (
        f'{r.case:22s} {r.row:18s} e*={100 * r.e_star:6.2f} rms={100 * r.rms:7.2f} '
        f'peak={100 * r.peak:7.2f} final={100 * r.final:7.2f} cm stops={r.contact_actuated}'
        f' overspeed={r.overspeed} clipped={r.clipped} {r.kind} re-plans={r.replans}'
    )


def run_grid(
    spec: CompareSpec,
    rows: Sequence[str] | None = None,
    clock: PlanClock | None = None,
    options: ExecutionOptions | None = None,
    mismatch: int | None = None,
    announce_delay: float = 0.0,
) -> GridRun[RecoveryResult]:
    """Every case × row of ``spec``, through the execution layer (default: serial, with a
    progress bar); the outcomes in the grid's order."""
    from tqdm import tqdm

    options = options or ExecutionOptions(workers=1, label='recovery')

    def show(outcome: TaskOutcome[RecoveryResult]) -> None:
        if outcome.value is not None:
            tqdm.write(result_line(outcome.value))
        else:
            tqdm.write(f'{outcome.name}: {outcome.error}')

    return run_tasks(grid_tasks(spec, rows, clock, mismatch, announce_delay), options, show)
