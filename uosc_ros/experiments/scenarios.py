"""Experiment scenarios: one YAML file per experiment under ``config/scenarios/``.

A scenario states everything a run needs — start posture, failed joint and time, gains,
QP weights, trajectory, control mode, duration, pushes, model mismatch — so a user adds an
experiment by copying a file and changing numbers. The keys (all optional except ``name``
and ``runs``) are documented in ``config/scenarios/regulation.yaml``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from uosc_ros.config import COMAN_JOINTS, MODES, Mode
from uosc_ros.errors import ConfigError
from uosc_ros.experiments.robots import robot_description
from uosc_ros.resources import config_path

PLOT_KINDS: tuple[str, ...] = ('free_swing', 'regulation', 'tracking', 'weightings', 'robustness')
MISMATCH_CHOICES: tuple[str, ...] = ('off', 'on', 'both')

# The paper's joint abbreviations (Fig. 1c) and the URDF names they stand for.
PAPER_JOINT_NAMES: dict[str, str] = {
    'ShP': 'RShSag',
    'ShR': 'RShLat',
    'ShY': 'RShYaw',
    'ElP': 'RElbj',
    'FaY': 'RForearmPlate',
    'WrP': 'RWrj1',
    'WrY': 'RWrj2',
}


def resolve_joint(name: str, joints: Sequence[str] = COMAN_JOINTS) -> str:
    """URDF joint name for a URDF or paper name (``ShP`` → ``RShSag``), case-insensitive.

    :raises ConfigError: the name is neither.
    """
    for joint in joints:
        if joint.lower() == name.lower():
            return joint
    for short, joint in PAPER_JOINT_NAMES.items():
        if short.lower() == name.lower() and joint in joints:
            return joint
    raise ConfigError(
        f'unknown joint {name!r}; use one of {list(joints)} or {list(PAPER_JOINT_NAMES)}'
    )


@dataclass(frozen=True)
class RunSpec:
    """One controller set-up of an experiment (e.g. 'osc' and 'qp' of Fig. 5)."""

    label: str
    mode: Mode
    controller: Mapping[str, Any] = field(default_factory=dict)  # ControllerConfig overrides

    def __post_init__(self) -> None:
        object.__setattr__(self, 'mode', Mode.parse(self.mode, 'mode'))  # a string: parsed


@dataclass(frozen=True)
class TrajectorySpec:
    """The task reference: ``hold`` the start point or draw the ``triangle`` of Fig. 5."""

    kind: str = 'hold'
    side: float = 0.1  # [m]
    duration: float = 3.0  # [s]
    t_start: float | None = None  # [s]; None: at the failure


@dataclass(frozen=True)
class PushSpec:
    """Random pushes at the hand (Fig. 4c): seeded, one every ``period`` ± ``jitter`` s."""

    seed: int = 0
    magnitude: tuple[float, float] = (20.0, 40.0)  # [N]
    duration: float = 0.2  # [s]
    period: float = 1.0  # [s]
    jitter: float = 0.2  # [s]
    start: float = 0.5  # [s] after the failure
    horizontal: bool = False  # True: directions in the x–y plane only


@dataclass(frozen=True)
class Scenario:
    """A whole experiment: its runs share posture, failure, trajectory and pushes."""

    name: str
    title: str
    figure: str  # the paper figure it reproduces
    description: str
    plot: str
    start_q: tuple[float, ...]
    fail_joints: tuple[str, ...]  # the joints failing together at fail_time; () none
    fail_time: float  # [s]
    duration: float  # [s]
    dt: float  # [s]
    controller: Mapping[str, Any]
    runs: tuple[RunSpec, ...]
    trajectory: TrajectorySpec
    mismatch: Mapping[str, Any]  # ModelMismatch keyword arguments used when mismatch is on
    mismatch_default: str
    pushes: PushSpec | None
    snapshots: tuple[float, ...]  # [s] times of the arm pictures
    metrics_window: float = 1.3  # [s] after the failure (the paper's t = 0–1.3 s)
    source: str = ''
    robot: str = 'coman'  # the arm (uosc_ros.experiments.robots): coman or panda

    @property
    def fail_joint(self) -> str | None:
        """The failed joint of a single-joint failure; None when none or several fail."""
        return self.fail_joints[0] if len(self.fail_joints) == 1 else None

    @property
    def failure_text(self) -> str:
        """The failed joints for a report: ``RElbj`` or ``RElbj + RWrj1``."""
        return ' + '.join(self.fail_joints)

    def with_overrides(
        self, duration: float | None = None, fail_joint: str | None = None
    ) -> Scenario:
        """A copy with another duration and/or failed joint (``--duration``, ``--fail-joint``)."""
        changes: dict[str, Any] = {}
        if duration is not None:
            if duration <= 0.0:
                raise ConfigError('duration must be positive')
            changes['duration'] = float(duration)
        if fail_joint is not None:
            joints = robot_description(self.robot).joints
            changes['fail_joints'] = (resolve_joint(fail_joint, joints),)
        return _replace(self, changes)

    def mismatch_settings(self, choice: str | None) -> tuple[bool, ...]:
        """The mismatch flags to run: the CLI choice, else the scenario's default."""
        choice = choice or self.mismatch_default
        if choice not in MISMATCH_CHOICES:
            raise ConfigError(f'mismatch must be one of {MISMATCH_CHOICES}, got {choice!r}')
        return {'off': (False,), 'on': (True,), 'both': (False, True)}[choice]


def _replace(scenario: Scenario, changes: Mapping[str, Any]) -> Scenario:
    from dataclasses import replace

    return replace(scenario, **changes)


def _floats(value: Any, name: str, length: int | None = None) -> tuple[float, ...]:
    try:
        out = tuple(float(v) for v in value)
    except TypeError as exc:
        raise ConfigError(f'{name} must be a list of numbers') from exc
    if length is not None and len(out) != length:
        raise ConfigError(f'{name} must have {length} entries, got {len(out)}')
    return out


def scenario_from_mapping(data: Mapping[str, Any], source: str = '') -> Scenario:
    """Validate a parsed scenario file.

    :raises ConfigError: a missing or invalid key.
    """
    known = {
        'name', 'title', 'figure', 'description', 'plot', 'start_q', 'failure', 'duration',
        'dt', 'controller', 'runs', 'trajectory', 'mismatch', 'mismatch_default', 'pushes',
        'snapshots', 'metrics_window', 'robot',
    }  # fmt: skip
    unknown = sorted(set(data) - known)
    if unknown:
        raise ConfigError(f'{source}: unknown scenario keys {unknown}; known: {sorted(known)}')
    if 'name' not in data or 'runs' not in data:
        raise ConfigError(f'{source}: a scenario needs "name" and "runs"')
    base_mode = str(data.get('controller', {}).get('mode', 'osc'))
    runs = []
    for i, run in enumerate(data['runs']):
        text = str(run.get('mode', base_mode))
        if text not in MODES:
            raise ConfigError(f'{source}: run {i} has mode {text!r}, not one of {MODES}')
        label, overrides = str(run.get('label', text)), dict(run.get('controller', {}))
        runs.append(RunSpec(label, Mode(text), overrides))
    if len({r.label for r in runs}) != len(runs):
        raise ConfigError(f'{source}: run labels must be unique')
    failure = data.get('failure') or {}
    traj = data.get('trajectory') or {}
    if traj.get('kind', 'hold') not in ('hold', 'triangle'):
        raise ConfigError(f'{source}: trajectory kind must be hold or triangle')
    pushes = data.get('pushes')
    plot = str(data.get('plot', 'regulation'))
    if plot not in PLOT_KINDS:
        raise ConfigError(f'{source}: plot must be one of {PLOT_KINDS}')
    controller = dict(data.get('controller', {}))
    controller.pop('mode', None)
    robot = robot_description(str(data.get('robot', 'coman')))
    scenario = Scenario(
        name=str(data['name']),
        title=str(data.get('title', data['name'])),
        figure=str(data.get('figure', '')),
        description=str(data.get('description', '')).strip(),
        plot=plot,
        start_q=_floats(data.get('start_q', [0.56, -0.2, 0.0, -1.0, 0.0, 0.0, 0.0]), 'start_q'),
        fail_joints=failed_joints(failure, robot.joints, source),
        fail_time=float(failure.get('time', 0.0)),
        duration=float(data.get('duration', 2.0)),
        dt=float(data.get('dt', 1e-3)),
        controller=controller,
        runs=tuple(runs),
        trajectory=TrajectorySpec(
            kind=str(traj.get('kind', 'hold')),
            side=float(traj.get('side', 0.1)),
            duration=float(traj.get('duration', 3.0)),
            t_start=None if traj.get('t_start') is None else float(traj['t_start']),
        ),
        mismatch=dict(data.get('mismatch') or {}),
        mismatch_default=str(data.get('mismatch_default', 'off')),
        pushes=None
        if not pushes
        else PushSpec(
            seed=int(pushes.get('seed', 0)),
            magnitude=_floats(pushes.get('magnitude', (20.0, 40.0)), 'pushes.magnitude', 2),  # type: ignore[arg-type]
            duration=float(pushes.get('duration', 0.2)),
            period=float(pushes.get('period', 1.0)),
            jitter=float(pushes.get('jitter', 0.2)),
            start=float(pushes.get('start', 0.5)),
            horizontal=bool(pushes.get('horizontal', False)),
        ),
        snapshots=_floats(data.get('snapshots', ()), 'snapshots'),
        metrics_window=float(data.get('metrics_window', 1.3)),
        source=source,
        robot=robot.name,
    )
    if scenario.dt <= 0.0 or scenario.duration <= 0.0:
        raise ConfigError(f'{source}: dt and duration must be positive')
    if scenario.mismatch_default not in MISMATCH_CHOICES:
        raise ConfigError(f'{source}: mismatch_default must be one of {MISMATCH_CHOICES}')
    return scenario


def failed_joints(
    failure: Mapping[str, Any], joints: Sequence[str], source: str
) -> tuple[str, ...]:
    """The URDF names of ``failure: {joint: A}`` or ``failure: {joints: [A, B]}`` (not both;
    known joints, no duplicates); () when neither is given.

    :raises ConfigError: both keys, an empty or non-list ``joints``, an unknown or repeated joint.
    """
    if 'joint' in failure and 'joints' in failure:
        raise ConfigError(f'{source}: failure takes "joint" or "joints", not both')
    if 'joints' not in failure:
        one = failure.get('joint')
        return (resolve_joint(str(one), joints),) if one else ()
    listed = failure['joints']
    if isinstance(listed, str) or not isinstance(listed, Sequence) or not listed:
        raise ConfigError(f'{source}: failure.joints must be a non-empty list of joints')
    names = tuple(resolve_joint(str(name), joints) for name in listed)
    repeated = sorted({n for n in names if names.count(n) > 1})
    if repeated:
        raise ConfigError(f'{source}: failure.joints names {repeated} more than once')
    return names


def scenario_dir() -> Path:
    """The directory of the packaged scenario files."""
    return config_path('scenarios')


def load_scenario(name_or_path: str | Path) -> Scenario:
    """Load ``config/scenarios/<name>.yaml``, or a scenario file given by path."""
    path = Path(name_or_path)
    if path.suffix not in ('.yaml', '.yml'):
        path = scenario_dir() / f'{name_or_path}.yaml'
    if not path.is_file():
        raise ConfigError(f'no scenario file {path}')
    data = yaml.safe_load(path.read_text()) or {}
    if not isinstance(data, Mapping):
        raise ConfigError(f'{path}: a scenario file must hold a mapping')
    return scenario_from_mapping(data, source=str(path))
