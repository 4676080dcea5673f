"""The offline runner: a scenario's runs through the one experiment loop, logged per tick.

The same core as the controller node and the same physics as the emulator node
(:func:`uosc_ros.experiments.simulate.simulate`), stepped as fast as the machine allows.

The measured end-effector acceleration of tick k uses the TRUE joint state and the
velocity the physics reached one step later:

    ẍ_k = J(q_k) (q̇_{k+1} − q̇_k) / dt + J̇q̇(q_k, q̇_k),

J and J̇q̇ computed through the controller's model: with a noiseless measurement (q, q̇ equal
to the truth bit for bit) they are the ones the core has just computed for its tick, which
are reused; otherwise (encoder noise) a separate ``RobotState`` is updated. With a
semi-implicit Euler integrator (q̇_{k+1} = q̇_k + dt q̈_k) this is J q̈_k + J̇q̇ exactly,
so it is compared with ``out.decomposition.x_dd_predicted`` (J A⁻¹(Γ − b − g) + J̇q̇) and
``x_dd_eq25`` (ẍ_a + ẍ_u1 + ẍ_u2 + J̇q̇) without any differentiation noise.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from tqdm import tqdm

from uosc_ros.config import ControllerConfig, Mode, load_controller_config
from uosc_ros.config.mapping import merge, nest
from uosc_ros.core.controller import ControllerCore
from uosc_ros.emulator.arm import ArmEmulator
from uosc_ros.errors import ConfigError
from uosc_ros.experiments.controllers import CoreController, DetectingController
from uosc_ros.experiments.pushes import push_schedule
from uosc_ros.experiments.robots import robot_description
from uosc_ros.experiments.scenarios import RunSpec, Scenario
from uosc_ros.experiments.simulate import Setup, Tick, simulate, snapshot_view
from uosc_ros.factory import build_core
from uosc_ros.model import RobotModel
from uosc_ros.trajectory import HoldPosition, Trajectory, TriangleTrajectory
from uosc_ros.types import ControlOutput

Detection = Literal['off', 'announced', 'silent']
DETECTIONS: tuple[str, ...] = ('off', 'announced', 'silent')


@dataclass
class RunLog:
    """Time series of one run, one row per 1 ms tick (SI units)."""

    scenario: str
    label: str
    mode: Mode
    mismatch: bool
    dt: float
    t_fail: float | None
    fail_joint: str | None
    joints: tuple[str, ...]
    config: ControllerConfig
    effort: np.ndarray  # torque limits [N·m] (k,)
    t: np.ndarray
    q: np.ndarray  # true joint positions (N, k)
    v: np.ndarray  # true joint velocities (N, k)
    tau: np.ndarray  # commanded torque (N, k)
    x: np.ndarray  # true end-effector position (N, 3)
    x_des: np.ndarray
    x_dd_ref: np.ndarray  # ẍ* of eq. 11
    x_dd_cmd: np.ndarray  # ẍ′ (qp) or ẍ* (osc)
    x_dd_meas: np.ndarray
    x_dd_pred: np.ndarray  # J A⁻¹(Γ − b − g) + J̇q̇ of the model
    x_dd_eq25: np.ndarray  # ẍ_a + ẍ_u1 + ẍ_u2 + J̇q̇
    x_u2: np.ndarray
    jdot_qdot: np.ndarray
    x_a: np.ndarray
    x_u1: np.ndarray
    qp_cost: np.ndarray  # eq. 28 at the commanded reference (N,)
    force: np.ndarray  # external force at the hand (N, 3)
    limits: np.ndarray  # joint at a position limit (N, k) bool
    saturated: np.ndarray  # some torque was clipped (N,) bool
    status: list[str]
    snapshots: list[tuple[float, np.ndarray]] = field(default_factory=list)
    wall_time: float = 0.0  # [s]

    @property
    def name(self) -> str:
        """File stem of the run: label, with ``-mismatch`` when the model was wrong."""
        return self.label + ('-mismatch' if self.mismatch else '')


def eq28_cost(
    h_a: np.ndarray,
    h_u: np.ndarray,
    x_dd_ref: np.ndarray,
    x_a: np.ndarray,
    x_u1: np.ndarray,
    x_u2: np.ndarray,
    jdot_qdot: np.ndarray,
) -> np.ndarray:
    """½(χ_aᵀ H_a χ_a + χ_uᵀ H_u χ_u), eq. 28, in the package's convention (uosc_ros.osc).

    χ_a = ẍ* − (ẍ′_a + J̇q̇) and χ_u = ẍ′_u1 + ẍ_u2, with ẍ′_a = J SᵀS J̄ ẍ′ and
    ẍ′_u1 = J(I − SᵀS) J̄ ẍ′ for the reference ẍ′ actually used (ẍ′ = ẍ* without the QP).
    The vectors may be (3,) or stacked (N, 3): one cost per row (a 0-d array for one).
    """
    chi_a = x_dd_ref - x_a - jdot_qdot
    chi_u = x_u1 + x_u2
    return np.asarray(
        0.5 * (np.sum(h_a * chi_a * chi_a, axis=-1) + np.sum(h_u * chi_u * chi_u, axis=-1))
    )


def make_trajectory(scenario: Scenario, x0: np.ndarray) -> Trajectory:
    """The scenario's reference through the start point ``x0``."""
    spec = scenario.trajectory
    if spec.kind == 'triangle':
        t_start = scenario.fail_time if spec.t_start is None else spec.t_start
        return TriangleTrajectory(x0, side=spec.side, duration=spec.duration, t_start=t_start)
    return HoldPosition(x0)


def controller_config(scenario: Scenario, run: RunSpec) -> ControllerConfig:
    """config/controller.yaml, then the scenario's arm (URDF, joints, hand frame), then the
    scenario's overrides, then the run's (nested groups merge: a run's ``{osc: {kp: 1}}``
    keeps the scenario's other ``osc`` keys)."""
    arm = robot_description(scenario.robot).controller_overrides()
    overrides: dict[str, Any] = merge(merge(merge(arm, nest(scenario.controller)),
                                            nest(run.controller)), {'mode': run.mode})  # fmt: skip
    return load_controller_config(**overrides)


class RunRecorder:
    """Builds the :class:`RunLog` of one run of the core (a :class:`TickRecorder`)."""

    def __init__(self, log: RunLog, core: ControllerCore) -> None:
        self.log = log
        self.core = core
        self._truth = core.model.new_state()
        self._outputs: list[ControlOutput] = []
        self._noisy = False

    def begin(self, emulator: ArmEmulator) -> None:
        self._noisy = emulator.has_sensor_noise

    def record(self, i: int, tick: Tick) -> None:
        log = self.log
        # Measured task acceleration from the true state (module docstring): the core's
        # J, J̇q̇ and x when it saw the truth (no sensor noise), else a separate update.
        if self._noisy:
            self.core.model.update(self._truth, tick.q, tick.v, tick.t)
            truth = self._truth
        else:
            truth = self.core.state
        log.x_dd_meas[i] = truth.J @ ((tick.v_next - tick.v) / log.dt) + truth.jdot_qdot
        log.x[i] = truth.x
        log.q[i] = tick.q
        log.v[i] = tick.v
        log.force[i] = tick.force
        out = tick.step.output
        assert out is not None
        log.saturated[i] = out.saturated
        log.status[i] = out.status_text
        self._outputs.append(out)  # its arrays are fresh every tick: stacked at the end

    def snapshot(self, t: float, image: np.ndarray) -> None:
        self.log.snapshots.append((t, image))

    def end(self, emulator: ArmEmulator) -> None:
        """The outputs' series, the eq. 28 cost of every tick (vectorised), and the joints
        at a limit after each step (the next row's state; the last: the final state)."""
        log, outputs = self.log, self._outputs
        if outputs:
            log.tau[:] = [o.tau for o in outputs]
            log.x_des[:] = [o.x_des for o in outputs]
            log.x_dd_ref[:] = [o.x_dd_ref for o in outputs]
            log.x_dd_cmd[:] = [o.x_dd_cmd for o in outputs]
            decomposition = [o.decomposition for o in outputs]
            log.x_dd_pred[:] = [d.x_dd_predicted for d in decomposition]
            log.x_dd_eq25[:] = [d.x_dd_eq25 for d in decomposition]
            log.x_u2[:] = [d.x_u2 for d in decomposition]
            log.jdot_qdot[:] = [d.jdot_qdot for d in decomposition]
            log.x_a[:] = [d.x_a for d in decomposition]
            log.x_u1[:] = [d.x_u1 for d in decomposition]
            log.limits[:-1] = emulator.limit_contacts(log.q[1:])
            log.limits[-1] = emulator.joint_limit_contacts()
        cfg = log.config.task_qp
        log.qp_cost[:] = eq28_cost(
            np.array(cfg.h_a), np.array(cfg.h_u), log.x_dd_ref, log.x_a, log.x_u1, log.x_u2,
            log.jdot_qdot,
        )  # fmt: skip


def run(
    scenario: Scenario,
    spec: RunSpec,
    mismatch: bool = False,
    progress: bool | tqdm = True,
    snapshots: bool = True,
    detection: Detection = 'off',
) -> RunLog:
    """Simulate one run of a scenario and return its time series.

    :param progress: show a tqdm bar over the simulated steps, or a bar to advance.
    :param snapshots: render the arm at ``scenario.snapshots`` (offscreen).
    :param detection: ``off``: the core is told of the failure (as before the detector);
        ``announced``: the failure detector runs beside the core, the failure is announced
        too (the node's ``fault_source`` union); ``silent``: the failure is not announced,
        only the detector can find it (:class:`DetectingController`).
    """
    if detection not in DETECTIONS:
        raise ValueError(f'detection must be one of {DETECTIONS}, not {detection!r}')
    config = controller_config(scenario, spec)
    model = RobotModel(config.resolved_urdf(), config.ee_frame, list(config.joints))
    q0 = np.array(scenario.start_q)
    trajectory = make_trajectory(scenario, model.ee_position(q0))
    core = build_core(config, model, preview=trajectory.sample)
    log = new_run_log(scenario, spec, mismatch, core)
    setup = Setup(
        scenario,
        trajectory,
        mismatch,
        tuple(push_schedule(scenario.pushes, scenario.fail_time, scenario.duration)),
        snapshot_view(model, q0) if snapshots else None,
        silent_drives=detection == 'silent',
    )
    n = int(round(scenario.duration / scenario.dt))
    bar = _progress(progress, n, f'{scenario.name}/{log.name}')
    try:
        controller = (
            CoreController(core)
            if detection == 'off'
            else DetectingController(core, announce=detection == 'announced')
        )
        log.wall_time = simulate(setup, controller, RunRecorder(log, core), bar)
    finally:
        if bar is not None and bar is not progress:
            bar.close()
    return log


def new_run_log(scenario: Scenario, spec: RunSpec, mismatch: bool, core: ControllerCore) -> RunLog:
    """An empty log of the right size for one run of ``core`` through ``scenario``."""
    if len(scenario.fail_joints) > 1:  # its log and MCAP export carry one failed joint
        raise ConfigError(
            f'{scenario.name}: a run fails one joint; several at once run in the comparison '
            'and recovery experiments'
        )
    n = int(round(scenario.duration / scenario.dt))
    k = core.model.nv

    def arr(*shape: int) -> np.ndarray:
        return np.zeros((n, *shape))

    return RunLog(
        scenario=scenario.name,
        label=spec.label,
        mode=spec.mode,
        mismatch=mismatch,
        dt=scenario.dt,
        t_fail=scenario.fail_time if scenario.fail_joint else None,
        fail_joint=scenario.fail_joint,
        joints=tuple(core.config.joints),
        config=core.config,
        effort=np.maximum(np.abs(core.torque_lower), np.abs(core.torque_upper)),
        t=np.arange(n) * scenario.dt,
        q=arr(k),
        v=arr(k),
        tau=arr(k),
        x=arr(3),
        x_des=arr(3),
        x_dd_ref=arr(3),
        x_dd_cmd=arr(3),
        x_dd_meas=arr(3),
        x_dd_pred=arr(3),
        x_dd_eq25=arr(3),
        x_u2=arr(3),
        jdot_qdot=arr(3),
        x_a=arr(3),
        x_u1=arr(3),
        qp_cost=np.zeros(n),
        force=arr(3),
        limits=np.zeros((n, k), dtype=bool),
        saturated=np.zeros(n, dtype=bool),
        status=[''] * n,
    )


def _progress(progress: bool | tqdm, n: int, desc: str) -> tqdm | None:
    if isinstance(progress, tqdm):
        progress.set_postfix_str(desc)
        return progress
    if progress:
        return tqdm(total=n, desc=desc, unit='step', unit_scale=True, leave=False)
    return None


def run_scenario(
    scenario: Scenario,
    mismatch: str | None = None,
    progress: bool = True,
    snapshots: bool = True,
    detection: Detection = 'off',
) -> Iterator[RunLog]:
    """Every run of a scenario, for each mismatch setting (``off``/``on``/``both``), with
    the failure detector as ``detection`` says (:func:`run`)."""
    flags = scenario.mismatch_settings(mismatch)
    n = int(round(scenario.duration / scenario.dt)) * len(flags) * len(scenario.runs)
    bar = tqdm(total=n, desc=scenario.name, unit='step', unit_scale=True) if progress else None
    try:
        for flag in flags:
            for spec in scenario.runs:
                yield run(
                    scenario,
                    spec,
                    flag,
                    progress=bar if bar is not None else False,
                    snapshots=snapshots,
                    detection=detection,
                )
    finally:
        if bar is not None:
            bar.close()
