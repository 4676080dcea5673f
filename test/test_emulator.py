"""Tests of the ROS-free pybullet emulator backend (uosc_ros.emulator).

Independent references: Pinocchio's ABA and Jacobians (uosc_ros.model) for the dynamics,
the URDF's limits for saturation and stops. Every run is a few thousand steps at most.
"""

from __future__ import annotations

import subprocess
import sys
from collections.abc import Iterator
from dataclasses import replace

import numpy as np
import pytest
import yaml

from uosc_ros.config import COMAN_JOINTS
from uosc_ros.emulator.arm import ArmEmulator, UnknownJointError
from uosc_ros.emulator.config import (
    EmulatorConfig,
    ModelMismatch,
    emulator_config_from_mapping,
    load_emulator_config,
)
from uosc_ros.errors import ConfigError, MalformedInputError
from uosc_ros.model import RobotModel
from uosc_ros.resources import config_path, urdf_path

DT = 1e-3
Q_START = np.array([0.56, -0.2, 0.0, -1.0, 0.0, 0.0, 0.0])  # paper-notes posture
REL_TOL = 1e-6  # one-step q̈ against ABA


@pytest.fixture(scope='module')
def model() -> RobotModel:
    return RobotModel(urdf_path(), 'RBall', COMAN_JOINTS)


@pytest.fixture
def emu() -> Iterator[ArmEmulator]:
    with ArmEmulator(EmulatorConfig(initial_q=tuple(Q_START))) as emulator:
        yield emulator


def _interior_state(emulator: ArmEmulator, rng: np.random.Generator) -> tuple:
    """A random q well inside the limits and a moderate v (no stop can act in one step)."""
    margin = 0.25
    q = rng.uniform(emulator.lower + margin, emulator.upper - margin)
    v = rng.uniform(-1.0, 1.0, emulator.nv)
    return q, v


def _qdd(before: np.ndarray, after: np.ndarray) -> np.ndarray:
    return (after - before) / DT


def test_free_step_matches_aba(emu: ArmEmulator, model: RobotModel) -> None:
    """With no limit active, one step is semi-implicit Euler on ABA: (v⁺−v)/dt = q̈ (1e-6 rel.),
    q⁺ = q + dt·v⁺, including a failed joint (its torque is 0 in the reference)."""
    rng = np.random.default_rng(7)
    for trial in range(6):
        q, v = _interior_state(emu, rng)
        emu.reset(q, v)
        emu.restore_all()
        failed = trial % 3 == 2
        if failed:
            emu.fail_joint('RShSag')
        tau = rng.uniform(-0.5, 0.5, emu.nv) * emu.effort_limits
        emu.set_command(tau)
        meas = emu.step()
        assert not emu.joint_limit_contacts().any()
        tau_ref = tau.copy()
        if failed:
            tau_ref[0] = 0.0
        reference = model.forward_dynamics(q, v, tau_ref)
        error = np.linalg.norm(_qdd(v, meas.v) - reference) / np.linalg.norm(reference)
        assert error < REL_TOL, (trial, error)
        np.testing.assert_allclose(meas.q, q + DT * meas.v, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(meas.effort, tau_ref)


def test_zero_torque_never_passes_limits() -> None:
    """Zero torque, one joint failed, others unpowered: over 1.5 s the free-falling arm hits
    stops yet no joint passes a limit by more than one step's travel (pybullet's stops)."""
    with ArmEmulator() as emulator:  # q = 0: RShLat starts on its upper stop
        emulator.fail_joint('RShSag')
        lower, upper = emulator.lower, emulator.upper
        worst, v_max, contacts = np.zeros(emulator.nv), 0.0, np.zeros(emulator.nv, bool)
        for _ in range(1500):
            emulator.set_command(np.zeros(emulator.nv))
            meas = emulator.step()
            worst = np.maximum(worst, np.maximum(lower - meas.q, meas.q - upper))
            v_max = max(v_max, float(np.abs(meas.v).max()))
            contacts |= emulator.joint_limit_contacts()
    assert contacts.sum() >= 2, 'the test must drive joints into their stops'
    # A stop may be overshot within a step (constraint solved at the velocity level).
    assert worst.max() <= v_max * DT + 1e-3, (worst, v_max)
    print(f'max overshoot {worst.max():.4f} rad at |v|max {v_max:.1f} rad/s')


def test_torque_saturated_and_reported(emu: ArmEmulator, model: RobotModel) -> None:
    """A command beyond the effort limits is applied clipped to ±limit, reported as effort
    and flagged saturated; the motion matches ABA with the clipped torque."""
    q, v = emu.true_q_v()
    command = np.array([300.0, -300.0, 50.0, 200.0, -100.0, 1.0, 25.0])
    emu.set_command(command)
    meas = emu.step()
    expected = np.clip(command, -emu.effort_limits, emu.effort_limits)
    np.testing.assert_array_equal(meas.effort, expected)
    np.testing.assert_array_equal(emu.applied_torque, expected)
    np.testing.assert_array_equal(meas.saturated, np.abs(command) > emu.effort_limits)
    assert meas.saturated.sum() == 5
    reference = model.forward_dynamics(q, v, expected)
    error = np.linalg.norm(_qdd(v, meas.v) - reference) / np.linalg.norm(reference)
    assert error < REL_TOL


def test_failed_joint_gets_exactly_zero(emu: ArmEmulator) -> None:
    """A failed joint applies exactly 0 N·m whatever is commanded; fail/restore are
    idempotent and report changes; unknown names raise; the mask uses 1.0 = un-actuated."""
    command = np.full(emu.nv, 5.0)
    assert emu.fail_joint('RElbj') is True
    assert emu.fail_joint('RElbj') is False
    np.testing.assert_array_equal(emu.fault_mask, [0, 0, 0, 1, 0, 0, 0])
    for _ in range(3):
        emu.set_command(command)
        meas = emu.step()
        assert meas.effort[3] == 0.0
        assert np.all(np.delete(meas.effort, 3) == 5.0)
    with pytest.raises(UnknownJointError):
        emu.fail_joint('LShSag')
    with pytest.raises(KeyError):
        emu.fail_joint('nope')
    assert emu.restore_all() == ['RElbj']
    assert emu.restore_all() == []
    emu.set_command(command)
    assert emu.step().effort[3] == 5.0


def test_a_silent_drive_reports_its_command_and_an_announced_one_what_acted(
    emu: ArmEmulator, model: RobotModel
) -> None:
    """With ``silent_drives`` a failed joint's effort is its command saturated at the
    effort limit (what a drive that does not know it failed reports), while the arm moves
    as with 0 N·m on it (the acceleration is ABA's with that joint's torque 0); without, it
    reports the 0 N·m that acted. Healthy joints report their applied torque either way."""
    command = np.full(emu.nv, 5.0)
    command[3] = 2.0 * emu.effort_limits[3]
    emu.fail_joint('RElbj')
    for silent in (False, True):
        emu.silent_drives = silent
        q, v = emu.true_q_v()
        emu.set_command(command)
        meas = emu.step()
        expected = 0.0 if not silent else emu.effort_limits[3]
        assert meas.effort[3] == expected
        np.testing.assert_array_equal(emu.reported_effort, meas.effort)
        assert np.all(np.delete(meas.effort, 3) == 5.0)
        acted = command.copy()
        acted[3] = 0.0
        reference = model.forward_dynamics(q, v, acted)
        error = np.linalg.norm(_qdd(v, meas.v) - reference) / np.linalg.norm(reference)
        assert error < REL_TOL, (silent, error)


def test_partial_failure_applies_the_fraction(model: RobotModel) -> None:
    """A failed joint with torque fraction α applies α × its saturated command (reported as
    effort, +0.0 for α = 0 and a negative command) and the motion matches ABA with that
    torque; the config's fraction is the default, a per-failure one overrides it, restoring
    gives the full command back, and a fraction outside [0, 1] is a ConfigError."""
    config = EmulatorConfig(initial_q=tuple(Q_START), failed_torque_fraction=0.3)
    with ArmEmulator(config) as emulator:
        command = np.array([-20.0, 10.0, 5.0, -200.0, 1.0, 0.5, 0.2])  # RElbj saturates
        assert emulator.fail_joint('RElbj')  # the config's fraction, 0.3
        assert emulator.fail_joint('RShSag', torque_fraction=0.0)
        q, v = emulator.true_q_v()
        emulator.set_command(command)
        meas = emulator.step()
        expected = command.copy()
        expected[3] = 0.3 * -emulator.effort_limits[3]
        expected[0] = 0.0
        np.testing.assert_array_equal(meas.effort, expected)
        assert not np.signbit(meas.effort[0]), 'free swing reports +0.0'
        assert not meas.saturated[3]
        reference = model.forward_dynamics(q, v, expected)
        error = np.linalg.norm(_qdd(v, meas.v) - reference) / np.linalg.norm(reference)
        assert error < REL_TOL
        emulator.restore_all()
        emulator.set_command(command)
        assert emulator.step().effort[3] == -emulator.effort_limits[3]
        for bad in (-0.1, 1.5, float('nan')):
            with pytest.raises(ConfigError):
                emulator.fail_joint('RElbj', torque_fraction=bad)
        assert not emulator.failed_joints, 'a rejected fraction fails nothing'
    with pytest.raises(ConfigError):
        EmulatorConfig(failed_torque_fraction=2.0).validate()
    loaded = emulator_config_from_mapping({'failed_torque_fraction': 0.25})
    assert loaded.failed_torque_fraction == 0.25


def test_watchdog_brakes_after_stale_steps_and_release(emu: ArmEmulator) -> None:
    """After watchdog_steps (20 by default) consecutive steps without a fresh command the
    brakes engage and hold the arm; the next fresh command releases them and is applied at
    once."""
    command = np.array([2.0, -1.0, 0.5, 1.0, 0.2, -0.1, 0.05])
    stale_limit = emu.config.watchdog_steps
    assert stale_limit == EmulatorConfig().watchdog_steps > 1
    emu.set_command(command)
    assert emu.step().fresh
    for i in range(stale_limit - 1):
        meas = emu.step()
        assert not meas.fresh and not emu.brakes_engaged, i
        np.testing.assert_array_equal(meas.effort, command)  # stale command reused
    emu.step()  # the watchdog_steps-th stale step
    assert emu.brakes_engaged
    held = []
    for _ in range(200):
        meas = emu.step()
        assert meas.brakes
        held.append(np.abs(meas.v).max())
    assert max(held[50:]) < 1e-2, max(held[50:])  # held still against gravity
    assert emu.fresh_share == 0.0
    emu.set_command(command)
    meas = emu.step()
    assert meas.fresh and not meas.brakes and not emu.brakes_engaged
    np.testing.assert_array_equal(meas.effort, command)
    assert emu.fresh_share == pytest.approx(0.01)


def test_watchdog_off_reuses_the_last_command_forever() -> None:
    """watchdog_steps = 0 disables the watchdog: 500 steps after the last fresh command the
    brakes have never engaged, the stale command is applied on every step, and the arm moves
    exactly (bit for bit) as one fed that command fresh every step. (A watchdog left on
    would brake after watchdog_steps.)"""
    command = np.array([2.0, -1.0, 0.5, 1.0, 0.2, -0.1, 0.05])
    config = EmulatorConfig(initial_q=tuple(Q_START), watchdog_steps=0)
    with ArmEmulator(config) as stale, ArmEmulator(config) as fed:
        stale.set_command(command)
        for _ in range(500):
            fed.set_command(command)
            a, b = stale.step(), fed.step()
            assert not a.brakes and not stale.brakes_engaged
            np.testing.assert_array_equal(a.effort, command)
            np.testing.assert_array_equal(a.q, b.q)
        assert stale.stale_steps == 499
        assert np.linalg.norm(a.q - Q_START) > 1e-2  # it moved: nothing held it


def test_failed_joint_swings_free_under_the_brakes(model: RobotModel) -> None:
    """With the brakes engaged a failed joint is not braked: it reports 0 N·m and
    accelerates as the arm with every other joint locked predicts, q̈_f = −h_f/A_ff (A and
    h = b + g from Pinocchio at the measured state, 1e-5 relative), while the braked joints
    stay still (|q̈| < 1e-3 rad/s²) and report their brake torque. (Braking the failed joint
    too would hold it still.)"""
    failed = 2  # RShYaw
    with ArmEmulator(EmulatorConfig(initial_q=tuple(Q_START))) as emu:
        emu.fail_joint(COMAN_JOINTS[failed])
        emu.set_command(model.gravity_torque(Q_START))
        emu.step()
        for _ in range(emu.config.watchdog_steps + 5):
            emu.step()
        assert emu.brakes_engaged
        q0, v0 = emu.true_q_v()
        meas = emu.step()
        assert meas.brakes
    state = model.new_state()
    model.update(state, q0, v0)
    qdd = _qdd(v0, meas.v)
    expected = -state.h[failed] / state.A[failed, failed]
    assert abs(expected) > 1.0  # gravity does pull the yaw
    assert qdd[failed] == pytest.approx(expected, rel=1e-5)
    held = np.arange(emu.nv) != failed
    assert np.max(np.abs(qdd[held])) < 1e-3
    assert meas.effort[failed] == 0.0 and np.any(meas.effort[held] != 0.0)


def test_invalid_command_rejected_and_previous_kept(emu: ArmEmulator) -> None:
    """A wrong-length or NaN command raises MalformedInputError, keeps the previous command
    and is not counted as fresh."""
    emu.set_command(np.ones(emu.nv))
    emu.step()
    for bad in (np.ones(emu.nv - 1), np.array([np.nan] + [0.0] * (emu.nv - 1))):
        with pytest.raises(MalformedInputError):
            emu.set_command(bad)
    meas = emu.step()
    assert not meas.fresh
    np.testing.assert_array_equal(meas.effort, np.ones(emu.nv))


def test_external_force_moves_the_arm(model: RobotModel) -> None:
    """A world-frame force F at the end-effector origin adds Δq̈ = A⁻¹JᵀF (1e-6 rel.) and
    stops acting once set to zero."""
    force = np.array([15.0, -5.0, 10.0])
    with ArmEmulator() as free, ArmEmulator() as pushed:
        for emulator in (free, pushed):
            emulator.reset(Q_START)
        pushed.set_external_force(force)
        state = model.new_state()
        model.update(state, Q_START, np.zeros(7))
        expected = np.linalg.solve(state.A, state.J.T @ force)
        v_free, v_pushed = free.step().v, pushed.step().v
        delta = _qdd(v_free, v_pushed)
        assert np.linalg.norm(delta - expected) / np.linalg.norm(expected) < REL_TOL
        pushed.set_external_force(np.zeros(3))
        pushed.reset(Q_START)
        free.reset(Q_START)
        np.testing.assert_array_equal(free.step().v, pushed.step().v)


def test_ee_kinematics_match_pinocchio(emu: ArmEmulator, model: RobotModel) -> None:
    """ee_position and ee_velocity (from pybullet link state) equal Pinocchio's frame
    position and J q̇ at random states (1e-6 m, 1e-6 m/s; pybullet stores floats)."""
    rng = np.random.default_rng(3)
    state = model.new_state()
    for _ in range(4):
        q, v = _interior_state(emu, rng)
        emu.reset(q, v)
        model.update(state, q, v)
        np.testing.assert_allclose(emu.ee_position(), state.x, atol=1e-6)
        np.testing.assert_allclose(emu.ee_velocity(), state.xd, atol=1e-6)


def test_mass_mismatch_reproducible(model: RobotModel) -> None:
    """Mass scaling draws the same factors for the same seed, other factors for another seed,
    all within 1 ± spread, and changes the dynamics away from the nominal ABA."""
    spread = 0.2

    def masses(seed: int) -> np.ndarray:
        mm = ModelMismatch(mass_scale_spread=spread, seed=seed)
        with ArmEmulator(EmulatorConfig(mismatch=mm)) as emulator:
            return emulator.link_masses()

    with ArmEmulator() as nominal:
        nominal_masses = nominal.link_masses()
    first, again, other = masses(4), masses(4), masses(5)
    np.testing.assert_array_equal(first, again)
    assert not np.allclose(first, other)
    ratio = first / nominal_masses
    assert np.all(ratio >= 1 - spread) and np.all(ratio <= 1 + spread)
    assert np.std(ratio) > 0.01
    mm = ModelMismatch(mass_scale_spread=spread, seed=4)
    with ArmEmulator(EmulatorConfig(initial_q=tuple(Q_START), mismatch=mm)) as emulator:
        meas = emulator.step()
    reference = model.forward_dynamics(Q_START, np.zeros(7), np.zeros(7))
    assert np.linalg.norm(_qdd(np.zeros(7), meas.v) - reference) > 1e-3 * np.linalg.norm(reference)


def test_joint_damping_and_friction(model: RobotModel) -> None:
    """Viscous damping d gives q̈ = ABA(τ − d q̇) (1e-5 rel., pybullet applies it in single
    precision); Coulomb friction above the gravity torque keeps the unpowered arm still."""
    rng = np.random.default_rng(11)
    damping = 0.8
    with ArmEmulator(EmulatorConfig(mismatch=ModelMismatch(joint_damping=damping))) as emu:
        q, v = _interior_state(emu, rng)
        emu.reset(q, v)
        emu.set_command(np.zeros(7))
        meas = emu.step()
    reference = model.forward_dynamics(q, v, -damping * v)
    assert np.linalg.norm(_qdd(v, meas.v) - reference) / np.linalg.norm(reference) < 1e-5
    state = model.new_state()
    model.update(state, Q_START, np.zeros(7))
    friction = tuple(1.5 * np.abs(state.g) + 0.5)  # [N·m] above the gravity torque
    config = EmulatorConfig(
        initial_q=tuple(Q_START), mismatch=ModelMismatch(joint_friction=friction)
    )
    with ArmEmulator(config) as emu:
        for _ in range(200):
            emu.set_command(np.zeros(7))
            meas = emu.step()
    np.testing.assert_allclose(meas.q, Q_START, atol=1e-3)


def noise_samples(mismatch: ModelMismatch, n: int = 400) -> tuple[np.ndarray, np.ndarray]:
    """n measurements at rest: (position noise, velocity noise), (n, 7) each."""
    with ArmEmulator(EmulatorConfig(initial_q=tuple(Q_START), mismatch=mismatch)) as emu:
        true_q, true_v = emu.true_q_v()
        np.testing.assert_array_equal(true_q, Q_START)  # noise never touches the true state
        readings = [emu.measure() for _ in range(n)]
        np.testing.assert_array_equal(emu.true_q_v()[0], true_q)
    q = np.array([m.q for m in readings]) - true_q
    v = np.array([m.v for m in readings]) - true_v
    return q, v


def test_encoder_noise_seeded() -> None:
    """Encoder noise has the configured std (within 20 % over 7×400 samples), does not touch
    the true state, and is the same for the same seed."""
    sigma = 1e-3

    def samples(seed: int) -> np.ndarray:
        return noise_samples(ModelMismatch(encoder_noise=sigma, velocity_noise=0.01, seed=seed))[0]

    noise = samples(1)
    assert 0.8 * sigma < noise.std() < 1.2 * sigma
    np.testing.assert_array_equal(noise, samples(1))
    assert not np.array_equal(noise, samples(2))


@pytest.mark.parametrize(
    ('encoder', 'velocity', 'expected'),
    [
        (1e-3, 0.01, 0.01),  # its own std [rad/s]
        (1e-4, -1.0, np.sqrt(2.0) * 1e-4 / DT),  # negative: a finite difference of encoders
        (1e-3, 0.0, 0.0),  # off, whatever the encoders do
    ],
)
def test_velocity_noise_has_its_std(encoder: float, velocity: float, expected: float) -> None:
    """The measured velocity's noise has the configured std (within 20 % over 7×400
    samples): the given one, √2·encoder_noise/dt when negative (the std of a finite
    difference of two independent encoder readings), none when 0; it is independent of
    the position noise (|correlation| < 0.1). (Velocity noise left out, or derived with
    another factor, misses the std.)"""
    q_noise, v_noise = noise_samples(ModelMismatch(encoder_noise=encoder, velocity_noise=velocity))
    if expected == 0.0:
        np.testing.assert_array_equal(v_noise, 0.0)
        assert q_noise.std() > 0.5 * encoder
        return
    assert 0.8 * expected < v_noise.std() < 1.2 * expected
    assert abs(np.corrcoef(q_noise.ravel(), v_noise.ravel())[0, 1]) < 0.1


def test_deterministic_runs_are_identical() -> None:
    """Two emulators fed the same commands produce bit-identical trajectories."""

    def run() -> np.ndarray:
        rng = np.random.default_rng(0)
        with ArmEmulator(EmulatorConfig(initial_q=tuple(Q_START))) as emu:
            emu.fail_joint('RShSag')
            out = []
            for _ in range(300):
                emu.set_command(rng.uniform(-3, 3, 7))
                out.append(emu.step().q)
        return np.array(out)

    np.testing.assert_array_equal(run(), run())


def test_render_snapshot(emu: ArmEmulator) -> None:
    """render() returns an RGB uint8 image of the requested size with the arm in view."""
    image = emu.render(width=96, height=64)
    assert image.shape == (64, 96, 3) and image.dtype == np.uint8
    background = image[0, 0]
    assert np.any(np.abs(image.astype(int) - background).sum(axis=2) > 60)


def test_config_loading() -> None:
    """config/emulator.yaml loads into EmulatorConfig with the file's values (read here with
    PyYAML), which are also the dataclass defaults; unknown keys raise."""
    cfg = load_emulator_config()
    text = yaml.safe_load(config_path('emulator.yaml').read_text())
    params = text['arm_emulator']['ros__parameters']
    assert cfg.joints == tuple(params['joints']) == COMAN_JOINTS
    assert cfg.dt == params['dt'] and cfg.watchdog_steps == params['watchdog_steps']
    assert cfg.initial_q == tuple(params['initial_q'])
    assert replace(cfg, initial_q=()) == EmulatorConfig()
    assert cfg.mismatch == ModelMismatch()
    with pytest.raises(ConfigError, match='unknown emulator parameters'):
        emulator_config_from_mapping({'nope': 1})


@pytest.mark.parametrize(
    ('params', 'message'),
    [
        ({'dt': 0.0}, 'dt must be positive'),
        ({'dt': 'fast'}, 'invalid emulator parameter'),
        ({'watchdog_steps': -1}, 'watchdog_steps'),
        ({'initial_q': [0.0, 0.0]}, 'initial_q'),
        ({'mass_scale_spread': 1.5}, 'mass_scale_spread'),
        ({'mass_scale_spread': -0.1}, 'mass_scale_spread'),
        ({'encoder_noise': -1e-3}, 'encoder_noise'),
        ({'joint_damping': -0.5}, 'joint_damping'),
        ({'joint_friction': [1.0, 2.0]}, 'joint_friction'),
        ({'joint_damping': [0.1] * 6 + [-0.1]}, 'joint_damping'),
        ({'joints': ['RShSag', 'nope']}, 'not in'),
        ({'ee_link': 'nowhere'}, 'not in'),
        ({'urdf': '/nonexistent/arm.urdf'}, 'does not exist'),
    ],
)
def test_bad_emulator_settings_are_config_errors(params: dict, message: str) -> None:
    """Each invalid emulator setting is refused with a ConfigError naming it: by the
    parameter mapping and validation, or when the arm is built (URDF, joints, end-effector
    link)."""
    with pytest.raises(ConfigError, match=message):
        ArmEmulator(emulator_config_from_mapping(params))


def test_backend_does_not_import_rclpy() -> None:
    """The backend is ROS-free: importing it does not import rclpy."""
    code = 'import sys, uosc_ros.emulator; assert "rclpy" not in sys.modules'
    subprocess.run([sys.executable, '-c', code], check=True, capture_output=True)
