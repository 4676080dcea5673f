"""Tests of the steady hand-load estimate (uosc_ros.detection.hand_load) inside the detector.

Independent references: the load's own torque Jᵀ F (Pinocchio's hand Jacobian) on a static
arm fed to the detector as the drives would report it, and the real pybullet arm carrying
an unmodelled payload (``ArmEmulator.set_payload``) in closed loop.
"""

from __future__ import annotations

import numpy as np
import pytest
from detection_loop import Q0, YAWED, run_loop

from uosc_ros.config import COMAN_JOINTS
from uosc_ros.detection import DetectionConfig, FaultDetector, ResidualPattern
from uosc_ros.model import RobotModel
from uosc_ros.resources import urdf_path

DT = 1e-3
LOAD = np.array([0.0, 0.0, -9.81])  # [N] 1 kg at the hand
ELBOW = COMAN_JOINTS.index('RElbj')
SHOULDER = COMAN_JOINTS.index('RShSag')
ON_STOP = np.array([1.61, -2.97, -0.01, -1.97, -0.28, 0.06, -0.21])  # RShSag at its upper stop


@pytest.fixture(scope='module')
def model() -> RobotModel:
    return RobotModel(urdf_path(), 'RBall')


def _hold(
    model: RobotModel,
    detector: FaultDetector,
    q: np.ndarray,
    announced: list[int],
    start: float,
    seconds: float,
    noise: float = 0.0,
) -> list[ResidualPattern]:
    """The arm at rest at q carrying ``LOAD``, its drives holding it (τ = g(q) − Jᵀ F, 0 on
    the announced joints) and reporting it (± ``noise`` N·m, uniform, seeded): the residual
    is Jᵀ F exactly. The patterns of every tick."""
    state = model.new_state()
    model.update(state, q, np.zeros(model.nv))
    tau = model.gravity_torque(q) - state.J.T @ LOAD
    tau[announced] = 0.0
    mask = np.zeros(model.nv)
    mask[announced] = 1.0
    detector.set_announced(mask)
    rng = np.random.default_rng(3)
    patterns = []
    for i in range(int(round(seconds / DT))):
        model.update(state, q, np.zeros(model.nv))
        reported = tau + noise * rng.uniform(-1.0, 1.0, model.nv)
        patterns.append(detector.step(state, reported, start + i * DT).pattern)
    return patterns


def test_a_load_learnt_in_one_posture_is_taken_out_in_another(model: RobotModel) -> None:
    """1 kg at the hand of a static arm: at q0 the estimate reaches F = (0, 0, −9.81) N to
    1 % after 5 time constants (T = 1 s: 1 − e⁻⁵ of it, 99.3 %) and the decision signal is
    quiet; moved to a second posture with RElbj announced, every tick is QUIET and |z| ≤
    0.05 θ: the load is the same force in the world whatever the posture. Without the
    estimate (T = 0) the same ticks read the load as a push that never ends (EXTERNAL_FORCE,
    a row over 1.4 θ), against which every failure would be judged."""
    learning = FaultDetector(model.nv, model.limits, DetectionConfig(hand_load_time=1.0), DT)
    _hold(model, learning, np.array(Q0), [], 0.0, 5.0)
    np.testing.assert_allclose(learning.hand_load.force, LOAD, atol=0.01 * 9.81)
    moved = _hold(model, learning, np.array(YAWED), [ELBOW], 5.0, 1.0)
    assert all(p is ResidualPattern.QUIET for p in moved)
    evidence = learning.isolator.evidence
    assert np.all(np.abs(learning.z[evidence]) <= 0.05 * learning.isolator.threshold[evidence])
    np.testing.assert_allclose(learning.result.hand_load, learning.hand_load.force)

    blind = FaultDetector(model.nv, model.limits, DetectionConfig(hand_load_time=0.0), DT)
    _hold(model, blind, np.array(Q0), [], 0.0, 5.0)
    assert np.all(blind.hand_load.force == 0.0)
    moved = _hold(model, blind, np.array(YAWED), [ELBOW], 5.0, 1.0)
    assert all(p is ResidualPattern.EXTERNAL_FORCE for p in moved)
    zeta = np.abs(blind.z) / blind.isolator.threshold
    assert np.max(zeta[blind.isolator.evidence]) > 1.4


def test_no_load_is_learnt_from_rows_that_do_not_see_every_direction(model: RobotModel) -> None:
    """RShSag on its stop (not evidence) and RElbj announced: the five rows left (RShLat,
    RShYaw and the wrist's) hardly see one direction of a hand force (the normal matrix's
    smallest eigenvalue is ~0), so with a quiet residual of ±0.1 N·m noise the estimate
    does not move (< 0.05 N after 1 s at T = 0.1 s); a fit there would put the noise over
    √λ_min ≈ 0 into that direction (hundreds of newtons per tick, capped at
    ``max_hand_load``)."""
    config = DetectionConfig(hand_load_time=0.1)
    detector = FaultDetector(model.nv, model.limits, config, DT)
    # No load: the drives hold the arm's weight alone, the residual is the noise.
    state = model.new_state()
    model.update(state, ON_STOP, np.zeros(model.nv))
    assert ON_STOP[SHOULDER] >= model.limits.upper[SHOULDER] - config.limit_margin
    tau = model.gravity_torque(ON_STOP)
    tau[ELBOW] = 0.0
    mask = np.zeros(model.nv)
    mask[ELBOW] = 1.0
    detector.set_announced(mask)
    rng = np.random.default_rng(4)
    for i in range(1000):
        model.update(state, ON_STOP, np.zeros(model.nv))
        detector.step(state, tau + 0.1 * rng.uniform(-1.0, 1.0, model.nv), i * DT)
    assert np.count_nonzero(detector.isolator.evidence) == 5
    assert np.linalg.norm(detector.hand_load.force) < 0.05


def test_the_payload_of_the_real_arm_is_learnt_as_its_weight() -> None:
    """The pybullet arm carries an unmodelled 0.5 kg at its hand and holds q0 in closed loop
    (eq. 16): after 6 s at T = 1 s the estimate is vertical (horizontal < 0.2 N) and within
    15 % of the payload's weight (−4.9 N; the rest is the moment of the payload's offset from
    the hand's point, which a force at the point takes up only in part), and the decision
    signal with it taken out is under 0.1 θ on every row while the residual itself is over
    0.5 N·m on a row (0.71 on the elbow's): the payload is in the residual, and out of the
    decision signal."""
    log = run_loop(Q0, duration=6.0, payload=0.5, config=DetectionConfig(hand_load_time=1.0))
    assert not log.latches
    load = log.hand_loads[-1]
    assert np.linalg.norm(load[:2]) < 0.2
    assert load[2] == pytest.approx(-0.5 * 9.81, rel=0.15)
    detector = log.detector
    assert detector is not None
    assert np.all(np.abs(detector.z) <= 0.1 * detector.isolator.threshold)
    assert np.max(np.abs(detector.smoothed)) > 0.5


def test_the_diagnostics_report_the_learnt_load(model: RobotModel) -> None:
    """``/diagnostics`` carries the steady load the detector takes out
    (``detection.hand_load_n``, x y z in newtons): after 3 s of the 1 kg load at q0 with the
    node's detection settings (T = 5 s: 1 − e^(−3/5) = 45 % of it), the z component reads
    −4.4 ± 0.1 N."""
    from uosc_ros.config import load_controller_config
    from uosc_ros.supervision.faults import FaultSources

    sources = FaultSources(load_controller_config(), model.limits)
    assert sources.detector is not None
    _hold(model, sources.detector, np.array(Q0), [], 0.0, 3.0)
    diagnostics = sources.diagnostics(list(COMAN_JOINTS))
    assert diagnostics is not None
    x, y, z = (float(v) for v in diagnostics.key_values()['detection.hand_load_n'].split())
    expected = -9.81 * (1.0 - np.exp(-3.0 / 5.0))
    assert abs(x) < 0.05 and abs(y) < 0.05 and z == pytest.approx(expected, abs=0.1)
