"""The comparison: eq. 16, the paper's QP, the dynamics QP and TSID side by side.

Every row drives the same pybullet arm (perfect model) through the same cases of
``config/scenarios/compare.yaml`` (:mod:`uosc_ros.experiments.compare_spec`), in the one
experiment loop (:func:`uosc_ros.experiments.simulate.simulate`). A row is the core in one
mode (``osc`` = eq. 16, ``qp`` = eq. 28–31, ``dynamics_qp``, with its fault reaction
computed inline) or the TSID peer (:class:`~uosc_ros.peers.tsid_client.TsidPeer`, its own
process), whose failed joint is the actuation bound [0, 0].

What is logged beside the true hand position (so the metrics do not trust the controllers):

- ``raw``: each controller's command before any clipping (``ControlOutput.tau_raw``: eq. 16
  at the reference the core used, Γ = A q̈ + b + g of the dynamics QP; TSID's reply). A
  tick is *clipped* when some actuated joint's raw torque leaves its limit by more than
  ``CLIP_TOL``;
- ``contact``: the emulator's joint-limit contacts after the step;
- ``slack``: the dynamics QP's limit slack (rows of actuated and of failed joints apart);
- ``compute``: ``ControlOutput.compute_time`` (the whole core step), or the time TSID's
  server measures around ``computeProblemData``, ``solve`` and ``getActuatorForces``.

Metrics and targets: :mod:`uosc_ros.experiments.compare_report`. There is no random number
anywhere: the same specification gives the same trajectories, bit for bit; only compute
times vary.
"""

from __future__ import annotations

import gc
from collections.abc import Callable, Sequence
from contextlib import ExitStack
from dataclasses import dataclass

import numpy as np

from uosc_ros.config import ControllerConfig, Mode
from uosc_ros.core.controller import ControllerCore
from uosc_ros.core.reaction import Reaction
from uosc_ros.dynamics_qp.solver import DynamicsQpSolution
from uosc_ros.emulator.arm import ArmEmulator
from uosc_ros.errors import ConfigError
from uosc_ros.experiments.compare_spec import (
    CaseSpec,
    CompareSpec,
    Peer,
    RowSpec,
    case_models,
    start_posture_violations,
)
from uosc_ros.experiments.controllers import CoreController
from uosc_ros.experiments.execution import ExecutionOptions, GridTask, run_tasks
from uosc_ros.experiments.robots import arm_model
from uosc_ros.experiments.runner import controller_config, make_trajectory
from uosc_ros.experiments.scenarios import RunSpec
from uosc_ros.experiments.simulate import Setup, Tick, simulate
from uosc_ros.factory import build_core
from uosc_ros.model import RobotModel
from uosc_ros.peers.tsid_client import TsidPeer, TsidSettings
from uosc_ros.reactions.plan_clock import PlanClock
from uosc_ros.reactions.sources import InlineRecovery, LoggedReactions
from uosc_ros.types import Controller

CLIP_TOL = 1e-6  # [N·m] raw torque beyond a limit by more than this counts as clipped


@dataclass
class CaseLog:
    """Time series of one row on one case, one entry per 1 ms tick (SI units)."""

    case: str
    row: str
    mode: Mode | Peer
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

    @classmethod
    def allocate(
        cls, case: CaseSpec, row: RowSpec, model: RobotModel, limits: tuple[np.ndarray, ...]
    ) -> CaseLog:
        """An empty log of the right size for ``row`` on ``case``."""
        sc = case.scenario
        n, k = int(round(sc.duration / sc.dt)), model.nv
        joints = tuple(model.joint_names)
        assert sc.fail_joints
        return cls(
            case=sc.name,
            row=row.label,
            mode=row.mode,
            dt=sc.dt,
            t_fail=sc.fail_time,
            failed=np.isin(np.array(joints), sc.fail_joints),
            joints=joints,
            torque_lower=np.array(limits[0], dtype=float),
            torque_upper=np.array(limits[1], dtype=float),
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


class CaseRecorder:
    """Fills a :class:`CaseLog` from the experiment loop (a ``TickRecorder``)."""

    def __init__(self, log: CaseLog, model: RobotModel, on_tick: Callable[[], object] | None):
        self.log, self.model, self.on_tick = log, model, on_tick
        self._emulator: ArmEmulator | None = None

    def begin(self, emulator: ArmEmulator) -> None:
        self._emulator = emulator

    def record(self, i: int, tick: Tick) -> None:
        log, step = self.log, tick.step
        log.q[i] = tick.q
        log.v[i] = tick.v
        log.x[i] = self.model.ee_position(tick.q)
        log.x_des[i] = tick.target.x
        log.tau[i] = step.tau
        log.raw[i] = step.tau_raw
        assert self._emulator is not None
        log.contact[i] = self._emulator.limit_contacts(tick.q_next)
        log.compute[i] = step.compute_time
        log.status[i] = step.status
        solution = None if step.output is None else step.output.solution
        if isinstance(solution, DynamicsQpSolution) and solution.slack.size:
            s = np.abs(solution.slack).reshape(2, -1).max(axis=0)
            failed = tick.mask.astype(bool)
            log.slack_actuated[i] = s[~failed].max(initial=0.0)
            log.slack_failed[i] = s[failed].max(initial=0.0)
        if self.on_tick is not None:
            self.on_tick()

    def snapshot(self, t: float, image: np.ndarray) -> None:
        pass

    def end(self, emulator: ArmEmulator) -> None:
        pass


def _peer(config: ControllerConfig, row: RowSpec, q0: np.ndarray, dt: float) -> TsidPeer:

    osc = config.osc
    options = {'posture_weight': 1e-5, 'bounds': 'posvelacc', 'kpj': osc.kpj, **row.tsid}
    settings = TsidSettings(
        urdf=config.urdf, joints=tuple(config.joints), ee_frame=config.ee_frame, kp=osc.kp,
        kv=osc.kv, kvj=osc.kvj, posture=tuple(float(v) for v in q0), dt=dt, **options,
    )  # fmt: skip
    return TsidPeer(settings)


def run_case(
    case: CaseSpec,
    row: RowSpec,
    model: RobotModel | None = None,
    on_tick: Callable[[], object] | None = None,
    clock: PlanClock | None = None,
) -> CaseLog:
    """Simulate one row on one case (see the module docstring); ``clock``: when a
    recovery row's delayed plans arrive (None: after their wall time)."""
    sc = case.scenario
    config = controller_config(sc, RunSpec(row.label, row.core_mode, row.controller))
    model = model or RobotModel(config.resolved_urdf(), config.ee_frame, list(config.joints))
    q0 = np.array(sc.start_q)
    trajectory = make_trajectory(sc, model.ee_position(q0))
    core = None if row.is_peer else build_core(config, model, preview=trajectory.sample)
    if core is not None and clock is not None and isinstance(core.reactions, InlineRecovery):
        core.reactions.clock = clock
    effort = model.limits.effort
    limits = (core.torque_lower, core.torque_upper) if core is not None else (-effort, effort)
    log = CaseLog.allocate(case, row, model, limits)
    with ExitStack() as stack:
        controller: Controller
        if core is not None:
            controller = CoreController(core)
        else:
            controller = stack.enter_context(_peer(config, row, q0, sc.dt))
        recorder = CaseRecorder(log, model, on_tick)
        log.wall_time = simulate(Setup(sc, trajectory), controller, recorder)
    reaction = None if core is None else core.failure_reactions.last
    if reaction is not None and core is not None and core.config.fault_plan.enabled:
        choice = reaction.choice
        log.reaction_time = reaction.compute_time
        log.reaction = 'plan' if reaction.plan is not None else 'QP'
        if choice is not None and not choice.use_plan:
            log.reaction = 'QP'
        i = int(np.argmax(log.t >= sc.fail_time - 0.5 * sc.dt))
        log.reaction_taken = Reaction(
            reaction.key, log.q[i], log.v[i], log.x_des[i], sc.fail_time, reaction.plan,
            choice, reaction.compute_time,
        )  # fmt: skip
    return log


def replay_compute(case: CaseSpec, row: RowSpec, log: CaseLog, repeats: int = 3) -> np.ndarray:
    """Compute time per tick [s] with the scheduler's noise taken out: the logged states
    (q, q̇, target, fault mask) go ``repeats`` times through a fresh controller (or TSID
    server), the whole sequence each time so that warm starts see the same history, and
    the per-tick minimum is kept. Nothing is applied to an arm. A fault reaction is the one
    the run chose (its plan and rollouts are not solved again: they are not a tick's work,
    see ``CaseLog.reaction_time``)."""
    sc = case.scenario
    config = controller_config(sc, RunSpec(row.label, row.core_mode, row.controller))
    trajectory = make_trajectory(sc, log.x[0])  # the hand at q₀, as in run_case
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
                controller: Controller
                if row.is_peer:
                    q0 = np.array(sc.start_q)
                    controller = stack.enter_context(_peer(config, row, q0, sc.dt))
                else:
                    core = ControllerCore(config)
                    core.warm_up()
                    if log.reaction_taken is not None:
                        core.set_reaction_source(LoggedReactions(log.reaction_taken))
                    controller = CoreController(core)
                mask = np.zeros_like(fail)
                for i in range(n):
                    t = log.t[i]
                    if not mask.any() and t >= sc.fail_time - 0.5 * sc.dt:
                        mask = fail
                    step = controller.step(log.q[i], log.v[i], trajectory.sample(t), mask, t)
                    best[i] = min(best[i], step.compute_time)
    finally:
        gc.unfreeze()
    return best


def compare_task(case: CaseSpec, row: RowSpec, repeats: int, clock: PlanClock | None) -> CaseLog:
    """One (case, row) of the comparison as a task of the execution layer: the run on the
    case's arm, and ``repeats`` replays of its compute time (0: none)."""
    log = run_case(case, row, arm_model(case.scenario.robot), clock=clock)
    if repeats:
        log.compute_replay = replay_compute(case, row, log, repeats)
    return log


def run_compare(
    spec: CompareSpec,
    progress: bool = True,
    replay: Sequence[str] = (),
    repeats: int = 3,
    options: ExecutionOptions | None = None,
    clock: PlanClock | None = None,
) -> dict[tuple[str, str], CaseLog]:
    """Every row on every case, keyed by (case, row) in the spec's order, through the
    execution layer (default: serial); checks the start postures first.

    :param replay: labels of the rows whose compute time is also measured by
        :func:`replay_compute` (``repeats`` times): on a cluster these replays share the
        machine's cores with other tasks, so their figures are the serial run's only.
    :param clock: when a recovery row's delayed plans arrive (None: their wall time).
    :raises ConfigError: a start posture closer than ``start_margin`` to a joint limit, or
        a task that failed (after its retry).
    """
    models = case_models(spec)
    bad = start_posture_violations(spec, models)
    if bad:
        raise ConfigError(f'start postures too close to a limit: {bad}')
    options = options or ExecutionOptions(workers=1, progress=progress, label='compare')
    tasks = [GridTask(f'{c.name}/{r.label}', compare_task,
                      (c, r, repeats if r.label in replay else 0, clock))
             for c in spec.cases for r in spec.rows]  # fmt: skip
    run = run_tasks(tasks, options)
    if not run.ok:
        raise ConfigError('compare: ' + '; '.join(run.failures()))
    return {(c.name, r.label): o.value for (c, r), o in
            zip(((c, r) for c in spec.cases for r in spec.rows), run.outcomes, strict=True)
            if o.value is not None}  # fmt: skip
