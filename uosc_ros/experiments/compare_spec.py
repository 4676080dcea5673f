"""The comparison's specification (``config/scenarios/compare.yaml``): rows × cases, targets."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from uosc_ros.config import MODES, Mode
from uosc_ros.config.choices import TextEnum
from uosc_ros.config.mapping import merge, nest
from uosc_ros.errors import ConfigError
from uosc_ros.experiments.robots import robot_description
from uosc_ros.experiments.scenarios import Scenario, scenario_from_mapping
from uosc_ros.model import RobotModel
from uosc_ros.resources import config_path

GROUPS = ('regulation', 'failure', 'tracking')
TSID_OPTIONS = {'posture_weight', 'bounds', 'kpj'}  # TsidPeer keywords a row may set


class Peer(TextEnum):
    """A comparison row that is not the core (``mode: tsid``)."""

    TSID = 'tsid'  # the TSID peer process


@dataclass(frozen=True)
class RowSpec:
    """One controller of the comparison: a ``ControllerCore`` mode or the TSID peer."""

    label: str
    mode: Mode | Peer
    controller: Mapping[str, Any] = field(default_factory=dict)  # ControllerConfig overrides
    tsid: Mapping[str, Any] = field(default_factory=dict)  # TsidPeer keywords (mode tsid)
    note: str = ''

    @property
    def is_peer(self) -> bool:
        """Whether the row is the TSID peer."""
        return self.mode is Peer.TSID

    @property
    def core_mode(self) -> Mode:
        """The core's mode of the row (``osc`` for the peer, whose scenario needs one)."""
        return self.mode if isinstance(self.mode, Mode) else Mode.OSC


@dataclass(frozen=True)
class CaseSpec:
    """One scenario of the comparison, as a runner ``Scenario`` plus its group."""

    scenario: Scenario
    group: str  # 'regulation' | 'failure' | 'tracking'
    note: str = ''

    @property
    def name(self) -> str:
        """The case's name (file stem of its figure)."""
        return self.scenario.name


@dataclass(frozen=True)
class CompareSpec:
    """The whole comparison: rows, cases and the issue's targets."""

    title: str
    description: str
    dt: float  # [s]
    controller: Mapping[str, Any]  # ControllerConfig overrides shared by every core row
    rows: tuple[RowSpec, ...]
    cases: tuple[CaseSpec, ...]
    reference: str  # label of the paper's QP row
    candidate: str  # label of the row the targets are about (dynamics_qp)
    peer: str  # label of the TSID row
    start_margin: float  # [rad] each start posture keeps this far from every limit
    rms_ratio: float  # the candidate's mean RMS must be this many times below the reference's
    p99_budget: float  # [s] compute time p99 of the candidate
    source: str = ''

    def without_peer(self) -> CompareSpec:
        """The same comparison without the TSID row (``--no-tsid``)."""
        return replace(self, rows=tuple(r for r in self.rows if not r.is_peer))

    def shortened(self, after: float, cases: Sequence[str] | None = None) -> CompareSpec:
        """At most ``after`` seconds after each failure, optionally only some cases (tests)."""
        picked = [c for c in self.cases if cases is None or c.name in cases]
        if cases is not None and len(picked) != len(cases):
            known = [c.name for c in self.cases]
            raise ConfigError(f'unknown cases in {list(cases)}; known: {known}')
        short = tuple(
            replace(
                c,
                scenario=replace(
                    c.scenario,
                    duration=min(c.scenario.duration, c.scenario.fail_time + after),
                ),
            )
            for c in picked
        )
        return replace(self, cases=short)


def _row(data: Mapping[str, Any], source: str) -> RowSpec:
    label = str(data.get('label', data.get('mode', '')))
    text = str(data.get('mode', label))
    if text not in MODES + Peer.values():
        raise ConfigError(f'{source}: row {label!r} has mode {text!r}, not one of {MODES}, tsid')
    mode = Peer(text) if text in Peer.values() else Mode(text)
    tsid = dict(data.get('tsid') or {})
    unknown = sorted(set(tsid) - TSID_OPTIONS)
    if unknown:
        raise ConfigError(f'{source}: row {label!r}: unknown tsid options {unknown}')
    return RowSpec(
        label, mode, dict(data.get('controller') or {}), tsid, str(data.get('note', ''))
    )


def _case(data: Mapping[str, Any], shared: Mapping[str, Any], dt: float, source: str) -> CaseSpec:
    data = dict(data)
    group = str(data.pop('group', 'regulation'))
    note = str(data.pop('note', ''))
    if group not in GROUPS:
        raise ConfigError(f'{source}: case group must be one of {GROUPS}, got {group!r}')
    after = data.pop('after', None)
    failure = data.get('failure') or {}
    if not failure.get('joint') and not failure.get('joints'):
        raise ConfigError(f'{source}: case {data.get("name")!r} needs a failure joint or joints')
    if after is not None:  # duration = time of the failure + the time after it
        data['duration'] = float(failure.get('time', 0.0)) + float(after)
    data.setdefault('dt', dt)
    data['controller'] = merge(nest(shared), nest(dict(data.get('controller') or {})))
    data['runs'] = [{'label': 'core', 'mode': 'osc'}]  # the rows come from the spec
    return CaseSpec(
        scenario_from_mapping(data, source=f'{source}:{data.get("name")}'), group, note
    )


def compare_spec_from_mapping(data: Mapping[str, Any], source: str = '') -> CompareSpec:
    """Validate a parsed ``compare.yaml``.

    :raises ConfigError: a missing or invalid key.
    """
    known = {
        'name', 'title', 'description', 'dt', 'controller', 'rows', 'cases', 'reference',
        'candidate', 'peer', 'start_margin', 'targets',
    }  # fmt: skip
    unknown = sorted(set(data) - known)
    if unknown:
        raise ConfigError(f'{source}: unknown keys {unknown}; known: {sorted(known)}')
    dt = float(data.get('dt', 1e-3))
    shared = dict(data.get('controller') or {})
    rows = tuple(_row(r, source) for r in data.get('rows') or ())
    cases = tuple(_case(c, shared, dt, source) for c in data.get('cases') or ())
    if not rows or not cases:
        raise ConfigError(f'{source}: a comparison needs rows and cases')
    labels = [r.label for r in rows]
    if len(set(labels)) != len(labels) or len({c.name for c in cases}) != len(cases):
        raise ConfigError(f'{source}: row labels and case names must be unique')
    targets = dict(data.get('targets') or {})
    spec = CompareSpec(
        title=str(data.get('title', 'comparison')),
        description=str(data.get('description', '')).strip(),
        dt=dt,
        controller=shared,
        rows=rows,
        cases=cases,
        reference=str(data.get('reference', 'qp')),
        candidate=str(data.get('candidate', 'dynamics_qp')),
        peer=str(data.get('peer', 'tsid')),
        start_margin=float(data.get('start_margin', 0.1)),
        rms_ratio=float(targets.get('rms_ratio', 2.0)),
        p99_budget=1e-6 * float(targets.get('p99_us', 150.0)),
        source=source,
    )
    for label in (spec.reference, spec.candidate):
        if label not in labels:
            raise ConfigError(f'{source}: no row labelled {label!r}')
    return spec


def load_compare_spec(path: str | Path | None = None) -> CompareSpec:
    """Load ``config/scenarios/compare.yaml`` (or ``path``)."""
    p = Path(path) if path is not None else config_path('scenarios') / 'compare.yaml'
    if not p.is_file():
        raise ConfigError(f'no comparison file {p}')
    data = yaml.safe_load(p.read_text()) or {}
    if not isinstance(data, Mapping):
        raise ConfigError(f'{p}: a comparison file must hold a mapping')
    return compare_spec_from_mapping(data, source=str(p))


def case_models(spec: CompareSpec) -> dict[str, RobotModel]:
    """The controller's model of each arm the cases of ``spec`` run on, by robot name."""
    robots = {c.scenario.robot for c in spec.cases}
    return {name: robot_description(name).model() for name in sorted(robots)}


def start_posture_violations(spec: CompareSpec, models: Mapping[str, RobotModel]) -> list[str]:
    """Cases whose start posture comes closer than ``start_margin`` to a joint limit of
    their arm (``models``: by robot name, see :func:`case_models`)."""
    bad = []
    for case in spec.cases:
        lim = models[case.scenario.robot].limits
        q = np.array(case.scenario.start_q)
        gap = np.minimum(q - lim.lower, lim.upper - q)
        if q.shape != lim.lower.shape or np.any(gap < spec.start_margin):
            bad.append(f'{case.name}: distance to the limits {np.round(gap, 3).tolist()} rad')
    return bad


# --------------------------------------------------------------------------- the loop
