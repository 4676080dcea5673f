"""Tests of the generalized-momentum residual (uosc_ros.detection.momentum_observer).

Independent references: the torque injected into the real pybullet emulator (and nothing
else: the observer is told only the controller's command), Jᵀ F from Pinocchio's Jacobian for
a force applied by pybullet, a semi-implicit Euler integration on Pinocchio's ABA, and a plain
NumPy first-order filter.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from detection_loop import Q0, run_loop

from uosc_ros.config import COMAN_JOINTS, load_controller_config
from uosc_ros.detection import (
    DetectionConfig,
    FaultDetector,
    MomentumObserver,
    ResidualPattern,
)
from uosc_ros.detection.isolation import noise_gain
from uosc_ros.emulator.arm import ArmEmulator
from uosc_ros.emulator.config import EmulatorConfig
from uosc_ros.errors import ConfigError, MalformedInputError
from uosc_ros.model import RobotModel
from uosc_ros.resources import urdf_path

DT = 1e-3


@pytest.fixture(scope='module')
def model() -> RobotModel:
    return RobotModel(urdf_path(), 'RBall', COMAN_JOINTS)


def _command(model: RobotModel, state, rng: np.random.Generator) -> np.ndarray:  # noqa: ANN001
    """Gravity compensation, joint damping and a random part: the arm moves, no stop is hit."""
    return state.g - 5.0 * np.diag(state.A) * state.v + rng.normal(0.0, 0.3, model.nv)


def test_residual_is_the_injected_joint_torque_in_lockstep(model: RobotModel) -> None:
    """An unknown torque added to one joint of the real emulator (the observer only knows the
    command): with K dt = 1 the residual is that torque one step late to 1e-9 N·m; with
    K dt = 0.1 it is the NumPy first-order filter of it to 1e-9 N·m."""
    rng = np.random.default_rng(3)
    state = model.new_state()
    for a in (1.0, 0.1):
        observer = MomentumObserver(model.nv, a / DT, DT)
        reference = np.zeros(model.nv)
        with ArmEmulator(EmulatorConfig(initial_q=Q0)) as emu:
            tau_prev, injected_prev = np.zeros(model.nv), np.zeros(model.nv)
            errors, peak = [], 0.0
            for k in range(400):
                q, v = emu.true_q_v()
                model.update(state, q, v)
                r = observer.update(state, tau_prev)
                if k > 0:
                    reference += a * (injected_prev - reference)
                    errors.append(np.abs(r - reference).max())
                    peak = max(peak, float(np.abs(reference).max()))
                tau = _command(model, state, rng)
                injected = np.zeros(model.nv)
                injected[2] = 3.0 * np.sin(2 * np.pi * 5.0 * k * DT)  # RShYaw, time-varying
                emu.set_command(tau + injected)
                emu.advance()
                assert not emu.joint_limit_contacts().any()
                tau_prev, injected_prev = tau, injected
        assert max(errors) < 1e-9, (a, max(errors))
        assert peak > 1.0  # the test saw a real disturbance


def test_dropped_measurements_are_integrated_and_long_gaps_restart(model: RobotModel) -> None:
    """Measurements 3 steps apart with the command held over them (what dropped joint
    states look like): an unknown constant 3 N·m on RShYaw comes back on the residual to
    0.05 N·m once the filter has settled (K dt = 0.1 per step), the other joints stay
    under 0.05 N·m; the detector restarts the residual after a gap of more than 20 steps
    (its next step only stores the state) and keeps its latches; the same stamp again (a
    re-published state) changes nothing."""
    state = model.new_state()
    observer = MomentumObserver(model.nv, 100.0, DT)
    injected = np.zeros(model.nv)
    injected[2] = 3.0
    with ArmEmulator(EmulatorConfig(initial_q=Q0)) as emu:
        tau_prev = np.zeros(model.nv)
        for _ in range(150):
            q, v = emu.true_q_v()
            model.update(state, q, v)
            r = observer.update(state, tau_prev, steps=3)
            tau_prev = state.g - 5.0 * np.diag(state.A) * state.v
            emu.set_command(tau_prev + injected)
            for _step in range(3):
                emu.advance()
    np.testing.assert_allclose(r, injected, atol=0.05)
    detector = FaultDetector(model.nv, model.limits, DetectionConfig(), DT)
    detector.step(state, np.zeros(model.nv), 0.0)
    detector.step(state, np.zeros(model.nv), DT)
    assert detector.observer.ticks == 1
    detector.step(state, np.ones(model.nv), DT)  # the same state re-published: ignored
    assert detector.observer.ticks == 1
    detector.result.mask[3] = 1.0  # a latch, as the isolation would set it
    detector.step(state, np.zeros(model.nv), DT + 25 * DT)
    assert detector.observer.ticks == 0 and detector.result.mask[3] == 1.0


def test_residual_is_jt_f_for_a_force_at_the_hand(model: RobotModel) -> None:
    """A force F applied by pybullet at the hand: with K dt = 1 the residual is J(q_k)ᵀ F of the
    previous step (Pinocchio's Jacobian), to 1e-6 relative (the emulator's own agreement
    with Pinocchio, test_emulator)."""
    rng = np.random.default_rng(4)
    state = model.new_state()
    observer = MomentumObserver(model.nv, 1.0 / DT, DT)
    force = np.array([6.0, -12.0, 9.0])
    with ArmEmulator(EmulatorConfig(initial_q=Q0)) as emu:
        emu.set_external_force(force)
        tau_prev, expected = np.zeros(model.nv), np.zeros(model.nv)
        worst = 0.0
        for k in range(300):
            q, v = emu.true_q_v()
            model.update(state, q, v)
            r = observer.update(state, tau_prev)
            if k > 0:
                worst = max(worst, float(np.abs(r - expected).max() / np.abs(expected).max()))
            expected = state.J.T @ force
            tau_prev = _command(model, state, rng)
            emu.set_command(tau_prev)
            emu.advance()
    assert worst < 1e-6, worst


def test_discretisation_is_exact_for_semi_implicit_euler(model: RobotModel) -> None:
    """On semi-implicit Euler integrated with Pinocchio's ABA (no pybullet), the residual
    (K dt = 1) equals the disturbance to 1e-9 N·m at speeds of 2 rad/s; the continuous
    form discretised naively, A_{k+1}v_{k+1} − A_k v_k − dt(τ + Cᵀq̇ − g), is off by more than
    1e-3 N·m: the exactness comes from the discretisation, not from a small dt."""
    rng = np.random.default_rng(5)
    state = model.new_state()
    observer = MomentumObserver(model.nv, 1.0 / DT, DT)
    data = model.model.createData()
    q = np.array(Q0)
    v = rng.uniform(-2.0, 2.0, model.nv)
    tau_prev, disturbance_prev = np.zeros(model.nv), np.zeros(model.nv)
    q_prev, v_prev, g_prev, p_prev = q.copy(), v.copy(), np.zeros(model.nv), np.zeros(model.nv)
    ours, naive = [], []
    for k in range(200):
        model.update(state, q, v)
        r = observer.update(state, tau_prev)
        p = state.A @ v
        if k > 0:
            ours.append(np.abs(r - disturbance_prev).max())
            coriolis = pin.computeCoriolisMatrix(model.model, data, q_prev, v_prev)
            rate = (p - p_prev) / DT - (tau_prev + coriolis.T @ v_prev - g_prev)
            naive.append(np.abs(rate - disturbance_prev).max())
        tau = state.g + rng.normal(0.0, 1.0, model.nv)
        disturbance = rng.normal(0.0, 2.0, model.nv)
        acceleration = pin.aba(model.model, data, q, v, tau + disturbance)
        q_prev, v_prev, g_prev, p_prev = q.copy(), v.copy(), state.g.copy(), p
        v = v + DT * acceleration
        q = q + DT * v
        tau_prev, disturbance_prev = tau, disturbance
    assert max(ours) < 1e-9, max(ours)
    assert np.median(naive) > 1e-3, np.median(naive)


def test_silent_on_a_fault_free_triangle_with_a_perfect_model() -> None:
    """The controller draws the triangle on the emulator (no failure, no push, no mismatch):
    the decision signal stays at round-off (< 1e-6 N·m), every tick is QUIET, nothing
    latches."""
    log = run_loop(duration=1.2, triangle=True)
    z = np.array(log.z)
    assert np.abs(z).max() < 1e-6, np.abs(z).max()
    assert all(p is ResidualPattern.QUIET for p in log.patterns)
    assert not log.latches and not log.mask.any()


def test_noise_gain_predicts_the_residual_noise(model: RobotModel) -> None:
    """White velocity noise σ_v on a resting arm: the standard deviation of the decision
    signal z (both filter stages) is σ_v G ‖A_i,:‖ within 5 % (the thresholds' noise model),
    measured over 60 000 ticks of a NumPy simulation of the measurement."""
    config = DetectionConfig()
    gain = noise_gain(config, DT)
    rng = np.random.default_rng(6)
    state = model.new_state()
    model.update(state, np.array(Q0), np.zeros(model.nv))
    observer = MomentumObserver(model.nv, config.observer_gain, DT)
    a = config.smoothing_gain * DT
    z, samples = np.zeros(model.nv), []
    sigma = 0.01
    for k in range(60000):
        state.v[:] = rng.normal(0.0, sigma, model.nv)  # the arm rests: v is only noise
        r = observer.update(state, state.h)  # the command holds it exactly
        z += a * (r - z)
        if k > 1000:
            samples.append(z.copy())
    measured = np.std(np.array(samples), axis=0)
    predicted = sigma * gain * np.linalg.norm(state.A, axis=1)
    np.testing.assert_allclose(measured, predicted, rtol=0.05)


def test_bad_input_raises_and_leaves_the_observer(model: RobotModel) -> None:
    """A command of the wrong length or with NaN is a MalformedInputError and the residual is
    unchanged; gains with K dt outside (0, 1] are rejected (by the detector at its period and by
    the controller's configuration at its tick period)."""
    state = model.new_state()
    model.update(state, np.array(Q0), np.zeros(model.nv))
    observer = MomentumObserver(model.nv, 100.0, DT)
    observer.update(state, np.zeros(model.nv))
    observer.update(state, np.ones(model.nv))
    before = observer.residual.copy()
    for bad in (np.zeros(3), np.full(model.nv, np.nan)):
        with pytest.raises(MalformedInputError):
            observer.update(state, bad)
        np.testing.assert_array_equal(observer.residual, before)
    with pytest.raises(MalformedInputError):
        MomentumObserver(model.nv, 2000.0, DT)
    with pytest.raises(ConfigError):
        DetectionConfig(observer_gain=0.0)
    for gains, dt in (({'smoothing_gain': 1500.0}, DT), ({}, -1e-3), ({}, 2e-2)):
        with pytest.raises(ConfigError):
            FaultDetector(model.nv, model.limits, DetectionConfig(**gains), dt)
    with pytest.raises(ConfigError):  # the controller's configuration checks it too
        load_controller_config(detection={'observer_gain': 1500.0})


def test_a_state_after_dropped_ones_gives_no_sample(model: RobotModel) -> None:
    """The detector takes a state 3 steps after the previous one (two dropped) as the base
    of the next increment without a sample: the residual, the decision signal and the
    sample count are unchanged by it, the skip is counted, and the next single step gives
    a sample again. (Sampled, the 3-step increment would put the torques of the missed
    steps, which no reported effort covers, into the residual.)"""
    state = model.new_state()
    detector = FaultDetector(model.nv, model.limits, DetectionConfig(), DT)
    rng = np.random.default_rng(3)
    q = np.array(Q0)
    for i in range(5):
        model.update(state, q + 1e-3 * i, rng.normal(0.0, 0.2, model.nv))
        detector.step(state, rng.normal(0.0, 2.0, model.nv), i * DT)
    r, z, ticks = detector.observer.residual.copy(), detector.z.copy(), detector.observer.ticks
    assert ticks == 4 and np.abs(r).max() > 0.0
    model.update(state, q + 0.01, rng.normal(0.0, 0.2, model.nv))
    detector.step(state, rng.normal(0.0, 2.0, model.nv), 7 * DT)  # steps 5 and 6 dropped
    np.testing.assert_array_equal(detector.observer.residual, r)
    np.testing.assert_array_equal(detector.z, z)
    assert detector.observer.ticks == ticks and detector.skipped == 1
    model.update(state, q + 0.011, rng.normal(0.0, 0.2, model.nv))
    detector.step(state, rng.normal(0.0, 2.0, model.nv), 8 * DT)
    assert detector.observer.ticks == ticks + 1
