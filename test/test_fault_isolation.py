"""Tests of the fault isolation (uosc_ros.detection.isolation, .fraction, .detector).

Closed loop on the real pybullet emulator (test/detection_loop.py): the emulator fails a
joint (free swing or a delivered fraction α), pushes the hand or adds an unknown torque, and
the detector only sees the controller's state and command. Each isolation rule has a test
whose docstring says what breaking the rule would look like. Unit tests use a real
``RobotState`` of the COMAN+ arm.
"""

from __future__ import annotations

import numpy as np
import pytest
from detection_loop import DT, Q0, ROBUSTNESS, YAWED, run_loop
from scipy.optimize import brentq

from uosc_ros.config import COMAN_JOINTS
from uosc_ros.detection import DetectionConfig, FaultDetector, ResidualPattern, kernels
from uosc_ros.detection.fraction import estimate_fraction
from uosc_ros.detection.isolation import FaultIsolator, TickDecision, kernel_margins, noise_gain
from uosc_ros.errors import ConfigError
from uosc_ros.model import RobotModel
from uosc_ros.resources import urdf_path

T_FAIL = 0.3
SHLAT = COMAN_JOINTS.index('RShLat')
SHSAG = COMAN_JOINTS.index('RShSag')
SHYAW = COMAN_JOINTS.index('RShYaw')
ELBOW = COMAN_JOINTS.index('RElbj')
PUSH = (6.0, -12.0, 9.0)  # [N], 16.2 N
MIMIC = (9.3, 1.06, -19.4)  # [N] at q0: the residual of a lost RShSag holding 4.7 N·m


@pytest.mark.parametrize('fraction', [0.0, 0.3])
def test_lost_actuator_latches_its_joint_with_its_fraction(fraction: float) -> None:
    """RShLat fails silently (free swing, or 30 % of its command delivered): exactly that joint
    latches, within 25 ms, as JOINT_FAILURE, with α̂ = α ± 0.01 and the onset at the failure
    ± 1 ms (the change-point fit). Breaking the single-joint rule: no latch, or another
    joint; breaking the fraction fit: α̂ off by the filters' lag (≈ 0.4 at latch)."""
    log = run_loop(YAWED, fail=('RShLat', T_FAIL, fraction))
    assert [f.joint for f in log.latches] == [SHLAT]
    failure = log.latches[0]
    assert 0.0 < failure.time - T_FAIL <= 0.025
    assert failure.fraction == pytest.approx(fraction, abs=0.01)
    assert failure.onset == pytest.approx(T_FAIL, abs=1.001e-3)
    assert log.patterns[int(round(failure.time / DT))] is ResidualPattern.JOINT_FAILURE
    np.testing.assert_array_equal(log.mask, np.eye(7)[SHLAT])


def test_push_at_the_hand_is_a_force_not_a_failure() -> None:
    """A 16 N push at the hand: EXTERNAL_FORCE from the first tick over threshold to the end
    of the push, F̂ = F to 0.1 N once settled, nothing latches. Breaking the force rule:
    the push is UNEXPLAINED, or the joint with the largest residual latches."""
    log = run_loop(Q0, push=(0.1, 0.4, PUSH), duration=0.45)
    assert not log.latches
    during = log.patterns[100:400]
    first = next(i for i, p in enumerate(during) if p is not ResidualPattern.QUIET)
    assert all(p is ResidualPattern.EXTERNAL_FORCE for p in during[first:])
    np.testing.assert_allclose(log.forces[399], PUSH, atol=0.1)


def test_a_push_that_looks_like_a_failure_stays_a_push() -> None:
    """At q0 a lost RShSag and a 21.6 N push along J⁺ᵀe₀ give the same residual pattern: the
    push makes RShSag alone cross its threshold, opposed to its command (so "joint fails"
    fits), yet it stays EXTERNAL_FORCE and nothing latches: the push is preferred when both
    explain z. Breaking the preference: RShSag latches — a false alarm on every such push."""
    log = run_loop(Q0, push=(0.1, 0.4, MIMIC), duration=0.45)
    assert not log.latches
    z, theta = np.array(log.z), np.array(log.thresholds)
    single = (np.abs(z[:, SHSAG]) > theta[:, SHSAG]) & (
        np.delete(np.abs(z) <= theta, SHSAG, axis=1).all(axis=1)
    )
    assert single.sum() > 100, 'the push must look like a RShSag failure'
    assert all(log.patterns[i] is ResidualPattern.EXTERNAL_FORCE for i in np.flatnonzero(single))


def test_a_failure_that_only_a_large_force_would_explain_latches() -> None:
    """With the push always preferred when it fits (both margins huge), the lost RShSag at q0
    first looks like a push (EXTERNAL_FORCE ticks) and latches once the push it would take
    exceeds max_hand_force (36 N). Breaking the bound (no limit on the force): it passes for
    an ever larger push until the arm has moved enough for the pattern to change, ≥ 30 ms
    later."""
    margins = {'isolation_margin': 100.0, 'combined_margin': 100.0}
    log = run_loop(Q0, fail=('RShSag', T_FAIL, 0.0), config=DetectionConfig(**margins))
    assert [f.joint for f in log.latches] == [SHSAG]
    before = log.patterns[int(T_FAIL / DT) : int(round(log.latches[0].time / DT))]
    assert ResidualPattern.EXTERNAL_FORCE in before
    config = DetectionConfig(max_hand_force=1e6, **margins)
    unbounded = run_loop(Q0, fail=('RShSag', T_FAIL, 0.0), config=config).latches
    assert not unbounded or unbounded[0].time > log.latches[0].time + 0.030


def test_a_failure_that_fits_better_than_a_force_wins() -> None:
    """Where the hand force also explains a RShLat failure within the thresholds, the failure
    is chosen when it fits better by isolation_margin: it latches within 30 ms (24 ms, 18
    ms without the confirmation excess). Breaking the comparison (a force always preferred,
    both margins huge): no latch within 40 ms."""
    fast = run_loop(YAWED, fail=('RShLat', T_FAIL, 0.3))
    assert fast.latches and fast.latches[0].time - T_FAIL <= 0.030
    config = DetectionConfig(isolation_margin=100.0, combined_margin=100.0)
    slow = run_loop(YAWED, fail=('RShLat', T_FAIL, 0.3), config=config)
    assert not slow.latches or slow.latches[0].time - T_FAIL > 0.040
    assert ResidualPattern.EXTERNAL_FORCE in slow.patterns


def test_push_and_failure_are_both_found() -> None:
    """A 16 N push acts, then RShLat fails: RShLat latches as FAILURE_AND_FORCE with α̂ = 0 ±
    0.02 and the force estimate at that tick within 1.5 N of the push. Breaking the combined
    rule: the push explains it (EXTERNAL_FORCE) and the failure never latches."""
    log = run_loop(Q0, fail=('RShLat', T_FAIL, 0.0), push=(0.05, 0.6, PUSH))
    assert [f.joint for f in log.latches] == [SHLAT]
    tick = int(round(log.latches[0].time / DT))
    assert log.patterns[tick] is ResidualPattern.FAILURE_AND_FORCE
    assert log.latches[0].fraction == pytest.approx(0.0, abs=0.02)
    assert np.linalg.norm(log.forces[tick] - PUSH) < 1.5


def test_a_torque_helping_the_command_is_not_a_lost_actuator() -> None:
    """An unknown −3 N·m on RShLat, in the direction of its command (−6 N·m): nothing latches
    (the delivered-fraction fit says α > 1). The opposite torque (+3 N·m) cannot be told from
    a drive delivering part of its command: +4 N·m (α ≈ 1/3) latches with α̂ in (0.2, 0.5);
    +2 N·m (α ≈ 2/3, more than ``max_fraction`` delivered) does not. Breaking the sign rule
    or the fit's confirmation: the helping torque latches a joint."""
    helping = run_loop(Q0, inject=(SHLAT, T_FAIL, -3.0))
    assert not helping.latches
    assert any(p is not ResidualPattern.QUIET for p in helping.patterns)
    opposing = run_loop(Q0, inject=(SHLAT, T_FAIL, 4.0))
    assert [f.joint for f in opposing.latches] == [SHLAT]
    assert 0.2 < opposing.latches[0].fraction < 0.5
    assert not run_loop(Q0, inject=(SHLAT, T_FAIL, 2.0)).latches


def test_mismatch_and_noise_stay_under_the_thresholds() -> None:
    """The robustness experiment's mismatch and sensor noise, the triangle, no failure: no
    latch with the default thresholds. Breaking the thresholds (κ = 1, floor 0.05 N·m) and
    the confirmation excess (0): latches (the test can fail). Either guard alone holds:
    the low thresholds with the default excess latch nothing either."""
    log = run_loop(Q0, duration=2.0, triangle=True, mismatch=ROBUSTNESS)
    assert not log.latches
    low = DetectionConfig(noise_sigmas=1.0, threshold_floor=(0.05,), confirmation_excess=0.0)
    assert run_loop(Q0, duration=2.0, triangle=True, mismatch=ROBUSTNESS, config=low).latches
    low = DetectionConfig(noise_sigmas=1.0, threshold_floor=(0.05,))
    assert not run_loop(Q0, duration=2.0, triangle=True, mismatch=ROBUSTNESS, config=low).latches


def test_latched_until_reset_and_announced_failures_are_not_latched() -> None:
    """A detected failure stays in the mask after the core reacts (the residual is then back
    under its threshold) until reset(); a failure the drives announce is never latched."""
    log = run_loop(YAWED, fail=('RShLat', T_FAIL, 0.0), duration=0.6)
    assert log.latches and log.patterns[-1] is ResidualPattern.QUIET
    assert log.mask[SHLAT] == 1.0 and log.detector is not None
    log.detector.reset()
    assert not log.detector.result.mask.any() and not log.detector.result.failures
    announced = run_loop(YAWED, fail=('RShLat', T_FAIL, 0.0), announce=True)
    assert not announced.latches


@pytest.fixture(scope='module')
def model() -> RobotModel:
    return RobotModel(urdf_path(), 'RBall', COMAN_JOINTS)


def test_stops_and_over_speed_block_evidence(model: RobotModel) -> None:
    """A lost-torque residual on RShLat is JOINT_FAILURE away from its stop, not evidence
    within limit_margin of it; after leaving the margin it stays blocked until its residual
    is back under the threshold; any joint faster than speed_limit_scale × its velocity limit
    blocks every joint; the same within the margin of the lower stop. Breaking either rule:
    a stop's or a speed clamp's torque latches."""
    config = DetectionConfig()
    isolator = FaultIsolator(model.nv, config, model.limits, noise_gain(config, DT))
    state = model.new_state()
    c = np.array([4.7, -6.0, -2.8, -4.7, 0.1, -1.3, 0.0])  # commands at q0
    z = np.zeros(model.nv)
    z[SHLAT] = 5.0  # opposed to the command, below it: a lost-torque signature

    def classify(q_shlat: float, zz: np.ndarray, v: np.ndarray | None = None) -> ResidualPattern:
        q = np.array(Q0)
        q[SHLAT] = q_shlat
        model.update(state, q, np.zeros(model.nv) if v is None else v)
        return isolator.classify(zz, c, state).pattern

    hold = int(round(config.impact_hold / DT))
    assert hold > 2
    assert classify(-0.2, z) is ResidualPattern.JOINT_FAILURE
    assert classify(-0.01, z) is ResidualPattern.QUIET  # on the stop (upper limit 0)
    for _ in range(hold):  # off it: the arrival's impact hold runs first
        assert classify(-0.2, z) is ResidualPattern.QUIET
    assert isolator.hold_left == 0
    assert classify(-0.2, z) is ResidualPattern.QUIET  # the residual still carries it: blocked
    assert classify(-0.2, np.zeros(model.nv)) is ResidualPattern.QUIET  # back under
    assert classify(-0.2, z) is ResidualPattern.JOINT_FAILURE  # released
    fast = np.zeros(model.nv)
    fast[6] = 2.5 * model.limits.velocity[6]
    isolator.reset()
    assert classify(-0.2, z, fast) is ResidualPattern.QUIET
    isolator.reset()
    near_lower = model.limits.lower[SHLAT] + 0.5 * config.limit_margin
    assert classify(near_lower, z) is ResidualPattern.QUIET  # the lower stop too


def _lost_shlat(model: RobotModel) -> tuple[FaultIsolator, np.ndarray, np.ndarray, object]:
    """An isolator and a tick at q0 (RShLat away from its stop) whose residual on RShLat
    has the lost-torque signature: a JOINT_FAILURE of RShLat when it is evidence."""
    config = DetectionConfig()
    isolator = FaultIsolator(model.nv, config, model.limits, noise_gain(config, DT))
    state = model.new_state()
    q = np.array(Q0)
    q[SHLAT] = -0.2
    model.update(state, q, np.zeros(model.nv))
    c = np.array([4.7, -6.0, -2.8, -4.7, 0.1, -1.3, 0.0])
    z = np.zeros(model.nv)
    z[SHLAT] = 5.0
    return isolator, z, c, state


def test_announced_and_latched_joints_are_not_evidence(model: RobotModel) -> None:
    """A joint the drives announce as failed, or one already latched, is left out of every
    test (its row is not evidence, so its own lost torque is QUIET, not a new failure) and
    never starts a persistence run. Breaking the exclusion: the announced joint's residual,
    which its failure explains, is classified again as a JOINT_FAILURE; breaking the run
    rule: the announced joint latches after ``persistence`` ticks."""
    isolator, z, c, state = _lost_shlat(model)
    assert isolator.classify(z, c, state).pattern is ResidualPattern.JOINT_FAILURE
    assert isolator.evidence[SHLAT]
    named = TickDecision(ResidualPattern.JOINT_FAILURE, SHLAT, 5.0, np.zeros(3))
    for flags in (isolator.announced, isolator.latched):
        flags[SHLAT] = True
        assert isolator.classify(z, c, state).pattern is ResidualPattern.QUIET
        assert not isolator.evidence[SHLAT] and isolator.evidence.sum() == model.nv - 1
        for _ in range(3 * isolator.config.persistence):
            assert isolator.persist(named) == -1
        flags[SHLAT] = False
    assert isolator.classify(z, c, state).pattern is ResidualPattern.JOINT_FAILURE


def test_a_residual_helping_the_command_is_no_lost_torque(model: RobotModel) -> None:
    """The same residual on RShLat with the sign of its command (the joint got more torque
    than asked, as from a push on that joint alone) is not the signature of lost torque:
    RShLat is not named (alone or with a force; a force and another joint may explain it),
    while the opposed residual is a JOINT_FAILURE of RShLat. Breaking the sign rule: any
    large residual on one joint is a failure."""
    isolator, z, c, state = _lost_shlat(model)
    assert z[SHLAT] * c[SHLAT] < 0.0
    assert isolator.classify(z, c, state).pattern is ResidualPattern.JOINT_FAILURE
    decision = isolator.classify(-z, c, state)
    assert decision.joint != SHLAT and decision.pattern is not ResidualPattern.JOINT_FAILURE, (
        decision
    )


def test_a_failure_latches_after_persistence_ticks_of_the_same_joint(model: RobotModel) -> None:
    """``persist`` names a joint on the ``persistence``-th consecutive tick naming it when its
    missing torque is well over its threshold (3 θ: the confirmation excess, 2 per tick, is
    gathered at once), not before; a tick naming another joint, or none, starts the run
    again. Breaking it: a one-tick blip latches, or ticks naming different joints add up
    to a latch."""
    isolator, *_ = _lost_shlat(model)
    isolator.threshold[:] = 1.0  # [N·m] θ of the ticks below
    p = isolator.config.persistence
    assert p >= 2

    def naming(joint: int) -> TickDecision:
        pattern = ResidualPattern.QUIET if joint < 0 else ResidualPattern.JOINT_FAILURE
        return TickDecision(pattern, joint, 3.0, np.zeros(3))

    for _ in range(p - 1):
        assert isolator.persist(naming(SHLAT)) == -1
    assert isolator.persist(naming(SHLAT)) == SHLAT
    for other in (SHSAG, -1):
        isolator.reset()
        for _ in range(p - 1):
            assert isolator.persist(naming(SHLAT)) == -1
        assert isolator.persist(naming(other)) == -1  # the run of RShLat is broken
        for _ in range(p - 1):
            assert isolator.persist(naming(SHLAT)) == -1
        assert isolator.persist(naming(SHLAT)) == SHLAT


def test_a_residual_barely_over_its_threshold_needs_the_confirmation_excess(
    model: RobotModel,
) -> None:
    """A run naming RShLat with its missing torque 1.05 θ gathers 0.05 of excess per tick:
    it becomes a candidate on the tick its sum reaches ``confirmation_excess`` (2.0: the
    40th), not at ``persistence`` ticks, and again every ``persistence`` ticks after; one
    at 1.5 θ on the 4th (ceil(2 / 0.5)). Breaking the excess: the marginal run — the model
    error of a fast reversal, which crosses its threshold for a few ticks — is a candidate
    at the 3rd tick."""
    isolator, *_ = _lost_shlat(model)
    isolator.threshold[:] = 1.0
    config = isolator.config
    p = config.persistence

    def run(ratio: float, ticks: int) -> list[int]:
        isolator.reset()
        decision = TickDecision(ResidualPattern.JOINT_FAILURE, SHLAT, ratio, np.zeros(3))
        return [i + 1 for i in range(ticks) if isolator.persist(decision) == SHLAT]

    first = int(np.ceil(config.confirmation_excess / 0.05 - 1e-9))
    assert first > p
    assert run(1.05, first + 2 * p) == [first, first + p, first + 2 * p]
    assert run(1.5, 10)[0] == max(p, int(np.ceil(config.confirmation_excess / 0.5 - 1e-9)))


def test_a_stop_arrival_of_any_joint_holds_every_row_for_impact_hold(model: RobotModel) -> None:
    """RShSag announced failed (not evidence) arrives at its stop: for ``impact_hold`` no
    joint is evidence, so a lost-torque residual on the healthy RShLat — what the impact's
    impulse leaks into its row through an inertia error — is QUIET for exactly that many
    ticks, and JOINT_FAILURE from the next tick on if it persists (the confirmation). The
    failed joint resting on its stop starts no new hold. Without the hold: the first tick
    names RShLat."""
    config = DetectionConfig()
    isolator = FaultIsolator(model.nv, config, model.limits, noise_gain(config, DT), DT)
    isolator.announced[0] = True
    state = model.new_state()
    c = np.array([4.7, -6.0, -2.8, -4.7, 0.1, -1.3, 0.0])
    z = np.zeros(model.nv)
    z[SHLAT] = 5.0

    def classify(q_shsag: float) -> ResidualPattern:
        q = np.array(Q0)
        q[0] = q_shsag
        model.update(state, q, np.zeros(model.nv))
        return isolator.classify(z, c, state).pattern

    assert classify(Q0[0]) is ResidualPattern.JOINT_FAILURE
    stop = float(model.limits.upper[0]) - 0.5 * config.limit_margin
    hold = int(round(config.impact_hold / DT))
    for _ in range(hold):
        assert classify(stop) is ResidualPattern.QUIET
    assert classify(stop) is ResidualPattern.JOINT_FAILURE  # resting there: no new hold


def test_change_point_fit_gives_fraction_and_onset() -> None:
    """Synthetic history (NumPy): a constant disturbance before the onset (a push), then
    d = (α − 1)τ + that constant: α and the onset are exact to 1e-9; a torque helping the
    command gives α > 1 unclipped; an onset before the window is found as such (the
    no-change fit) with the same α."""
    rng = np.random.default_rng(8)
    n, onset = 64, 40
    tau = -6.0 + np.cumsum(rng.normal(0.0, 0.2, n))
    for alpha in (0.0, 0.3, 0.8):
        d = 1.5 + np.where(np.arange(n) >= onset, (alpha - 1.0) * tau, 0.0)
        estimate = estimate_fraction(d, tau)
        assert estimate.onset_in_window and estimate.onset_ago == n - 1 - onset
        assert estimate.raw == pytest.approx(alpha, abs=1e-9)
    helping = estimate_fraction(np.where(np.arange(n) >= onset, 0.5 * tau, 0.0), tau)
    assert helping.raw == pytest.approx(1.5, abs=1e-9) and helping.fraction == 1.0
    settled = estimate_fraction(-0.7 * tau, tau)
    assert not settled.onset_in_window and settled.fraction == pytest.approx(0.3, abs=1e-9)


def test_invalid_settings_are_config_errors(model: RobotModel) -> None:
    """Every invalid setting is a ConfigError at construction; floors need 1 or k values."""
    bad = [
        {'threshold_floor': (-0.1,)},
        {'threshold_floor': ()},
        {'noise_sigmas': float('nan')},
        {'persistence': 0},
        {'fraction_window': 4},
        {'max_hand_force': 0.0},
        {'min_separation': 1.5},
        {'max_fraction': 0.0},
        {'speed_limit_scale': 0.0},
        {'noise_sigmas': 0.0, 'threshold_floor': (0.0,)},
    ]
    for kwargs in bad:
        with pytest.raises(ConfigError):
            DetectionConfig(**kwargs)  # type: ignore[arg-type]
    with pytest.raises(ConfigError):
        FaultDetector(model.nv, model.limits, DetectionConfig(threshold_floor=(0.4, 0.4)))


def _lost_torque_setup(model: RobotModel) -> tuple[np.ndarray, np.ndarray]:
    """Commands at q0 and a residual with a lost-torque signature on RShLat alone."""
    c = np.array([4.7, -6.0, -2.8, -4.7, 0.1, -1.3, 0.0])
    z = np.zeros(model.nv)
    z[SHLAT] = 5.0
    return c, z


def test_the_threshold_grows_with_the_rows_dynamics(model: RobotModel) -> None:
    """θ_i = κ σ_v G ‖A_i,:‖ + floor_i + ρ (|c_i| + D_i) + ν |q̇_i|, with D the row's
    dynamics the detector fills (smoothed |A q̈| + |b|), computed here from the config and
    Pinocchio's A at a moving state; D = 0 gives the old threshold. Breaking it: a fall the
    controller does not hold (large D, small c) meets the command-only threshold."""
    config = DetectionConfig()
    isolator = FaultIsolator(model.nv, config, model.limits, noise_gain(config, DT), DT)
    state = model.new_state()
    v = np.linspace(-1.0, 1.0, model.nv)
    model.update(state, np.array(Q0), v)
    c, z = _lost_torque_setup(model)
    dynamics = np.linspace(0.0, 12.0, model.nv)
    isolator.dynamics[:] = dynamics
    isolator.classify(z, c, state)
    noise = config.noise_sigmas * config.velocity_noise * noise_gain(config, DT)
    expected = (
        noise * np.linalg.norm(state.A, axis=1)
        + config.threshold_floor[0]
        + config.relative_threshold * (np.abs(c) + dynamics)
        + config.viscous_threshold * np.abs(v)
    )
    np.testing.assert_allclose(isolator.threshold, expected, rtol=1e-12)


def test_too_few_evidence_rows_declare_nothing(model: RobotModel) -> None:
    """The same lost-torque residual on RShLat: with three other joints announced (four
    evidence rows, where a 3-component hand force explains almost anything) the tick is
    UNEXPLAINED; with two announced (five rows, ``min_evidence_rows``) it is
    JOINT_FAILURE."""
    config = DetectionConfig()
    state = model.new_state()
    model.update(state, np.array(Q0), np.zeros(model.nv))
    c, z = _lost_torque_setup(model)
    patterns = []
    for announced in ((4, 5, 6), (5, 6)):
        isolator = FaultIsolator(model.nv, config, model.limits, noise_gain(config, DT), DT)
        isolator.announced[list(announced)] = True
        patterns.append(isolator.classify(z, c, state).pattern)
    assert patterns == [ResidualPattern.UNEXPLAINED, ResidualPattern.JOINT_FAILURE]


def test_a_restored_or_released_joint_waits_for_its_residual(model: RobotModel) -> None:
    """RShLat announced failed and then reported restored, or latched and then released by
    ``reset``: its residual still over the threshold (the transient of being held at
    0 N·m) is not evidence (QUIET); once it has been back under the threshold, the same
    residual names it (JOINT_FAILURE). Breaking it: the restore itself latches RShLat."""
    state = model.new_state()
    model.update(state, np.array(Q0), np.zeros(model.nv))
    c, z = _lost_torque_setup(model)
    mask = np.zeros(model.nv)
    mask[SHLAT] = 1.0
    for release in ('restore', 'reset'):
        detector = FaultDetector(model.nv, model.limits, DetectionConfig(), DT)
        if release == 'restore':
            detector.set_announced(mask)
            detector.set_announced(np.zeros(model.nv))
        else:
            detector.isolator.latch(SHLAT)
            detector.reset()
        isolator = detector.isolator
        assert isolator.classify(z, c, state).pattern is ResidualPattern.QUIET, release
        isolator.classify(np.zeros(model.nv), c, state)  # back under its threshold
        assert isolator.classify(z, c, state).pattern is ResidualPattern.JOINT_FAILURE


def test_a_push_the_rows_barely_see_is_fitted_within_the_force_bound(model: RobotModel) -> None:
    """A tick of the 10-minute false-alarm run (seed 0, 246.59 s: RElbj announced failed,
    RShSag resting on its stop, a 7.9 N push at the hand, the wrist spinning): the five
    evidence rows barely see one direction of a hand force, and the least-squares force of
    every row's residual (NumPy's, unconstrained) is 57 N, past ``max_hand_force``, while
    RShYaw alone is over its threshold, opposed to its command. Read as "no push fits", that
    tick was a RShYaw failure, and 26 such ticks latched the healthy joint. The fit within
    the bound explains the residual as a push (every misfit ≤ 1). Breaking the bound (the
    unconstrained fit, then its norm checked): JOINT_FAILURE of RShYaw."""
    config = DetectionConfig()
    isolator = FaultIsolator(model.nv, config, model.limits, noise_gain(config, DT), DT)
    state = model.new_state()
    q = np.array([1.606, -3.135, 0.009, -1.96, 0.26, -0.026, 0.054])
    v = np.array([0.007, 0.49, -0.794, 3.335, -0.175, -5.551, 0.02])
    model.update(state, q, v)
    c = np.array([140.0, 3.619, 3.467, 0.0, -0.208, -1.106, -0.049])
    z = np.array([-164.063, -1.158, -2.946, -0.147, -0.031, 0.785, -0.047])
    isolator.dynamics[:] = [8.5, 0.974, 2.837, 5.395, 0.331, 1.44, 0.098]
    isolator.announced[ELBOW] = True
    isolator.classify(z, c, state)  # RShSag arrives at its stop: the impact hold
    isolator.hold_left = 0  # long over in the run
    decision = isolator.classify(z, c, state)
    evidence, theta = isolator.evidence, isolator.threshold
    assert list(np.flatnonzero(evidence)) == [1, 2, 4, 5, 6]  # RShSag on its stop
    over = np.flatnonzero(evidence & (np.abs(z) > theta))
    assert list(over) == [SHYAW] and z[SHYAW] * c[SHYAW] < 0.0
    weighted = state.J[:, evidence].T / theta[evidence, None]
    free, *_ = np.linalg.lstsq(weighted, z[evidence] / theta[evidence], rcond=None)
    assert np.linalg.norm(free) > config.max_hand_force
    assert decision.pattern is ResidualPattern.EXTERNAL_FORCE
    assert np.linalg.norm(decision.force) <= config.max_hand_force * (1.0 + 1e-9)
    fitted = state.J[:, evidence].T @ decision.force
    assert np.max(np.abs(z[evidence] - fitted) / theta[evidence]) <= 1.0


@pytest.mark.parametrize('seed', range(6))
def test_the_bounded_force_is_the_least_squares_force_within_the_ball(seed: int) -> None:
    """``kernels.bounded_force`` against SciPy's SLSQP on min |W F − y|² subject to |F| ≤
    F_max, for rows that see one direction of a force 100 times less than the others: the
    same force to 1e-4 N, and the unconstrained solution where it lies inside."""
    from scipy.optimize import minimize

    from uosc_ros.detection.kernels import bounded_force

    rng = np.random.default_rng(seed)
    u, _ = np.linalg.qr(rng.normal(size=(5, 3)))
    basis, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    weighted = u @ np.diag([0.3, 0.1, 0.001]) @ basis.T  # W: 5 rows, 3 force components
    y = weighted @ rng.normal(0.0, 10.0, 3) + rng.normal(0.0, 0.3, 5)
    gram, rhs = weighted.T @ weighted, weighted.T @ y
    for max_force in (36.0, 1e6):
        out = np.zeros(3)
        bounded_force(gram, rhs, max_force, out)
        reference = minimize(
            lambda f: float(np.sum((weighted @ f - y) ** 2)),
            np.zeros(3),
            method='SLSQP',
            constraints=({'type': 'ineq', 'fun': lambda f, m=max_force: m * m - f @ f},),
            options={'ftol': 1e-14, 'maxiter': 500},
        ).x
        if max_force > 1e5:
            reference = np.linalg.lstsq(weighted, y, rcond=None)[0]
        assert np.linalg.norm(out) <= max_force * (1.0 + 1e-9)
        np.testing.assert_allclose(out, reference, atol=1e-4 * max(1.0, np.linalg.norm(reference)))


def test_the_end_of_an_over_speed_spell_holds_every_row_for_impact_hold(
    model: RobotModel,
) -> None:
    """While a joint is over ``speed_limit_scale`` × its velocity limit no row is evidence;
    once the last one has slowed down, none is for ``impact_hold`` more (the hard
    deceleration that ends the spell leaves the model's error in the filters, as an impact
    does: the forearm roll braking from 13.6 rad/s latched with α̂ 0.48 in the false-alarm
    run, seed 0, 24 ms after the spell), then a lost-torque residual on RShLat is a
    JOINT_FAILURE again. Breaking the hold: JOINT_FAILURE on the second slow tick."""
    config = DetectionConfig()
    isolator = FaultIsolator(model.nv, config, model.limits, noise_gain(config, DT))
    state = model.new_state()
    c = np.array([4.7, -6.0, -2.8, -4.7, 0.1, -1.3, 0.0])
    z = np.zeros(model.nv)
    z[SHLAT] = 5.0
    q = np.array(Q0)
    q[SHLAT] = -0.2
    fast = np.zeros(model.nv)
    fast[4] = 2.5 * model.limits.velocity[4]

    def classify(v: np.ndarray, zz: np.ndarray) -> ResidualPattern:
        model.update(state, q, v)
        return isolator.classify(zz, c, state).pattern

    assert classify(np.zeros(model.nv), z) is ResidualPattern.JOINT_FAILURE
    assert classify(fast, np.zeros(model.nv)) is ResidualPattern.QUIET  # over speed
    still = np.zeros(model.nv)
    assert classify(still, np.zeros(model.nv)) is ResidualPattern.QUIET  # slowed, residual low
    hold = int(round(config.impact_hold / DT))
    for _ in range(hold - 1):
        assert classify(still, z) is ResidualPattern.QUIET
        assert not isolator.evidence.any()
    assert classify(still, z) is ResidualPattern.JOINT_FAILURE


def _ambiguous_tick(advantage: float) -> tuple[np.ndarray, ...]:
    """A residual that a push (misfit ≤ 1) and a failure of joint 0 (the only row over its
    threshold, opposed to its command) both explain, the failure's misfit smaller than the
    push's by ``advantage``: z = Jᵀ F₀ (a pure push, rows 1–6 at most 0.6 thresholds) plus
    s on row 0, whose direction lies almost in the span of Jᵀ (distance 0.13 <
    ``min_separation``: no 'force and failure' either, as the elbow's in that run), s found
    by root search on the independently computed push misfit (NumPy's least squares; the
    force stays far inside the bound)."""
    jac = np.array(
        [
            [2.0, 0.1, 0.2, -0.1, 0.05, 0.1, 0.0],
            [0.0, 0.3, -0.2, 0.1, 0.2, -0.1, 0.1],
            [0.0, 0.1, 0.1, 0.3, -0.2, 0.05, 0.2],
        ]
    )
    base = jac.T @ np.array([1.2, 1.0, 0.5])
    misfit_i = np.max(np.abs(base[1:]))

    def push_misfit(s: float) -> float:
        z = base.copy()
        z[0] += s
        force, *_ = np.linalg.lstsq(jac.T, z, rcond=None)
        return float(np.max(np.abs(z - jac.T @ force)))

    s = brentq(lambda s: push_misfit(s) - misfit_i - advantage, 0.0, 10.0)
    z = base.copy()
    z[0] += s
    assert push_misfit(s) <= 1.0 and z[0] > 1.0 and misfit_i <= 1.0
    return z, np.full(7, -20.0), np.ones(7), jac, np.ones(7, dtype=bool)


def _isolate(config: DetectionConfig, lead: np.ndarray, advantage: float) -> int:
    z, c, theta, jac, evidence = _ambiguous_tick(advantage)
    margins = kernel_margins(config)
    code, _, _ = kernels.isolate(
        z, c, theta, jac, evidence, config.max_hand_force, margins, lead, np.zeros(3)
    )
    return int(code)


def test_a_failure_a_push_also_explains_must_lead_it_over_consecutive_ticks() -> None:
    """The false latch of the 10-minute false-alarm run, seed 2, 440.4 s: the elbow's
    residual was explained by a 16–17 N push and by the elbow's failure equally well, the
    difference of their misfits wandering between −0.26 and +0.17 tick to tick; four ticks
    in a row over ``isolation_margin`` (0.1) named the elbow and latched it. Here the same
    ambiguity: four ticks of 0.17, then noise around the margin for 200 ticks, name no
    failure (the lead, Σ (difference − margin), stays under ``isolation_lead``); a failure
    that fits better by 0.3 tick after tick is named from its third tick. Breaking the
    sequential test (a per-tick margin, ``isolation_lead`` 0): the first tick of 0.17 is a
    JOINT_FAILURE."""
    config = DetectionConfig()
    rng = np.random.default_rng(2)
    noise = [0.17] * 4 + list(rng.uniform(-0.26, 0.17, 200))
    lead = np.zeros(7)
    codes = [_isolate(config, lead, d) for d in noise]
    assert kernels.JOINT_FAILURE not in codes
    assert set(codes) == {kernels.EXTERNAL_FORCE}
    lead[:] = 0.0
    clear = [_isolate(config, lead, 0.3) for _ in range(5)]
    assert clear == [kernels.EXTERNAL_FORCE] * 2 + [kernels.JOINT_FAILURE] * 3
    per_tick = DetectionConfig(isolation_lead=0.0)
    assert _isolate(per_tick, np.zeros(7), 0.17) == kernels.JOINT_FAILURE


def test_force_and_failure_needs_a_force_fitted_on_min_evidence_rows(model: RobotModel) -> None:
    """A tick of the 10-minute false-alarm run (seed 5, 127.37 s: RElbj announced failed,
    RWrj2 on its stop, a push at the hand, the mismatched arm with its payload): five
    evidence rows, the forearm roll's residual 1.7 thresholds over. Leaving its row out, a
    hand force fits the other four (NumPy's least squares, misfit ≤ 1) far better than any
    force fits all five: "push and a lost forearm roll" — and ten such ticks latched the
    healthy joint. On four rows a 3-component force explains almost anything, so the
    combined rule needs a force fitted on ``min_evidence_rows`` rows, as every other rule:
    the tick is no failure. Breaking that (four rows enough): FAILURE_AND_FORCE of
    RForearmPlate."""
    config = DetectionConfig()
    isolator = FaultIsolator(model.nv, config, model.limits, noise_gain(config, DT), DT)
    state = model.new_state()
    q = np.array([0.6138, -0.078, -0.1819, -1.0704, -0.1059, 0.067, 2.5483])
    v = np.array([0.3385, -0.0084, 0.3881, 3.6508, -0.0686, -9.6976, -0.0122])
    model.update(state, q, v)
    c = np.array([11.0389, 7.8561, 5.5344, 0.0, -0.8784, -1.6419, -0.0108])
    z = np.array([6.3427, -8.7493, -7.409, 0.3918, 0.8327, 0.8564, 0.0287])
    isolator.dynamics[:] = [14.5633, 4.8834, 2.1927, 6.5013, 0.3562, 0.467, 0.0205]
    isolator.announced[ELBOW] = True
    isolator.classify(z, c, state)  # RWrj2 arrives at its stop: the impact hold
    isolator.hold_left = 0  # long over in the run
    decision = isolator.classify(z, c, state)
    evidence, theta = isolator.evidence, isolator.threshold
    rows = np.flatnonzero(evidence)
    assert len(rows) == config.min_evidence_rows
    forearm = COMAN_JOINTS.index('RForearmPlate')
    weighted = state.J[:, rows].T / theta[rows, None]
    zeta = z[rows] / theta[rows]
    others = rows != forearm
    force, *_ = np.linalg.lstsq(weighted[others], zeta[others], rcond=None)
    assert np.max(np.abs(zeta[others] - weighted[others] @ force)) <= 1.0
    assert np.linalg.norm(force) <= config.max_hand_force
    missing = z[forearm] - state.J[:, forearm] @ force
    assert abs(missing) > theta[forearm] and missing * c[forearm] < 0.0
    assert decision.pattern is not ResidualPattern.FAILURE_AND_FORCE
    assert decision.joint < 0
