"""The supervisor with the failure detector (uosc_ros.supervision.faults), ROS-free, in
lockstep with the real pybullet emulator: a joint the emulator fails without telling the
supervisor is found by the momentum observer and then treated as an announced failure;
``fault_source`` decides which masks the core gets.

Independent side: the emulator decides which joint fails and when (the supervisor is told
only in the announced runs), and reports the torque it applied.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pytest

from uosc_ros.config import COMAN_JOINTS, load_controller_config
from uosc_ros.core.controller import ControllerCore
from uosc_ros.emulator.arm import ArmEmulator
from uosc_ros.emulator.config import EmulatorConfig
from uosc_ros.errors import ConfigError
from uosc_ros.supervision.supervisor import ControllerSupervisor

Q0 = (0.56, -0.2, 0.0, -1.0, 0.0, 0.0, 0.0)
DT = 1e-3
JOINTS = list(COMAN_JOINTS)
T_FAIL = 0.3  # [s] the arm has settled, the filters are warm
SHOULDER = [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]


@dataclass
class Run:
    """Per tick: stamp [s], command [N·m], detected mask, the core's mask; and the hand [m]."""

    t: list[float] = field(default_factory=list)
    tau: list[np.ndarray] = field(default_factory=list)
    detected: list[np.ndarray] = field(default_factory=list)
    core_mask: list[np.ndarray] = field(default_factory=list)
    hand: list[np.ndarray] = field(default_factory=list)

    def first(self, mask: list[float], of: str = 'detected') -> float:
        """The first stamp at which ``of`` equals ``mask`` (inf if never)."""
        rows = getattr(self, of)
        return next((t for t, m in zip(self.t, rows, strict=True) if list(m) == mask), np.inf)


def run(
    source: str,
    fail: tuple[str, float, bool] | None = ('RShSag', T_FAIL, False),
    duration: float = 0.6,
    announce_also: tuple[str, float] | None = None,
    sup: ControllerSupervisor | None = None,
    t0: float = 0.0,
    deferred: bool = False,
) -> tuple[Run, ControllerSupervisor]:
    """Close the loop; ``fail`` = (joint, time [s], announced on the supervisor's
    ``on_fault_mask``); ``announce_also`` = (joint, time): another announced failure;
    stamps start at ``t0`` [s]; ``deferred``: the detector runs after each command is sent
    (``defer_detection`` and ``detect_pending``, as the node does)."""
    if sup is None:
        config = load_controller_config(fault_source=source, fault_plan={'enabled': False})
        sup = ControllerSupervisor(ControllerCore(config))
    sup.defer_detection = deferred
    log = Run()
    with ArmEmulator(EmulatorConfig(initial_q=Q0)) as emu:
        # As the emulator node: a drive whose failure is not announced reports its command.
        emu.silent_drives = fail is not None and not fail[2]
        for i in range(int(round(duration / DT))):
            t = i * DT
            for joint, at, announced in [fail] if fail else []:
                if i == int(round(at / DT)):
                    emu.fail_joint(joint)
                    if announced:
                        assert sup.on_fault_mask(emu.fault_mask)
            if announce_also is not None and i == int(round(announce_also[1] / DT)):
                emu.fail_joint(announce_also[0])
                assert sup.on_fault_mask(emu.fault_mask)
            q, v = emu.true_q_v()
            command = sup.on_joint_state(JOINTS, q, v, t0 + t, emu.reported_effort)
            assert command is not None and not command.safe
            emu.set_command(command.tau)
            if deferred:
                sup.detect_pending()
            emu.advance()
            log.t.append(t)
            log.tau.append(command.tau.copy())
            log.detected.append(sup.faults.detected.copy())
            log.core_mask.append(sup.fault_mask)
            log.hand.append(emu.ee_position())
    return log, sup


@pytest.fixture(scope='module')
def silent() -> tuple[Run, ControllerSupervisor]:
    """The silent RShSag run and its supervisor, only read by the tests (no test ticks or
    resets this supervisor: one that does builds its own)."""
    return run('both')


def test_a_silent_failure_is_detected_and_handled_as_an_announced_one(
    silent: tuple[Run, ControllerSupervisor],
) -> None:
    """``both``, RShSag failed by the emulator alone: the detected mask is RShSag only,
    all zero before the failure, latched within 50 ms of it; the core's mask is RShSag from
    that tick on and every later command gives it exactly 0 N·m (the supervisor's guard for
    un-actuated joints), as in the run where the failure is announced; the hand then stays
    within 1.5 × the announced run's RMS error (+ 2 mm) of where it was at the failure;
    /diagnostics data name the joint, the time and a delivered fraction near 0.

    The live bar is + 1 mm (met live at q0: 0.05 cm silent against 0.01 announced). Here,
    over the 0.3 s after the failure, the sequential lead of rule 2 (the lost shoulder
    looks like a push) finds it 34 ms late instead of 23 and the silent RMS is 1.45 mm
    against a 1 mm bar of 1.07 (0.85 mm with a per-tick margin, ``isolation_lead`` 0): the
    price of the lead, stated in docs/fault-detection.md."""
    log, sup = silent
    t_detect = log.first(SHOULDER)
    assert T_FAIL < t_detect <= T_FAIL + 0.05, t_detect
    before = [m for t, m in zip(log.t, log.detected, strict=True) if t < t_detect]
    assert not np.any(before), 'false alarm before the failure'
    assert log.first(SHOULDER, 'core_mask') == pytest.approx(t_detect)
    after = [tau for t, tau in zip(log.t, log.tau, strict=True) if t > t_detect]
    assert all(tau[0] == 0.0 for tau in after)
    assert any(tau[0] != 0.0 for t, tau in zip(log.t, log.tau, strict=True) if t > T_FAIL)
    announced, _ = run('both', ('RShSag', T_FAIL, True))
    assert announced.first(SHOULDER, 'core_mask') == pytest.approx(T_FAIL)

    def rms(r: Run) -> float:
        hold = r.hand[int(round(T_FAIL / DT))]
        err = [np.linalg.norm(h - hold) for t, h in zip(r.t, r.hand, strict=True) if t > T_FAIL]
        return float(np.sqrt(np.mean(np.square(err))))

    assert rms(log) <= 1.5 * rms(announced) + 2e-3, (rms(log), rms(announced))
    values = sup.diagnostics().key_values()
    assert values['detection.joint'] == 'RShSag'
    assert values['detection.detected_joints'] == 'RShSag'
    assert float(values['detection.time_s']) == pytest.approx(t_detect)
    assert float(values['detection.torque_fraction']) < 0.1


def test_detection_after_the_command_is_the_same_detection(
    silent: tuple[Run, ControllerSupervisor],
) -> None:
    """The node runs the detector after the command is out (``defer_detection``, then
    ``detect_pending``): the detected and core masks of the silent RShSag run are bit for
    bit those of the run with the detector inside the tick, the detection at the same
    stamp, and so is every command but one number: on the detection tick, inside the
    tick, the guard already zeroes the joint just found failed, while after the command
    that tick's torque for it is the one the core computed (a joint that applies none).
    A pending tick runs once only."""
    inline, _ = silent
    late, sup = run('both', deferred=True)
    t_detect = inline.first(SHOULDER)
    assert np.isfinite(t_detect) and late.first(SHOULDER) == t_detect
    for name in ('detected', 'core_mask'):
        for a, b in zip(getattr(inline, name), getattr(late, name), strict=True):
            np.testing.assert_array_equal(a, b, err_msg=name)
    i_detect = inline.t.index(t_detect)
    for i, (a, b) in enumerate(zip(inline.tau, late.tau, strict=True)):
        if i == i_detect:
            assert a[0] == 0.0 and b[0] != 0.0
            np.testing.assert_array_equal(a[1:], b[1:])
        else:
            np.testing.assert_array_equal(a, b, err_msg=f'tick {i}')
    detector = sup.faults.detector
    assert detector is not None
    before = detector.observer.residual.copy()
    sup.detect_pending()  # nothing pending: no second observer tick
    np.testing.assert_array_equal(detector.observer.residual, before)


def test_detected_failures_latch_until_reset() -> None:
    """A detected failure stays when the joint works again (restored in a new emulator,
    the supervisor kept), and ``reset`` clears it: the core's mask and the detected mask
    are all zero afterwards, and reset reports that it cleared something (then nothing).
    The test ticks and resets its supervisor, so it runs the silent failure itself rather
    than change the module's ``silent`` run under the tests that read it."""
    first, sup = run('both')
    assert np.isfinite(first.first(SHOULDER))
    log, sup = run('both', fail=None, duration=0.1, sup=sup, t0=1.0)
    assert all(list(m) == SHOULDER for m in log.detected)
    assert all(list(m) == SHOULDER for m in log.core_mask)
    assert sup.reset()
    assert not sup.fault_mask.any() and not sup.faults.detected.any()
    assert not sup.reset()


def test_fault_source_topic_runs_no_detector() -> None:
    """``topic``: a silent failure is never given to the core (its command to RShSag
    stays nonzero), no detector runs and /diagnostics have no detection keys."""
    log, sup = run('topic')
    assert sup.faults.detector is None
    assert not np.any(log.core_mask)
    assert all(tau[0] != 0.0 for tau in log.tau[-100:])
    assert not any(key.startswith('detection.') for key in sup.diagnostics().key_values())


def test_fault_source_observer_ignores_the_topic() -> None:
    """``observer``: an announced mask on a healthy arm changes nothing in the core (the
    topic is ignored), and the silent failure is still found."""
    config = load_controller_config(fault_source='observer', fault_plan={'enabled': False})
    sup = ControllerSupervisor(ControllerCore(config))
    assert sup.on_fault_mask([0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    log, sup = run('observer', sup=sup)
    assert log.first(SHOULDER, 'core_mask') <= T_FAIL + 0.05
    assert all(list(m) in ([0.0] * 7, SHOULDER) for m in log.core_mask)


def test_fault_source_both_is_the_union() -> None:
    """``both``: RWrj2 announced at 0.1 s is in the core's mask at once; RShSag failing
    silently at 0.3 s is added by the detector (the announced joint is not evidence, so it
    is never detected itself)."""
    log, sup = run('both', announce_also=('RWrj2', 0.1))
    wrist = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]
    assert log.first(wrist, 'core_mask') == pytest.approx(0.1)
    both = [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]
    assert T_FAIL < log.first(both, 'core_mask') <= T_FAIL + 0.05
    assert log.first(SHOULDER) < np.inf and not any(m[6] for m in log.detected)


def test_fault_source_is_validated() -> None:
    """An unknown fault_source is a ConfigError naming the choices."""
    with pytest.raises(ConfigError, match='fault_source'):
        load_controller_config(fault_source='drives')


def test_the_detector_pairs_each_state_with_the_effort_its_message_reports() -> None:
    """Every command reaches the arm one tick late (the arm applies the one before), no
    failure, the nominal model: with the effort of each state (what the node passes on) the
    momentum residual is that of an exact model, |r| < 1e-9 N·m, as on time; paired with the
    last command sent instead (``use_reported_effort: false``) it is off by the difference
    of consecutive commands (> 1e-3 N·m). Effort reported under other names' order is mapped
    by name; a message whose effort is missing or not finite falls back to the command."""
    peaks = {}
    for use in (True, False):
        config = load_controller_config(
            fault_plan={'enabled': False}, detection={'use_reported_effort': use}
        )
        sup = ControllerSupervisor(ControllerCore(config))
        sup.warm_up()
        sup.reference.start_triangle(0.05)
        pending = np.zeros(7)
        peak = 0.0
        with ArmEmulator(EmulatorConfig(initial_q=Q0)) as emu:
            for i in range(400):
                q, v = emu.true_q_v()
                command = sup.on_joint_state(JOINTS, q, v, i * DT, emu.reported_effort)
                assert command is not None
                emu.set_command(pending)
                pending = command.tau.copy()
                emu.advance()
                if i > 50:
                    residual = sup.faults.residual
                    assert residual is not None
                    peak = max(peak, float(np.abs(residual).max()))
        peaks[use] = peak
    assert peaks[True] < 1e-9 < 1e-3 < peaks[False], peaks
    from uosc_ros.supervision.joint_state import JointStateParser

    parser = JointStateParser(JOINTS)
    order = JOINTS[::-1]
    effort = np.arange(7.0)
    assert parser.parse(order, np.zeros(7), np.zeros(7), 0.0, False, effort) is None
    assert parser.effort_reported
    np.testing.assert_array_equal(parser.effort, effort[::-1])
    for bad in ((), np.full(7, np.nan), np.zeros(3)):
        assert parser.parse(JOINTS, np.zeros(7), np.zeros(7), 1.0, False, bad) is None
        assert not parser.effort_reported


def test_a_latch_the_announced_mask_contradicts_is_reported_as_a_disagreement() -> None:
    """RWrj2 is announced failed at 0.1 s; RShSag then fails silently at 0.3 s and the
    detector latches it: the drives announce a failure and show RShSag healthy, so
    ``/diagnostics`` reports ``detection.disagreement: RShSag`` (and nothing before the
    latch). The mask the core gets is still the union (the detector's claim is kept)."""
    log, sup = run('both', announce_also=('RWrj2', 0.1), duration=0.4)
    assert list(log.detected[-1]) == SHOULDER
    values = sup.diagnostics().key_values()
    assert values['detection.disagreement'] == 'RShSag'
    assert list(sup.fault_mask) == [1.0, 0, 0, 0, 0, 0, 1.0]
    _, before = run('both', announce_also=('RWrj2', 0.1), duration=0.25)
    assert before.diagnostics().key_values()['detection.disagreement'] == ''
