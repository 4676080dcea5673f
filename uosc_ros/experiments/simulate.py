"""The one experiment loop: a controller closing the loop on the pybullet arm at 1 kHz.

Used by the runner (:mod:`uosc_ros.experiments.runner`) and the comparison
(:mod:`uosc_ros.experiments.compare`); what each logs is its :class:`TickRecorder`'s
business. One tick k (t = k·dt)::

    at t ≥ t_f (once): emu.fail_joint(j) for each failed j
    at t ≥ t_f + announce_delay (once): mask = m                 (m: 1.0 on them)
    the push acting at t, if any: emu.set_external_force(F)
    (q, q̇) = emu.measure()  (with sensor noise), else the true state
    step = controller.step(q, q̇, trajectory.sample(t), mask, t, effort of the last step)
    emu.set_command(step.tau); emu.step()
    recorder.record(k, Tick(t, true state before and after, target, force, step))

Every random number is seeded (mismatch, encoder noise, pushes), so the same scenario gives
the same numbers, bit for bit.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from tqdm import tqdm

from uosc_ros.emulator.arm import ArmEmulator
from uosc_ros.emulator.config import EmulatorConfig, ModelMismatch
from uosc_ros.experiments.pushes import Push, active_push
from uosc_ros.experiments.robots import robot_description
from uosc_ros.experiments.scenarios import Scenario
from uosc_ros.model import RobotModel
from uosc_ros.trajectory import Trajectory
from uosc_ros.types import Controller, ControllerStep, TaskTarget

SNAPSHOT_SIZE = (240, 240)  # [px] width, height of the arm pictures
# Side view of the arm (x across the picture: the ShP swing is mostly along x), aimed at
# the middle of shoulder and hand at the start (see ``snapshot_view``).
SNAPSHOT_VIEW: dict[str, Any] = {
    'distance': 1.3,  # [m]
    'yaw': 270.0,  # [deg]
    'pitch': -10.0,  # [deg]
}


@dataclass
class Tick:
    """One step of the loop: the true state before and after it, and what was applied."""

    t: float  # [s]
    q: np.ndarray  # [rad] true joint positions before the step
    v: np.ndarray  # [rad/s]
    q_next: np.ndarray  # [rad] after the step
    v_next: np.ndarray  # [rad/s]
    target: TaskTarget
    force: np.ndarray  # [N] external force at the hand during the step
    mask: np.ndarray  # the fault mask the controller was given (1.0 = un-actuated)
    step: ControllerStep


class TickRecorder(Protocol):
    """What a caller of :func:`simulate` keeps of a run."""

    def begin(self, emulator: ArmEmulator) -> None:
        """Before the first tick (the emulator as set up)."""

    def record(self, i: int, tick: Tick) -> None:
        """After tick i."""

    def snapshot(self, t: float, image: np.ndarray) -> None:
        """An RGB picture of the arm at time t (``scenario.snapshots``)."""

    def end(self, emulator: ArmEmulator) -> None:
        """After the last tick (the emulator in its final state)."""


def make_emulator(scenario: Scenario, mismatch: bool) -> ArmEmulator:
    """The scenario's arm (``scenario.robot``) in pybullet at the start posture, with the
    scenario's mismatch when on."""
    robot = robot_description(scenario.robot)
    cfg = EmulatorConfig(
        urdf=str(robot.urdf()),
        joints=robot.joints,
        ee_link=robot.hand_frame,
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


@dataclass(frozen=True)
class Setup:
    """What a run of :func:`simulate` is made of besides its controller."""

    scenario: Scenario
    trajectory: Trajectory
    mismatch: bool = False  # the scenario's model mismatch in the emulated arm
    pushes: tuple[Push, ...] = ()
    snapshot_view: dict[str, Any] | None = None  # None: no pictures
    # The drives fail silently: a failed joint reports its command as its effort, as the
    # emulator node does with ``announce_faults:=false`` (the mask is the caller's business).
    silent_drives: bool = False
    # [s] from the failure to the tick whose mask first shows it: the announcement's trip
    # through the emulator's fault_mask topic to the controller, as the live nodes measure it
    announce_delay: float = 0.0


def simulate(
    setup: Setup,
    controller: Controller,
    recorder: TickRecorder,
    progress: tqdm | None = None,
) -> float:
    """Run ``controller`` on the emulated arm through ``setup.scenario``; return the wall
    time [s]. ``progress`` is advanced by one per tick."""
    sc = setup.scenario
    n = int(round(sc.duration / sc.dt))
    dt = sc.dt
    emu = make_emulator(sc, setup.mismatch)
    emu.silent_drives = setup.silent_drives
    k = emu.nv
    mask = np.zeros(k)
    fail = np.zeros(k)
    failed = False
    for joint in sc.fail_joints:
        fail[emu.joint_names.index(joint)] = 1.0
    shots = _snapshot_ticks(sc, n) if setup.snapshot_view is not None else {}
    pushes = list(setup.pushes)
    no_force = np.zeros(3)
    force, push = no_force, -1  # what the emulator applies (set again only on a change)
    noisy = emu.has_sensor_noise
    t0 = time.perf_counter()
    try:
        recorder.begin(emu)
        emu.set_external_force(force)
        q_true, v_true = emu.true_q_v()  # copies
        for i in range(n):
            t = i * dt
            if sc.fail_joints and not failed and t >= sc.fail_time - 0.5 * dt:
                for joint in sc.fail_joints:
                    emu.fail_joint(joint)
                failed = True
            if failed and not mask.any() and t >= sc.fail_time + setup.announce_delay - 0.5 * dt:
                mask = fail
            j = active_push(pushes, t)
            if j != push:
                push, force = j, pushes[j].force if j >= 0 else no_force
                emu.set_external_force(force)
            if i in shots and setup.snapshot_view is not None:
                recorder.snapshot(t, np.asarray(emu.render(*SNAPSHOT_SIZE, **setup.snapshot_view)))
            if noisy:
                m = emu.measure()
                q_meas, v_meas = m.q, m.v
            else:  # the measurement is the true state, already read
                q_meas, v_meas = q_true, v_true
            target = setup.trajectory.sample(t)
            step = controller.step(q_meas, v_meas, target, mask, t, emu.reported_effort)
            emu.set_command(step.tau)
            if noisy:
                emu.step()  # its measurement draws noise: keep the random stream as it was
            else:
                emu.advance()  # the state is read below; no measurement to build
            q_next, v_next = emu.true_q_v()
            recorder.record(i, Tick(t, q_true, v_true, q_next, v_next, target, force, mask, step))
            q_true, v_true = q_next, v_next
            if progress is not None:
                progress.update(1)
        recorder.end(emu)
    finally:
        emu.close()
    return time.perf_counter() - t0


def _snapshot_ticks(scenario: Scenario, n: int) -> dict[int, float]:
    ticks = {}
    for ts in scenario.snapshots:
        k = min(n - 1, max(0, int(round(ts / scenario.dt))))
        ticks[k] = ts
    return ticks
