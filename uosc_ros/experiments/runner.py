"""The in-process experiment loop: ControllerCore + ArmEmulator, no ROS, 1 kHz ticks.

The same core as the controller node and the same physics as the emulator node, stepped
as fast as the machine allows. Every random number is seeded (mismatch, encoder noise,
pushes), so the same scenario gives the same numbers, bit for bit.

One tick k (t = k·dt)::

    m = emu.measure()                              # what the controller sees
    out = core.step(m.q, m.v, traj.sample(t))      # eq. 16 / QP torque, eq. 25 terms
    emu.set_command(out.tau); emu.step()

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

import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from tqdm import tqdm

from uosc_ros.config import ControllerConfig, load_controller_config
from uosc_ros.controller import ControllerCore, ControlOutput
from uosc_ros.emulator import ArmEmulator, EmulatorConfig, ModelMismatch
from uosc_ros.experiments.scenarios import PushSpec, RunSpec, Scenario
from uosc_ros.model import RobotModel
from uosc_ros.resources import urdf_path
from uosc_ros.trajectory import HoldPosition, Trajectory, TriangleTrajectory

SNAPSHOT_SIZE = (240, 240)  # [px] width, height of the arm pictures
# Side view of the arm (x across the picture: the ShP swing is mostly along x), aimed at
# the middle of shoulder and hand at the start (see ``snapshot_view``).
SNAPSHOT_VIEW: dict[str, Any] = {
    'distance': 1.3,  # [m]
    'yaw': 270.0,  # [deg]
    'pitch': -10.0,  # [deg]
}


@dataclass(frozen=True)
class Push:
    """A constant force at the hand from ``t_on`` to ``t_off`` [s, s, N]."""

    t_on: float
    t_off: float
    force: np.ndarray


def push_schedule(spec: PushSpec | None, t_fail: float, t_end: float) -> list[Push]:
    """The seeded pushes of a run: magnitudes U(lo, hi), directions uniform on the sphere.

    From ``t_fail + start`` on, one every ``duration + period ± jitter`` seconds; the last
    one ends at least ``period`` before ``t_end``.
    """
    if spec is None:
        return []
    rng = np.random.default_rng(spec.seed)
    pushes = []
    t = t_fail + spec.start
    # The last push ends at least one period before the end, so the recovery is seen.
    while t + spec.duration <= t_end - spec.period:
        direction = rng.normal(size=3)
        if spec.horizontal:
            direction[2] = 0.0
        direction /= np.linalg.norm(direction)
        magnitude = rng.uniform(*spec.magnitude)
        pushes.append(Push(t, t + spec.duration, magnitude * direction))
        t += spec.duration + spec.period + rng.uniform(-spec.jitter, spec.jitter)
    return pushes


def force_at(pushes: list[Push], t: float) -> np.ndarray:
    """The external force at time t [N]."""
    j = active_push(pushes, t)
    return pushes[j].force if j >= 0 else np.zeros(3)


def active_push(pushes: list[Push], t: float) -> int:
    """Index of the push acting at time t, or -1."""
    for j, push in enumerate(pushes):
        if push.t_on <= t < push.t_off:
            return j
    return -1


@dataclass
class RunLog:
    """Time series of one run, one row per 1 ms tick (SI units)."""

    scenario: str
    label: str
    mode: str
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
    """config/controller.yaml, then the scenario's overrides, then the run's."""
    overrides: dict[str, Any] = {**scenario.controller, **run.controller, 'mode': run.mode}
    for key, value in overrides.items():
        if isinstance(value, list):
            overrides[key] = tuple(value)
    return load_controller_config(**overrides)


def make_emulator(scenario: Scenario, mismatch: bool) -> ArmEmulator:
    """The pybullet arm at the start posture, with the scenario's mismatch when on."""
    cfg = EmulatorConfig(
        urdf=str(urdf_path()),
        dt=scenario.dt,
        initial_q=tuple(scenario.start_q),
        mismatch=ModelMismatch(**scenario.mismatch) if mismatch else ModelMismatch(),
    )
    emu = ArmEmulator(cfg)
    emu.reset(np.array(scenario.start_q))
    return emu


def snapshot_view(model: RobotModel, q0: np.ndarray) -> dict[str, Any]:
    """Camera of the arm pictures: ``SNAPSHOT_VIEW`` aimed between shoulder and hand."""
    hand = model.ee_position(q0)
    shoulder = np.array(model.data.oMi[1].translation)  # first joint, after ee_position
    return {**SNAPSHOT_VIEW, 'target': tuple(0.5 * (hand + shoulder))}


def _snapshot_ticks(scenario: Scenario, n: int) -> dict[int, float]:
    ticks = {}
    for ts in scenario.snapshots:
        k = min(n - 1, max(0, int(round(ts / scenario.dt))))
        ticks[k] = ts
    return ticks


def run(
    scenario: Scenario,
    spec: RunSpec,
    mismatch: bool = False,
    progress: bool | tqdm = True,
    snapshots: bool = True,
) -> RunLog:
    """Simulate one run of a scenario and return its time series.

    :param progress: show a tqdm bar over the simulated steps, or a bar to advance.
    :param snapshots: render the arm at ``scenario.snapshots`` (offscreen).
    """
    config = controller_config(scenario, spec)
    core = ControllerCore(config)
    model = core.model
    k = model.nv
    joints = tuple(config.joints)
    emu = make_emulator(scenario, mismatch)
    meas_state = model.new_state()
    n = int(round(scenario.duration / scenario.dt))
    dt = scenario.dt
    fail_idx = joints.index(scenario.fail_joint) if scenario.fail_joint else None
    fail_mask = np.zeros(k)
    if fail_idx is not None:
        fail_mask[fail_idx] = 1.0
    x0 = model.ee_position(np.array(scenario.start_q))
    traj = make_trajectory(scenario, x0)
    core.target_preview = traj.sample
    pushes = push_schedule(scenario.pushes, scenario.fail_time, scenario.duration)
    shots = _snapshot_ticks(scenario, n) if snapshots else {}
    view = snapshot_view(model, np.array(scenario.start_q))
    h_a = np.array(config.h_a)
    h_u = np.array(config.h_u)

    def arr(*shape: int) -> np.ndarray:
        return np.zeros((n, *shape))

    log = RunLog(
        scenario=scenario.name,
        label=spec.label,
        mode=spec.mode,
        mismatch=mismatch,
        dt=dt,
        t_fail=scenario.fail_time if fail_idx is not None else None,
        fail_joint=scenario.fail_joint,
        joints=joints,
        config=config,
        effort=np.maximum(np.abs(core.torque_lower), np.abs(core.torque_upper)),
        t=np.arange(n) * dt,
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
    bar = _progress(progress, n, f'{scenario.name}/{log.name}')
    failed = False
    no_force = np.zeros(3)
    force, push = no_force, -1  # what the emulator applies (set again only on a change)
    emu.set_external_force(force)
    noisy = emu.has_sensor_noise
    outputs: list[ControlOutput] = []
    t0 = time.perf_counter()
    try:
        q_true, v_true = emu.true_q_v()  # copies
        for i in range(n):
            t = i * dt
            if fail_idx is not None and not failed and t >= scenario.fail_time - 0.5 * dt:
                emu.fail_joint(joints[fail_idx])
                core.set_fault_mask(fail_mask)
                failed = True
            j = active_push(pushes, t)
            if j != push:
                push, force = j, pushes[j].force if j >= 0 else no_force
                emu.set_external_force(force)
            if i in shots:
                log.snapshots.append((t, np.asarray(emu.render(*SNAPSHOT_SIZE, **view))))
            if noisy:
                m = emu.measure()
                q_meas, v_meas = m.q, m.v
            else:  # the measurement is the true state, already read
                q_meas, v_meas = q_true, v_true
            out = core.step(q_meas, v_meas, traj.sample(t), stamp=t)
            # Measured task acceleration from the true state (module docstring): the core's
            # J, J̇q̇ and x when it saw the truth (no sensor noise), else a separate update.
            if noisy:
                model.update(meas_state, q_true, v_true, t)
                truth = meas_state
            else:
                truth = core.state
            emu.set_command(out.tau)
            if noisy:
                emu.step()  # its measurement draws noise: keep the random stream as it was
            else:
                emu.advance()  # the state is read below; no measurement to build
            q_next, v_next = emu.true_q_v()
            log.x_dd_meas[i] = truth.J @ ((v_next - v_true) / dt) + truth.jdot_qdot
            log.x[i] = truth.x
            log.q[i] = q_true
            log.v[i] = v_true
            log.force[i] = force
            log.saturated[i] = out.saturated
            log.status[i] = out.status
            outputs.append(out)  # its arrays are fresh every tick: stacked after the loop
            q_true, v_true = q_next, v_next
            if bar is not None:
                bar.update(1)
        # After the loop: the outputs' series, the eq. 28 cost of every tick (vectorised),
        # and the joints at a limit after each step (the next row's state; last: the final).
        if n:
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
        log.qp_cost[:] = eq28_cost(
            h_a, h_u, log.x_dd_ref, log.x_a, log.x_u1, log.x_u2, log.jdot_qdot
        )
        if n:
            log.limits[:-1] = emu.limit_contacts(log.q[1:])
            log.limits[-1] = emu.limit_contacts(q_true)
    finally:
        emu.close()
        if bar is not None and bar is not progress:
            bar.close()
    log.wall_time = time.perf_counter() - t0
    return log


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
) -> Iterator[RunLog]:
    """Every run of a scenario, for each mismatch setting (``off``/``on``/``both``)."""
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
                )
    finally:
        if bar is not None:
            bar.close()
