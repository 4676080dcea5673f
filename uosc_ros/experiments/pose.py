"""The pose task with every joint actuated, beside TSID's SE3 task (``uosc-experiments pose``).

Cases (:data:`CASES`), on the pybullet COMAN+ and Panda arms (perfect model, 1 kHz):
``regulation`` to the hand's pose at another posture (start + :attr:`PoseCase.goal_delta`,
inside the limits: the goal is reachable by construction; COMAN+ 6.5 cm and 22°, Panda 4.3
cm and 31°), ``upright`` to the same goal with the rotation about the world vertical
free (``task.rows: [x, y, z, rx, ry]``, TSID's mask 1 1 1 1 1 0: a cup kept level; its
orientation error is the tilt, the angle between the vertical seen from the hand and from
the goal), and the Fig. 5 ``triangle`` (10 cm, 3 s) with the start orientation held. Rows
(:data:`ROWS`): eq. 16, the paper's QP and the dynamics QP with ``task.space: pose``; the
dynamics QP with the position task (``position``, the default space: the orientation is not
controlled); TSID's ``TaskSE3Equality`` on all six rows with the same gains (``tsid``). The
gains are the configuration's: k_p = 400, k_v = 40 on both the position and the orientation
rows.

Per row and case (:class:`PoseResult`): the RMS and final position error [mm] and
orientation error [deg] (the angle of R_d Rᵀ, R from the model's kinematics at the true
state), and the controller's own time per tick (the core's whole tick; TSID's solve inside
its server) as p50 / p99 [µs], every row run in the same process one after the other.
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
from uosc_ros.core.controller import ControllerCore
from uosc_ros.emulator.arm import ArmEmulator
from uosc_ros.experiments.controllers import CoreController
from uosc_ros.experiments.robots import robot_description
from uosc_ros.experiments.scenarios import load_scenario
from uosc_ros.experiments.simulate import Setup, Tick, simulate
from uosc_ros.model import RobotModel
from uosc_ros.task_space import angle_between, tilt_between
from uosc_ros.trajectory import (
    HoldPosition,
    OrientedTrajectory,
    Trajectory,
    TriangleTrajectory,
)
from uosc_ros.types import Controller

ROWS = ('osc', 'qp', 'dynamics_qp', 'position', 'tsid')
STARTS = {
    'coman': (0.56, -0.2, 0.0, -1.0, 0.0, 0.0, 0.0),  # the paper's posture
    'panda': (0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.8),  # config/scenarios/recovery.yaml's
}


@dataclass(frozen=True)
class PoseCase:
    """One case: an arm, its start posture, and what the hand is asked to do."""

    robot: str
    kind: str  # 'regulation' or 'triangle'
    duration: float  # [s]
    goal_delta: tuple[float, ...] = ()  # [rad] regulation: the goal is the hand at start + this
    rows: tuple[str, ...] = ()  # task.rows of the pose rows (upright); (): all six

    @property
    def name(self) -> str:
        return f'{self.robot}-{self.kind}'


GOAL_DELTAS = {
    'coman': (-0.05, -0.05, 0.12, -0.12, 0.15, 0.1, 0.12),
    'panda': (0.15, 0.1, -0.2, 0.2, 0.3, -0.2, 0.3),
}
UPRIGHT = ('x', 'y', 'z', 'rx', 'ry')  # the rotation about the world vertical free
CASES = tuple(
    case
    for robot in STARTS
    for case in (
        PoseCase(robot, 'regulation', 2.0, GOAL_DELTAS[robot]),
        PoseCase(robot, 'upright', 2.0, GOAL_DELTAS[robot], UPRIGHT),
        PoseCase(robot, 'triangle', 3.5),
    )
)


@dataclass(frozen=True)
class PoseResult:
    """What one row did on one case."""

    case: str
    row: str
    position_rms_mm: float
    orientation_rms_deg: float
    position_final_mm: float
    orientation_final_deg: float
    tick_p50_us: float
    tick_p99_us: float


class _Errors:
    """Records the hand's position and orientation error after every tick, and tick times."""

    def __init__(self, model: RobotModel, n: int, tilt: bool = False) -> None:
        self.model = model
        self.tilt = tilt  # the orientation error is the tilt (upright)
        self.position = np.zeros(n)
        self.angle = np.zeros(n)
        self.compute = np.zeros(n)

    def begin(self, emulator: ArmEmulator) -> None:
        pass

    def record(self, i: int, tick: Tick) -> None:
        placement = self.model.ee_placement(tick.q_next)
        self.position[i] = float(np.linalg.norm(placement.translation - tick.target.x))
        assert tick.target.rotation is not None
        rotation, goal = placement.rotation, tick.target.rotation
        error = tilt_between if self.tilt else angle_between
        self.angle[i] = error(rotation, goal)
        self.compute[i] = tick.step.compute_time

    def snapshot(self, t: float, image: np.ndarray) -> None:
        pass

    def end(self, emulator: ArmEmulator) -> None:
        pass


def _controller(case: PoseCase, row: str, q0: np.ndarray) -> Controller:
    description = robot_description(case.robot)
    overrides: dict[str, Any] = {**description.controller_overrides(), 'osc': {'kpj': 0.0}}
    task: dict[str, Any] = {'space': 'position' if row == 'position' else 'pose'}
    if row != 'position':
        task['rows'] = list(case.rows)
    mode = 'dynamics_qp' if row in ('position', 'tsid') else row
    config = load_controller_config(
        mode=mode, task=task, fault_plan={'enabled': False}, **overrides
    )
    if row != 'tsid':
        return CoreController(ControllerCore(config))
    from uosc_ros.peers.tsid_client import TsidPeer, TsidSettings

    osc, task_config = config.osc, config.task
    settings = TsidSettings(
        urdf=config.urdf, joints=tuple(config.joints), ee_frame=config.ee_frame, kp=osc.kp,
        kv=osc.kv, kvj=osc.kvj, kpj=osc.kpj, posture=tuple(float(v) for v in q0),
        task='pose', kp_orientation=task_config.kp_orientation,
        kv_orientation=task_config.kv_orientation,
        mask=tuple(float(i in task_config.indices) for i in range(6)),
    )  # fmt: skip
    return TsidPeer(settings)


def run_case(case: PoseCase, row: str) -> PoseResult:
    """Simulate ``row`` on ``case`` (module docstring)."""
    description = robot_description(case.robot)
    model = description.model()
    q0 = np.array(STARTS[case.robot])
    start = model.ee_placement(q0)
    rotation = start.rotation
    trajectory: Trajectory
    if case.kind in ('regulation', 'upright'):
        goal = model.ee_placement(q0 + np.array(case.goal_delta))
        rotation = goal.rotation
        trajectory = HoldPosition(goal.translation)
    else:
        trajectory = TriangleTrajectory(start.translation, 0.1, 3.0, t_start=0.0)
    base = load_scenario('regulation')
    scenario = dataclasses.replace(
        base, name=case.name, robot=case.robot, start_q=tuple(q0), fail_joints=(),
        duration=case.duration, snapshots=(), mismatch={},
    )  # fmt: skip
    n = int(round(case.duration / scenario.dt))
    errors = _Errors(model, n, tilt=bool(case.rows))
    controller = _controller(case, row, q0)
    try:
        simulate(Setup(scenario, OrientedTrajectory(trajectory, rotation)), controller, errors)
    finally:
        close = getattr(controller, 'close', None)
        if close is not None:
            close()
    us = 1e6 * errors.compute
    return PoseResult(
        case=case.name,
        row=row,
        position_rms_mm=1e3 * float(np.sqrt(np.mean(errors.position**2))),
        orientation_rms_deg=math.degrees(float(np.sqrt(np.mean(errors.angle**2)))),
        position_final_mm=1e3 * float(errors.position[-1]),
        orientation_final_deg=math.degrees(float(errors.angle[-1])),
        tick_p50_us=float(np.percentile(us, 50)),
        tick_p99_us=float(np.percentile(us, 99)),
    )


def run_all(
    cases: Sequence[PoseCase] = CASES, rows: Sequence[str] = ROWS, progress: bool = True
) -> list[PoseResult]:
    """Every row on every case, one after the other in this process."""
    results = []
    for case in cases:
        for row in rows:
            result = run_case(case, row)
            results.append(result)
            if progress:
                print(
                    f'{case.name:18s} {row:12s} position {result.position_rms_mm:7.2f} mm RMS '
                    f'(final {result.position_final_mm:6.2f}), orientation '
                    f'{result.orientation_rms_deg:6.2f}° RMS (final '
                    f'{result.orientation_final_deg:5.2f}), tick p50 {result.tick_p50_us:.0f} µs',
                    flush=True,
                )
    return results


def table(results: Sequence[PoseResult]) -> str:
    """The results as a markdown table."""
    lines = [
        '| case | row | position RMS [mm] | final [mm] | orientation RMS [°] | final [°] '
        '| tick p50 [µs] | p99 [µs] |',
        '| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: |',
    ]
    for r in results:
        lines.append(
            f'| {r.case} | {r.row} | {r.position_rms_mm:.2f} | {r.position_final_mm:.2f} '
            f'| {r.orientation_rms_deg:.2f} | {r.orientation_final_deg:.2f} '
            f'| {r.tick_p50_us:.0f} | {r.tick_p99_us:.0f} |'
        )
    return '\n'.join(lines) + '\n'


def write(results: Sequence[PoseResult], out: Path) -> tuple[Path, Path]:
    """``pose.json`` and ``pose.md`` in ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    data = [dataclasses.asdict(r) for r in results]
    json_path, md_path = out / 'pose.json', out / 'pose.md'
    json_path.write_text(json.dumps(data, indent=1) + '\n')
    md_path.write_text(table(results))
    return json_path, md_path
