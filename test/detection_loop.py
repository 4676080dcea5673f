"""Closed loop for the detection tests: ControllerCore + real pybullet ArmEmulator + detector.

A joint fails silently (the core is told only when the detector latches, from the next
tick), a push may act at the hand, and every tick's detector output is kept.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from uosc_ros.config import COMAN_JOINTS, load_controller_config
from uosc_ros.core.controller import ControllerCore
from uosc_ros.detection import (
    DetectedFailure,
    DetectionConfig,
    FaultDetector,
    ResidualPattern,
)
from uosc_ros.emulator.arm import ArmEmulator
from uosc_ros.emulator.config import EmulatorConfig, ModelMismatch
from uosc_ros.trajectory import HoldPosition, Trajectory, TriangleTrajectory

DT = 1e-3
Q0 = (0.56, -0.2, 0.0, -1.0, 0.0, 0.0, 0.0)  # the paper's start posture
YAWED = (0.25, -0.5, 0.6, -1.2, 0.6, -0.4, 0.5)  # config/scenarios/compare.yaml
ROBUSTNESS = ModelMismatch(  # the robustness experiment's mismatch and sensor noise
    mass_scale_spread=0.1,
    joint_friction=0.2,
    joint_damping=0.05,
    encoder_noise=1e-4,
    velocity_noise=0.01,
)


@dataclass
class LoopLog:
    """Per tick: pattern, force estimate [N], decision signal z [N·m], thresholds [N·m]."""

    patterns: list[ResidualPattern] = field(default_factory=list)
    forces: list[np.ndarray] = field(default_factory=list)
    z: list[np.ndarray] = field(default_factory=list)
    thresholds: list[np.ndarray] = field(default_factory=list)
    latches: list[DetectedFailure] = field(default_factory=list)
    hand_loads: list[np.ndarray] = field(default_factory=list)
    mask: np.ndarray = field(default_factory=lambda: np.zeros(7))
    detector: FaultDetector | None = None


def run_loop(
    q0: tuple[float, ...] = Q0,
    duration: float = 0.4,
    fail: tuple[str, float, float] | None = None,
    push: tuple[float, float, tuple[float, float, float]] | None = None,
    config: DetectionConfig | None = None,
    triangle: bool = False,
    tell: bool = True,
    announce: bool = False,
    inject: tuple[int, float, float] | None = None,
    mismatch: ModelMismatch | None = None,
    lost: tuple[float, float] | None = None,
    drop: float = 0.0,
    effort: bool = True,
    late: bool = False,
    payload: float = 0.0,
) -> LoopLog:
    """Run the loop; ``fail`` = (joint, time [s], torque fraction), ``push`` = (on, off [s],
    force [N]); ``tell``: the core gets the detected mask; ``announce``: the core and the
    detector are told of the failure when it happens; ``inject`` = (joint index, time [s],
    torque [N·m]): a torque added to what the emulator applies from then on, unknown to the
    controller and the detector; ``mismatch``: the emulator's (sensor noise included);
    ``lost`` = (from, to [s]): the commands sent then never reach the arm, which keeps
    applying the last one that did (a stalled link); ``drop``: the share of states that
    never reach the controller (seeded; no command answers them, so the arm keeps the last
    one); ``effort``: the detector is given the drives' reported effort of the step before
    each state (the node's ``use_reported_effort``), else the last command sent; ``late``:
    every command reaches the arm one tick late (the arm applies the one before it);
    ``payload``: an unmodelled mass [kg] at the hand (``ArmEmulator.set_payload``)."""
    core = ControllerCore(load_controller_config(mode='osc', fault_plan={'enabled': False}))
    emu = ArmEmulator(EmulatorConfig(initial_q=q0, mismatch=mismatch or ModelMismatch()))
    emu.reset(np.array(q0))
    if payload > 0.0:
        emu.set_payload(payload)
    emu.silent_drives = not announce  # a failure nobody announces: the drive reports its command
    detector = FaultDetector(core.model.nv, core.model.limits, config or DetectionConfig(), DT)
    x0 = core.model.ee_position(np.array(q0))
    traj: Trajectory = TriangleTrajectory(x0, t_start=0.05) if triangle else HoldPosition(x0)
    log = LoopLog()
    tau_prev = np.zeros(core.model.nv)
    rng = np.random.default_rng(5)
    pending = np.zeros(core.model.nv)  # the command a late link still holds
    try:
        for i in range(int(round(duration / DT))):
            t = i * DT
            if fail is not None and i == int(round(fail[1] / DT)):
                emu.fail_joint(fail[0], torque_fraction=fail[2])
                if announce:
                    mask = np.zeros(core.model.nv)
                    mask[COMAN_JOINTS.index(fail[0])] = 1.0
                    core.set_fault_mask(mask)
                    detector.set_announced(mask)
            on = push is not None and push[0] <= t < push[1]
            emu.set_external_force(push[2] if on and push is not None else (0.0, 0.0, 0.0))
            m = emu.measure() if emu.has_sensor_noise else None
            if drop > 0.0 and i > 0 and rng.random() < drop:
                emu.step() if m is not None else emu.advance()  # the last command again
                continue
            q, v = (m.q, m.v) if m is not None else emu.true_q_v()
            out = core.step(q, v, traj.sample(t), stamp=t)
            reported = emu.reported_effort
            if inject is not None and t - DT >= inject[1]:  # not the drive's: it is not told
                reported[inject[0]] -= inject[2]
            result = detector.step(core.state, reported if effort else tau_prev, t)
            log.patterns.append(result.pattern)
            log.forces.append(result.force.copy())
            log.hand_loads.append(result.hand_load.copy())
            log.z.append(detector.z.copy())
            log.thresholds.append(detector.isolator.threshold.copy())
            if result.new_failure is not None:
                log.latches.append(result.new_failure)
                if tell:
                    core.set_fault_mask(np.maximum(result.mask, core.actuation.as_mask()))
            applied = out.tau.copy()
            if inject is not None and t >= inject[1]:
                applied[inject[0]] += inject[2]
            if late:
                applied, pending = pending, applied
            if lost is None or not lost[0] <= t < lost[1]:
                emu.set_command(applied)
            emu.step() if m is not None else emu.advance()
            tau_prev = out.tau
        log.mask = detector.result.mask.copy()
        log.detector = detector
    finally:
        emu.close()
    return log
