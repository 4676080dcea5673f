"""The comparison of issue 8: eq. 16, the paper's QP, the dynamics QP and TSID side by side.

Every row drives the same pybullet arm (``ArmEmulator``, perfect model) through the same
cases of ``config/scenarios/compare.yaml``: regulation after an RShSag (ShP) failure from
several start postures, ShR and ShY failures, and the triangle of Fig. 5. A row is either
``ControllerCore`` in one mode (``osc`` = eq. 16, ``qp`` = eq. 28–31, ``dynamics_qp``) or
the TSID peer (:class:`~uosc_ros.peers.tsid_client.TsidPeer`, its own process), whose
failed joint is the actuation bound [0, 0].

One tick k (t = k·dt), the order of ``uosc_ros.experiments.runner``::

    at t ≥ t_f: emu.fail_joint(j); core.set_fault_mask(m)  (the peer gets m per request)
    m = emu.measure()
    τ_raw = controller(m.q, m.q̇, traj.sample(t))
    τ = clip(τ_raw, τ_lb, τ_ub), τ_j = 0 on failed joints
    emu.set_command(τ); emu.step()

What is logged beside the true hand position (so the metrics do not trust the controllers):

- ``raw``: the command before any clipping, recomputed outside the timed step: eq. 16 with
  the reference the core used (ẍ* for ``osc``, ẍ′ for ``qp``: eq. 29 is eq. 16 at ẍ′),
  Γ = A q̈ + b + g of the QP's q̈ for ``dynamics_qp`` (its own clip hidden), TSID's reply.
  A tick is *clipped* when some actuated joint's raw torque leaves its limit by more than
  ``CLIP_TOL``;
- ``contact``: the emulator's joint-limit contacts after the step, actuated and failed
  joints apart (a free-swinging joint may reach its stop whatever a controller does);
- ``slack``: the dynamics QP's limit slack (rows of actuated and of failed joints apart);
- ``compute``: ``ControlOutput.compute_time`` (the whole core step), or the time TSID's
  server measures around ``computeProblemData``, ``solve`` and ``getActuatorForces``.

Metrics and the targets of the issue are in :mod:`uosc_ros.experiments.compare_report`.
There is no random number anywhere (perfect model, no noise, no pushes): the same
specification gives the same trajectories, bit for bit; only compute times vary.
"""

from __future__ import annotations

import gc
import time
from collections.abc import Callable, Mapping, Sequence
from contextlib import ExitStack
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from uosc_ros.config import COMAN_JOINTS, MODES
from uosc_ros.controller import ControllerCore, ControlOutput
from uosc_ros.errors import ConfigError
from uosc_ros.experiments.runner import controller_config, make_emulator, make_trajectory
from uosc_ros.experiments.scenarios import RunSpec, Scenario, scenario_from_mapping
from uosc_ros.model import RobotModel
from uosc_ros.osc import OscTerms, UnderactuatedOsc, null_space_acceleration
from uosc_ros.reaction_worker import Reaction
from uosc_ros.resources import config_path, urdf_path

CLIP_TOL = 1e-6  # [N·m] raw torque beyond a limit by more than this counts as clipped
GROUPS = ('regulation', 'failure', 'tracking')
TSID_OPTIONS = {'posture_weight', 'bounds', 'kpj'}  # TsidPeer keywords a row may set


@dataclass(frozen=True)
class RowSpec:
    """One controller of the comparison: a ``ControllerCore`` mode or the TSID peer."""

    label: str
    mode: str  # a ControllerCore mode, or 'tsid'
    controller: Mapping[str, Any] = field(default_factory=dict)  # ControllerConfig overrides
    tsid: Mapping[str, Any] = field(default_factory=dict)  # TsidPeer keywords (mode tsid)
    note: str = ''

    @property
    def is_peer(self) -> bool:
        """Whether the row is the TSID peer."""
        return self.mode == 'tsid'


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
        from dataclasses import replace

        return replace(self, rows=tuple(r for r in self.rows if not r.is_peer))

    def shortened(self, after: float, cases: Sequence[str] | None = None) -> CompareSpec:
        """At most ``after`` seconds after each failure, optionally only some cases (tests)."""
        from dataclasses import replace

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
    mode = str(data.get('mode', label))
    if mode not in MODES + ('tsid',):
        raise ConfigError(f'{source}: row {label!r} has mode {mode!r}, not one of {MODES}, tsid')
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
    if not failure.get('joint'):
        raise ConfigError(f'{source}: case {data.get("name")!r} needs a failure joint')
    if after is not None:  # duration = time of the failure + the time after it
        data['duration'] = float(failure.get('time', 0.0)) + float(after)
    data.setdefault('dt', dt)
    data['controller'] = {**shared, **dict(data.get('controller') or {})}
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


def start_posture_violations(spec: CompareSpec, model: RobotModel) -> list[str]:
    """Cases whose start posture comes closer than ``start_margin`` to a joint limit."""
    lim = model.limits
    bad = []
    for case in spec.cases:
        q = np.array(case.scenario.start_q)
        gap = np.minimum(q - lim.lower, lim.upper - q)
        if q.shape != lim.lower.shape or np.any(gap < spec.start_margin):
            bad.append(f'{case.name}: distance to the limits {np.round(gap, 3).tolist()} rad')
    return bad


# --------------------------------------------------------------------------- the loop


@dataclass
class CaseLog:
    """Time series of one row on one case, one entry per 1 ms tick (SI units)."""

    case: str
    row: str
    mode: str
    dt: float
    t_fail: float
    failed: np.ndarray  # bool (k,): the joints that fail at t_fail
    joints: tuple[str, ...]
    torque_lower: np.ndarray  # (k,)
    torque_upper: np.ndarray
    velocity_limit: np.ndarray  # (k,) q̇_max of the URDF [rad/s]
    t: np.ndarray  # (N,)
    q: np.ndarray  # true joint positions before the step (N, k)
    v: np.ndarray  # true joint velocities before the step (N, k)
    x: np.ndarray  # true hand position before the step (N, 3)
    x_des: np.ndarray  # (N, 3)
    tau: np.ndarray  # the command sent (N, k)
    raw: np.ndarray  # the command before clipping (N, k), see the module docstring
    contact: np.ndarray  # bool (N, k): joint at a position limit after the step
    slack_actuated: np.ndarray  # max |slack| on rows of actuated joints (N,) [rad/s²]
    slack_failed: np.ndarray  # max |slack| on rows of failed joints (N,)
    compute: np.ndarray  # [s] (N,)
    status: list[str]
    compute_replay: np.ndarray | None = None  # [s] (N,) see ``replay_compute``
    wall_time: float = 0.0  # [s]
    reaction_time: float | None = None  # [s] fault plan + rollouts, one tick of ``compute``
    reaction: str = ''  # 'plan' or 'QP' (the reaction the rollouts chose), '' without plan
    reaction_taken: Reaction | None = None  # what the core chose, for ``replay_compute``


class _RawTorque:
    """The command of a core row before ``ControllerCore``'s (and the QPs' own) clipping."""

    def __init__(self, core: ControllerCore) -> None:
        self.core = core
        self.osc = UnderactuatedOsc(rcond=core.config.rcond)
        self._terms: OscTerms | None = None

    def __call__(self, out: ControlOutput) -> np.ndarray:
        core, state = self.core, self.core.state
        sol = out.solution
        if out.status in ('task_dropped', 'non_finite_torque'):
            return out.tau.copy()  # the safe torque, clipped by construction
        if core.mode == 'dynamics_qp' and sol is not None:
            if not sol.found:
                return out.tau.copy()
            raw = state.A @ sol.q_dd + state.h  # Γ = A q̈ + b + g, eq. 1
            raw[core.actuation.unactuated] = 0.0  # the equality's residual is reported apart
            return np.asarray(raw)
        self._terms = self.osc.terms(state, core.actuation, self._terms)
        if core.mode == 'gravity':
            return self._terms.bias_torque.copy()
        assert core.posture is not None
        cfg = core.config
        q_dd_null = null_space_acceleration(cfg.kpj, cfg.kvj, state.q, state.v, core.posture)
        return np.asarray(self.osc.torque(self._terms, out.x_dd_cmd, q_dd_null))


def _clip(raw: np.ndarray, lower: np.ndarray, upper: np.ndarray, failed: np.ndarray) -> np.ndarray:
    tau = np.clip(raw, lower, upper)
    tau[failed] = 0.0
    return tau


def run_case(
    case: CaseSpec,
    row: RowSpec,
    model: RobotModel | None = None,
    on_tick: Callable[[], object] | None = None,
) -> CaseLog:
    """Simulate one row on one case (see the module docstring for the tick)."""
    sc = case.scenario
    config = controller_config(
        sc, RunSpec(row.label, 'osc' if row.is_peer else row.mode, row.controller)
    )
    core = None if row.is_peer else ControllerCore(config, model)
    model = (
        core.model
        if core is not None
        else (model or RobotModel(urdf_path(), 'RBall', list(COMAN_JOINTS)))
    )
    k = model.nv
    joints = tuple(config.joints)
    effort = model.limits.effort
    lower = core.torque_lower if core is not None else -effort
    upper = core.torque_upper if core is not None else effort
    q0 = np.array(sc.start_q)
    traj = make_trajectory(sc, model.ee_position(q0))
    if core is not None:
        core.target_preview = traj.sample
    n = int(round(sc.duration / sc.dt))
    fail = np.zeros(k)
    assert sc.fail_joint is not None
    fail[joints.index(sc.fail_joint)] = 1.0
    fail_bool = fail == 1.0
    log = CaseLog(
        case=sc.name,
        row=row.label,
        mode=row.mode,
        dt=sc.dt,
        t_fail=sc.fail_time,
        failed=fail_bool,
        joints=joints,
        torque_lower=np.array(lower, dtype=float),
        torque_upper=np.array(upper, dtype=float),
        velocity_limit=np.array(model.limits.velocity, dtype=float),
        t=np.arange(n) * sc.dt,
        q=np.zeros((n, k)),
        v=np.zeros((n, k)),
        x=np.zeros((n, 3)),
        x_des=np.zeros((n, 3)),
        tau=np.zeros((n, k)),
        raw=np.zeros((n, k)),
        contact=np.zeros((n, k), dtype=bool),
        slack_actuated=np.zeros(n),
        slack_failed=np.zeros(n),
        compute=np.zeros(n),
        status=[''] * n,
    )
    raw_of = _RawTorque(core) if core is not None else None
    mask = np.zeros(k)
    t_wall = time.perf_counter()
    with ExitStack() as stack:
        peer = stack.enter_context(_start_peer(config, row, q0, sc.dt)) if row.is_peer else None
        emu = make_emulator(sc, False)
        stack.callback(emu.close)
        for i in range(n):
            t = i * sc.dt
            if not mask.any() and t >= sc.fail_time - 0.5 * sc.dt:
                emu.fail_joint(sc.fail_joint)
                mask = fail
                if core is not None:
                    core.set_fault_mask(mask)
            m = emu.measure()
            q_true, v_true = emu.true_q_v()
            target = traj.sample(t)
            if core is not None and raw_of is not None:
                out = core.step(np.asarray(m.q), np.asarray(m.v), target, stamp=t)
                raw = raw_of(out)
                tau = out.tau
                log.compute[i] = out.compute_time
                log.status[i] = out.status
                slack = getattr(out.solution, 'slack', None)
                if slack is not None:
                    s = np.abs(np.asarray(slack)).reshape(2, k).max(axis=0)
                    log.slack_actuated[i] = s[~mask.astype(bool)].max(initial=0.0)
                    log.slack_failed[i] = s[mask.astype(bool)].max(initial=0.0)
            else:
                assert peer is not None
                raw, log.compute[i] = peer.step(np.asarray(m.q), np.asarray(m.v), target, mask, t)
                tau = _clip(raw, lower, upper, mask.astype(bool))
                log.status[i] = peer.status
            emu.set_command(tau)
            emu.step()
            log.q[i] = q_true
            log.v[i] = v_true
            log.x[i] = model.ee_position(q_true)
            log.x_des[i] = target.x
            log.tau[i] = tau
            log.raw[i] = raw
            log.contact[i] = emu.joint_limit_contacts()
            if on_tick is not None:
                on_tick()
    log.wall_time = time.perf_counter() - t_wall
    if core is not None and core.reaction_time is not None:
        log.reaction_time = core.reaction_time
        log.reaction = 'plan' if core.choice is None or core.choice.use_plan else 'QP'
        i = int(np.argmax(log.t >= sc.fail_time - 0.5 * sc.dt))
        key = core.actuation.unactuated.tobytes()
        log.reaction_taken = Reaction(
            key, log.q[i], log.v[i], log.x_des[i], sc.fail_time, core.chosen, core.choice,
            core.reaction_time,
        )  # fmt: skip
    return log


def _start_peer(config: Any, row: RowSpec, q0: np.ndarray, dt: float) -> Any:
    from uosc_ros.peers.tsid_client import TsidPeer

    options = {'posture_weight': 1e-5, 'bounds': 'posvelacc', 'kpj': config.kpj, **row.tsid}
    return TsidPeer(
        joints=config.joints,
        ee_frame=config.ee_frame,
        kp=config.kp,
        kv=config.kv,
        kvj=config.kvj,
        posture=[float(v) for v in q0],
        dt=dt,
        **options,
    )


class _Logged:
    """A reaction source that answers a failure with the reaction a run logged."""

    def __init__(self, reaction: Reaction) -> None:
        self.reaction = reaction

    def observe(self, *_: Any) -> None:
        pass

    def request(self, *_: Any) -> Reaction:
        return self.reaction

    def poll(self, *_: Any) -> Reaction:
        return self.reaction


def replay_compute(case: CaseSpec, row: RowSpec, log: CaseLog, repeats: int = 3) -> np.ndarray:
    """Compute time per tick [s] with the scheduler's noise taken out: the logged states
    (q, q̇, target, fault mask) go ``repeats`` times through a fresh controller (or TSID
    server), the whole sequence each time so that warm starts see the same history, and
    the per-tick minimum is kept. Nothing is applied to an arm. A fault reaction is the one
    the run chose (its plan and rollouts are not solved again: they are not a tick's work,
    see ``CaseLog.reaction_time``)."""
    sc = case.scenario
    config = controller_config(
        sc, RunSpec(row.label, 'osc' if row.is_peer else row.mode, row.controller)
    )
    traj = make_trajectory(sc, log.x[0])  # the hand at q₀, as in run_case
    n = log.t.shape[0]
    # The logs of the runs so far out of the collector's reach, as the nodes do with their
    # start-up objects: a full collection over them is not a tick's work.
    gc.collect()
    gc.freeze()
    try:
        best = np.full(n, np.inf)
        fail = log.failed.astype(float)
        for _ in range(repeats):
            with ExitStack() as stack:
                peer = (
                    stack.enter_context(_start_peer(config, row, np.array(sc.start_q), sc.dt))
                    if row.is_peer
                    else None
                )
                core = None if row.is_peer else ControllerCore(config)
                if core is not None and log.reaction_taken is not None:
                    # The reaction the run chose, not solved again: the replay times ticks.
                    core.reaction_source = _Logged(log.reaction_taken)
                mask = np.zeros_like(fail)
                for i in range(n):
                    t = log.t[i]
                    if not mask.any() and t >= sc.fail_time - 0.5 * sc.dt:
                        mask = fail
                        if core is not None:
                            core.set_fault_mask(mask)
                    target = traj.sample(t)
                    if core is not None:
                        spent = core.step(log.q[i], log.v[i], target, stamp=t).compute_time
                    else:
                        assert peer is not None
                        spent = peer.step(log.q[i], log.v[i], target, mask, t)[1]
                    best[i] = min(best[i], spent)
    finally:
        gc.unfreeze()
    return best


def run_compare(
    spec: CompareSpec,
    progress: bool = True,
    model: RobotModel | None = None,
    replay: Sequence[str] = (),
    repeats: int = 3,
) -> dict[tuple[str, str], CaseLog]:
    """Every row on every case, keyed by (case, row); checks the start postures first.

    :param replay: labels of the rows whose compute time is also measured by
        :func:`replay_compute` (``repeats`` times).

    :raises ConfigError: a start posture closer than ``start_margin`` to a joint limit.
    """
    model = model or RobotModel(urdf_path(), 'RBall', list(COMAN_JOINTS))
    bad = start_posture_violations(spec, model)
    if bad:
        raise ConfigError(f'start postures too close to a limit: {bad}')
    total = sum(int(round(c.scenario.duration / c.scenario.dt)) for c in spec.cases)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=total * len(spec.rows), desc='compare', unit='step', unit_scale=True)
    logs = {}
    try:
        for case in spec.cases:
            for row in spec.rows:
                if bar is not None:
                    bar.set_postfix_str(f'{case.name}/{row.label}')
                tick = bar.update if bar is not None else None
                log = run_case(case, row, model, on_tick=tick)
                if row.label in replay:
                    log.compute_replay = replay_compute(case, row, log, repeats)
                logs[case.name, row.label] = log
    finally:
        if bar is not None:
            bar.close()
    return logs
