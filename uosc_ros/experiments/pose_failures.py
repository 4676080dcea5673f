"""A joint failure in the pose task, on a random grid (``uosc-experiments pose --failures N``).

Cases: :func:`uosc_ros.experiments.random_grid.random_cases` (a posture drawn inside the
limits, one joint failing at 0.3 s, 3 s after it; COMAN+ and Panda in turn). On each, the
default controller (``dynamics_qp`` with the recovery, no override) holds the hand's start
pose (position and orientation) with ``task.space`` ``pose`` and, on the same case,
``position``; the mask reaches the controller :data:`~uosc_ros.experiments.recovery.
LIVE_ANNOUNCE_DELAY` after the failure, as on the live nodes, and the recovery's plans
arrive after the modelled latency of the grids (:mod:`uosc_ros.reactions.plan_clock`).

Per case (:class:`PoseFailure`): e*_pos, the best hand error of a static equilibrium for
the start point from the state at the failure (the search of
:mod:`uosc_ros.reactions.equilibrium_search`, version of this commit); the final position
error of both spaces; in ``pose`` the final orientation error beside the best one an
equilibrium reaching e*_pos (within its ``reach_tolerance``) offers
(:meth:`~uosc_ros.reactions.equilibrium_search.EquilibriumFinder.best_orientation`).
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from uosc_ros.config import load_controller_config
from uosc_ros.emulator.arm import ArmEmulator
from uosc_ros.experiments.controllers import CoreController
from uosc_ros.experiments.random_grid import random_cases
from uosc_ros.experiments.recovery import LIVE_ANNOUNCE_DELAY, TOLERANCE
from uosc_ros.experiments.robots import arm_model, robot_description
from uosc_ros.experiments.scenarios import load_scenario
from uosc_ros.experiments.simulate import Setup, Tick, simulate
from uosc_ros.factory import build_core
from uosc_ros.reactions.equilibrium import EquilibriumQuery
from uosc_ros.reactions.equilibrium_search import EquilibriumFinder
from uosc_ros.reactions.plan_clock import PlanClock
from uosc_ros.reactions.sources import InlineRecovery
from uosc_ros.task_space import angle_between
from uosc_ros.trajectory import HoldPosition, OrientedTrajectory

FAIL_TIME, AFTER = 0.3, 3.0  # [s]


@dataclass(frozen=True)
class PoseFailure:
    """One case of the grid, both task spaces (SI units: m, rad)."""

    case: str
    robot: str
    joint: str
    e_star: float  # e*_pos
    final_position: float  # pose task
    final_position_3d: float  # position task, same case
    final_orientation: float  # pose task
    best_orientation: float  # among the equilibria reaching e*_pos (nan: none found)
    final_orientation_3d: float  # position task (uncontrolled)

    @property
    def recovered(self) -> bool:
        return self.final_position <= self.e_star + TOLERANCE

    @property
    def recovered_3d(self) -> bool:
        return self.final_position_3d <= self.e_star + TOLERANCE


class _Final:
    """Keeps the state at the failure and the last state of a run."""

    def __init__(self, fail_index: int) -> None:
        self.fail_index = fail_index
        self.q_fail = np.zeros(0)
        self.q_last = np.zeros(0)

    def begin(self, emulator: ArmEmulator) -> None:
        pass

    def record(self, i: int, tick: Tick) -> None:
        if i == self.fail_index:
            self.q_fail = tick.q.copy()
        self.q_last = tick.q_next

    def snapshot(self, t: float, image: np.ndarray) -> None:
        pass

    def end(self, emulator: ArmEmulator) -> None:
        pass


def _run(case: dict[str, Any], space: str, clock: PlanClock | None) -> tuple[np.ndarray, ...]:
    """(q at the failure, final q) of the default controller in ``space`` on ``case``."""
    robot = case['robot']
    model = arm_model(robot)
    q0 = np.array(case['start_q'])
    start = model.ee_placement(q0)
    config = load_controller_config(
        task={'space': space}, **robot_description(robot).controller_overrides()
    )
    core = build_core(config, model if space == 'position' else None)
    if clock is not None and isinstance(core.reactions, InlineRecovery):
        core.reactions.clock = clock
    scenario = dataclasses.replace(
        load_scenario('regulation'), name=case['name'], robot=robot, start_q=tuple(q0),
        fail_joints=(case['failure']['joint'],), fail_time=FAIL_TIME,
        duration=FAIL_TIME + AFTER, snapshots=(), mismatch={},
    )  # fmt: skip
    final = _Final(int(round(FAIL_TIME / scenario.dt)))
    setup = Setup(scenario, OrientedTrajectory(HoldPosition(start.translation), start.rotation),
                  announce_delay=LIVE_ANNOUNCE_DELAY)  # fmt: skip
    simulate(setup, CoreController(core), final)
    return final.q_fail, final.q_last


def run_case(case: dict[str, Any], clock: PlanClock | None = None) -> PoseFailure:
    """Both task spaces on one case (module docstring)."""
    model = arm_model(case['robot'])
    joint = case['failure']['joint']
    start = model.ee_placement(np.array(case['start_q']))
    q_fail, q_pose = _run(case, 'pose', clock)
    _, q_position = _run(case, 'position', clock)
    una = np.array([j == joint for j in model.joint_names])
    finder = EquilibriumFinder(model)
    query = EquilibriumQuery(una, q_fail, start.translation)
    result = finder.find(query)
    best = finder.best_orientation(query, start.rotation, result)

    def errors(q: np.ndarray) -> tuple[float, float]:
        placement = model.ee_placement(q)
        distance = float(np.linalg.norm(placement.translation - start.translation))
        return distance, angle_between(placement.rotation, start.rotation)

    (pos, ori), (pos3, ori3) = errors(q_pose), errors(q_position)
    return PoseFailure(
        case['name'], case['robot'], joint, result.e_star, pos, pos3, ori,
        best.orientation_error if best is not None else math.nan, ori3,
    )  # fmt: skip


def run_grid(
    count: int, seed: int, clock: PlanClock | None = None, progress: bool = True
) -> list[PoseFailure]:
    """The grid of ``count`` random cases of ``seed``, case by case."""
    out = []
    for case in random_cases({'after': AFTER, 'fail_time': FAIL_TIME}, count, seed):
        r = run_case(case, clock)
        out.append(r)
        if progress:
            deg = math.degrees
            print(
                f'{r.case:22s} e*={100 * r.e_star:6.2f} cm  pose: final '
                f'{100 * r.final_position:6.2f} cm {deg(r.final_orientation):6.1f}° (best '
                f'{deg(r.best_orientation):5.1f}°)  position: final '
                f'{100 * r.final_position_3d:6.2f} cm {deg(r.final_orientation_3d):6.1f}°',
                flush=True,
            )
    return out


def table(results: Sequence[PoseFailure]) -> str:
    """The grid as markdown, with the shares recovered (final ≤ e* + 1 cm) of both."""
    lines = [
        '| case | failed | e*_pos [cm] | pose: final [cm] | final orientation [°] '
        '| best reachable [°] | position: final [cm] | orientation [°] |',
        '| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: |',
    ]
    for r in results:
        lines.append(
            f'| {r.case} | {r.joint} | {100 * r.e_star:.2f} | {100 * r.final_position:.2f} '
            f'| {math.degrees(r.final_orientation):.1f} | {math.degrees(r.best_orientation):.1f} '
            f'| {100 * r.final_position_3d:.2f} | {math.degrees(r.final_orientation_3d):.1f} |'
        )
    n = len(results)
    pose, position = sum(r.recovered for r in results), sum(r.recovered_3d for r in results)
    lines.append('')
    lines.append(f'Within e*_pos + 1 cm: pose {pose}/{n}, position {position}/{n}.')
    return '\n'.join(lines) + '\n'


def write(results: Sequence[PoseFailure], out: Path, name: str) -> tuple[Path, Path]:
    """``<name>.json`` and ``<name>.md`` in ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    rows = [{**dataclasses.asdict(r), 'recovered': r.recovered, 'recovered_3d': r.recovered_3d}
            for r in results]  # fmt: skip
    json_path, md_path = out / f'{name}.json', out / f'{name}.md'
    json_path.write_text(json.dumps(rows, indent=1) + '\n')
    md_path.write_text(table(results))
    return json_path, md_path
