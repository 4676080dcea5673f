"""The closed-loop runs of the silent-failure detector's offline evaluation.

The controller core (``ControllerCore``) drives the pybullet arm (``ArmEmulator``) at 1 kHz; a
joint fails silently (the core is not told) and the detector, fed the core's own
``RobotState`` and the previous command, tells it when it latches (``core.set_fault_mask``,
applied from the next tick). Each case also runs announced (the core and the detector are
told at the failure) for the hand-error comparison. Modes: ``osc``, ``dynamics_qp`` (both
with ``fault_plan`` off) and ``dynamics_qp+plan`` (the fault plan on, solved inline when the
core learns of the failure; slow, so only on q0 and the triangle). The command line is
``tools/evaluate_detection.py``, the tables and figure ``tools/detection_report.py``.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
from tqdm import tqdm

if __package__ in (None, ''):  # run as a script from a source checkout
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    sys.path.insert(0, str(Path(__file__).resolve().parent))

from uosc_ros.config import COMAN_JOINTS, load_controller_config
from uosc_ros.core.controller import ControllerCore
from uosc_ros.detection import DetectionConfig, FaultDetector, ResidualPattern
from uosc_ros.emulator.arm import ArmEmulator
from uosc_ros.emulator.config import EmulatorConfig, ModelMismatch
from uosc_ros.experiments.execution import ExecutionOptions, GridTask, run_tasks
from uosc_ros.factory import build_core
from uosc_ros.model import RobotModel
from uosc_ros.reactions.policy import TargetPreview
from uosc_ros.resources import urdf_path
from uosc_ros.trajectory import HoldPosition, Trajectory, TriangleTrajectory
from uosc_ros.types import TaskTarget

DT = 1e-3
MODEL = RobotModel(urdf_path(), 'RBall', COMAN_JOINTS)  # forward kinematics of the start
T_FAIL = 0.3  # [s] regulation: the arm has settled and the filters are warm
AFTER = 1.5  # [s] simulated after the failure
TRIANGLE_START, TRIANGLE_FAIL = 0.3, 1.3  # [s] the failure hits on the first edge
ROBUSTNESS = ModelMismatch(  # the robustness experiment's mismatch and sensor noise
    mass_scale_spread=0.1,
    joint_friction=0.2,
    joint_damping=0.05,
    encoder_noise=1e-4,
    velocity_noise=0.01,
)
# Start postures [rad]: the paper's q0 and four of the comparison's
# (config/scenarios/compare.yaml); ``drawn_postures`` adds three spread over the workspace.
NAMED_POSTURES: dict[str, tuple[float, ...]] = {
    'q0': (0.56, -0.2, 0.0, -1.0, 0.0, 0.0, 0.0),
    'raised': (0.88, -0.8, -0.5, -1.5, 0.0, 0.0, 0.0),
    'wrist': (0.55, -0.6, -0.4, -1.0, -0.8, 0.5, 0.0),
    'wide': (0.95, -1.2, 0.0, -1.2, 0.5, 0.0, -0.5),
    'yawed': (0.25, -0.5, 0.6, -1.2, 0.6, -0.4, 0.5),
}
FRACTIONS = (0.0, 0.3)
MODES = ('osc', 'dynamics_qp', 'dynamics_qp+plan')
PLAN_POSTURES = ('q0', 'triangle')  # dynamics_qp+plan only there (a plan takes seconds)


@dataclass(frozen=True)
class Case:
    """One closed-loop run: mode, start posture, failed joint and its delivered fraction."""

    mode: str
    posture: str
    q0: tuple[float, ...]
    joint: int
    fraction: float
    triangle: bool = False
    mismatch: bool = False

    @property
    def name(self) -> str:
        """A task name: mode/posture/joint/fraction (and the mismatch)."""
        return f'{self.mode}/{self.posture}/{self.joint}/{self.fraction:g}' + (
            '/mismatch' if self.mismatch else ''
        )

    @property
    def t_fail(self) -> float:
        return TRIANGLE_FAIL if self.triangle else T_FAIL


@dataclass
class Run:
    """What one run gives (times in s, torques in N·m, errors in m)."""

    latches: list[tuple[int, float, float, float]]  # joint, time, onset, fraction
    missing: float  # (1 − α)|τ_i| commanded at the failure tick
    threshold: float  # θ_i at the failure tick
    error: np.ndarray  # hand error norm from the failure on
    patterns: dict[str, int] = field(default_factory=dict)


def make_core(mode: str, preview: TargetPreview | None = None) -> ControllerCore:
    """The core of a mode of ``MODES``."""
    plan = mode == 'dynamics_qp+plan'
    config = load_controller_config(mode=mode.split('+')[0], fault_plan={'enabled': plan})
    return build_core(config, preview=preview)


def simulate(case: Case, announce: bool, config: DetectionConfig) -> Run:
    """One run of ``case``; announced, or silent (the detector tells the core)."""
    q0 = np.array(case.q0)
    mismatch = ROBUSTNESS if case.mismatch else ModelMismatch()
    emu = ArmEmulator(EmulatorConfig(initial_q=case.q0, mismatch=mismatch))
    emu.reset(q0)
    emu.silent_drives = not announce  # a silent drive reports its command as its effort
    x0 = MODEL.ee_position(q0)
    traj: Trajectory = (
        TriangleTrajectory(x0, t_start=TRIANGLE_START) if case.triangle else HoldPosition(x0)
    )
    core = make_core(case.mode, traj.sample)
    detector = FaultDetector(core.model.nv, core.model.limits, config)
    n = int(round((case.t_fail + AFTER) / DT))
    i_fail = int(round(case.t_fail / DT))
    mask = np.zeros(core.model.nv)
    mask[case.joint] = 1.0
    run = Run([], 0.0, 0.0, np.zeros(n - i_fail))
    noisy = emu.has_sensor_noise
    try:
        for i in range(n):
            t = i * DT
            if i == i_fail:
                emu.fail_joint(COMAN_JOINTS[case.joint], torque_fraction=case.fraction)
                if announce:
                    core.set_fault_mask(mask)
                    detector.set_announced(mask)
            m = emu.measure() if noisy else None
            q, v = (m.q, m.v) if m is not None else emu.true_q_v()
            target = traj.sample(t)
            out = core.step(q, v, target, stamp=t)
            result = detector.step(core.state, emu.reported_effort, t)  # the torque in force
            run.patterns[result.pattern.value] = run.patterns.get(result.pattern.value, 0) + 1
            failure = result.new_failure
            if failure is not None:
                run.latches.append((failure.joint, failure.time, failure.onset, failure.fraction))
                core.set_fault_mask(np.maximum(result.mask, core.actuation.as_mask()))
            if i == i_fail:
                run.missing = (1.0 - case.fraction) * abs(float(out.tau[case.joint]))
                run.threshold = float(detector.isolator.threshold[case.joint])
            if i >= i_fail:
                hand = emu.ee_position() if noisy else core.state.x
                run.error[i - i_fail] = np.linalg.norm(hand - target.x)
            emu.set_command(out.tau)
            emu.step() if noisy else emu.advance()
    finally:
        emu.close()
    return run


@dataclass
class CaseResult:
    """A case, silent and announced."""

    case: Case
    silent: Run
    announced: Run

    @property
    def first(self) -> tuple[int, float, float, float] | None:
        return self.silent.latches[0] if self.silent.latches else None

    @property
    def delay(self) -> float | None:
        """First latch − failure [s], when it names the failed joint after the failure."""
        first = self.first
        if first is None or self.wrong:
            return None
        return first[1] - self.case.t_fail

    @property
    def wrong(self) -> bool:
        """The first latch names another joint, or comes before the failure."""
        first = self.first
        return first is not None and (first[0] != self.case.joint or first[1] < self.case.t_fail)

    @property
    def rms(self) -> tuple[float, float]:
        """RMS hand error [m] from the failure on: silent, announced."""
        return _rms(self.silent.error), _rms(self.announced.error)


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(x * x))) if x.size else 0.0


def drawn_postures(count: int = 3, seed: int = 16) -> dict[str, tuple[float, ...]]:
    """Postures spread over the workspace: uniform draws ≥ 0.1 rad inside the limits with a
    well-conditioned task Jacobian (σ_min ≥ 0.15 m), picked one by one as the hand position
    farthest from those of the postures already chosen (the named ones first)."""
    model = make_core('osc').model
    state = model.new_state()
    rng = np.random.default_rng(seed)
    lower, upper = model.limits.lower + 0.1, model.limits.upper - 0.1
    candidates = []
    for _ in range(4000):
        q = rng.uniform(lower, upper)
        model.update(state, q, np.zeros(model.nv))
        if np.linalg.svd(state.J, compute_uv=False)[-1] >= 0.15:
            candidates.append((q, state.x.copy()))
    hands = [model.ee_position(np.array(q)) for q in NAMED_POSTURES.values()]
    chosen = {}
    for k in range(count):
        gaps = [min(float(np.linalg.norm(x - h)) for h in hands) for _, x in candidates]
        q, x = candidates.pop(int(np.argmax(gaps)))
        chosen[f'drawn-{k + 1}'] = tuple(round(float(a), 3) for a in q)
        hands.append(x)
    return chosen


def grid_cases(modes: list[str], mismatch: bool) -> list[Case]:
    """Every joint × every posture × ``FRACTIONS``, and every joint failing on the triangle
    (``dynamics_qp+plan``: q0 and the triangle only)."""
    cases = []
    postures = {**NAMED_POSTURES, **drawn_postures()}
    for mode in modes:
        for name, q0 in [*postures.items(), ('triangle', NAMED_POSTURES['q0'])]:
            if mode == 'dynamics_qp+plan' and name not in PLAN_POSTURES:
                continue
            for joint in range(len(COMAN_JOINTS)):
                for fraction in FRACTIONS:
                    cases.append(
                        Case(mode, name, q0, joint, fraction, name == 'triangle', mismatch)
                    )
    return cases


def case_result(case: Case, config: DetectionConfig) -> CaseResult:
    """One case, silent and announced (a task of the execution layer)."""
    return CaseResult(case, simulate(case, False, config), simulate(case, True, config))


def run_grid(
    cases: list[Case], config: DetectionConfig, options: ExecutionOptions | None = None
) -> list[CaseResult]:
    """Every case, through the execution layer (default: serial), in the cases' order;
    raises when a case failed after its retry (the grid's figures need every case)."""
    options = options or ExecutionOptions(workers=1, label='grid')
    run = run_tasks([GridTask(c.name, case_result, (c, config)) for c in cases], options)
    if not run.ok:
        raise RuntimeError('detection grid: ' + '; '.join(run.failures()))
    return run.values()


class RepeatingTriangle:
    """The triangle of Fig. 5 drawn every ``period`` seconds (3 s drawing, then a hold)."""

    def __init__(self, start: np.ndarray, period: float = 8.0, t0: float = 1.0) -> None:
        self.triangle = TriangleTrajectory(start, t_start=0.0)
        self.period, self.t0 = period, t0

    def sample(self, t: float) -> TaskTarget:
        return self.triangle.sample((t - self.t0) % self.period if t >= self.t0 else -1.0)


@dataclass(frozen=True)
class PushPlan:
    """A constant force [N] at the hand from ``t_on`` to ``t_off`` [s]."""

    t_on: float
    t_off: float
    force: np.ndarray


def random_pushes(duration: float, seed: int, max_force: float = 30.0) -> list[PushPlan]:
    """Pushes at random times: gaps U(0.3, 2.5) s, lengths U(0.05, 0.5) s, magnitudes
    U(2, max_force) N, directions uniform on the sphere."""
    rng = np.random.default_rng(seed)
    pushes: list[PushPlan] = []
    t = 1.0
    while True:
        t += rng.uniform(0.3, 2.5)
        length = rng.uniform(0.05, 0.5)
        if t + length > duration:
            return pushes
        direction = rng.normal(size=3)
        force = rng.uniform(2.0, max_force) * direction / np.linalg.norm(direction)
        pushes.append(PushPlan(t, t + length, force))
        t += length


@dataclass
class FalseAlarmRun:
    """What the long run without failures gives."""

    duration: float  # [s]
    seed: int
    pushes: int
    push_ticks: int
    alarms: list[tuple[float, int, str]]  # time [s], joint, pattern at the latch
    counts: dict[tuple[str, bool], int]  # (pattern, during a push) → ticks
    peak_quiet: np.ndarray  # max |z_i|/θ_i ≥ 0.2 s after any push, off the stops
    force_error: list[float]  # |F̂ − F| [N] during pushes, ≥ 50 ms in


def false_alarm_run(minutes: float, config: DetectionConfig, seed: int = 0) -> FalseAlarmRun:
    """No failure; pushes, the mismatch and sensor noise, mode switches every 20 s between
    ``osc`` and ``dynamics_qp``, the triangle every 8 s. A latch is counted and the detector
    reset (the core is not told)."""
    duration = 60.0 * minutes
    core = make_core('osc')
    q0 = np.array(NAMED_POSTURES['q0'])
    emu = ArmEmulator(EmulatorConfig(initial_q=tuple(q0), mismatch=replace(ROBUSTNESS, seed=seed)))
    emu.reset(q0)
    detector = FaultDetector(core.model.nv, core.model.limits, config)
    traj = RepeatingTriangle(core.model.ee_position(q0))
    pushes = random_pushes(duration, seed + 1)
    n = int(round(duration / DT))
    report = FalseAlarmRun(duration, seed, len(pushes), 0, [], {}, np.zeros(7), [])
    lower, upper = core.model.limits.lower + 0.05, core.model.limits.upper - 0.05
    k, since_push = 0, np.inf
    try:
        for i in tqdm(range(n), desc='false alarms', unit='tick', unit_scale=True, mininterval=5):
            t = i * DT
            core.set_mode(('osc', 'dynamics_qp')[int(t // 20.0) % 2])
            while k < len(pushes) and t >= pushes[k].t_off:
                k += 1
            active = k < len(pushes) and pushes[k].t_on <= t
            since_push = 0.0 if active else since_push + DT
            emu.set_external_force(pushes[k].force if active else np.zeros(3))
            m = emu.measure()
            out = core.step(m.q, m.v, traj.sample(t), stamp=t)
            result = detector.step(core.state, m.effort, t)  # the torque in force
            key = (result.pattern.value, active)
            report.counts[key] = report.counts.get(key, 0) + 1
            report.push_ticks += active
            free = (m.q > lower) & (m.q < upper)
            if since_push > 0.2:
                ratio = np.abs(detector.z) / detector.isolator.threshold
                np.maximum(report.peak_quiet, np.where(free, ratio, 0.0), out=report.peak_quiet)
            elif active and t - pushes[k].t_on > 0.05:
                if result.pattern is ResidualPattern.EXTERNAL_FORCE:
                    report.force_error.append(
                        float(np.linalg.norm(result.force - pushes[k].force))
                    )
            if result.new_failure is not None:
                report.alarms.append((t, result.new_failure.joint, result.pattern.value))
                detector.reset()
            emu.set_command(out.tau)
            emu.step()
    finally:
        emu.close()
    return report
