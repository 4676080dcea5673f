"""The TSID peer (issue 6) and the naive NumPy OSC (issue 8).

TSID runs in ``.venv-tsid`` (Pinocchio 3.4); the checks here use the package's own model
(Pinocchio 4) as the independent reference: Pinocchio's ABA for the arm's response to
TSID's torque, and the closed-form solution of the weighted least-squares problem TSID is
configured to solve.
"""

from __future__ import annotations

import subprocess
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from uosc_ros.config import COMAN_JOINTS, load_controller_config
from uosc_ros.core.controller import ControllerCore
from uosc_ros.model import RobotModel, RobotState
from uosc_ros.osc.spec import null_space_acceleration, task_reference
from uosc_ros.osc.terms import UnderactuatedOsc
from uosc_ros.peers.naive_osc import NaiveGains, NaiveOsc
from uosc_ros.peers.tsid_client import (
    SERVER,
    TsidPeer,
    TsidSettings,
    TsidUnavailableError,
    ensure_tsid_env,
)
from uosc_ros.resources import urdf_path
from uosc_ros.types import Actuation, TaskTarget

pytestmark = [pytest.mark.slow]

KP, KV, KVJ = 400.0, 40.0, 40.0  # the gains given to TSID (its defaults, ours too)
POSTURE_WEIGHT = 1e-5  # TSID posture-task weight against 1.0 for the end effector
HESSIAN_REG = 1e-8  # SolverHQuadProgFast adds this times I to the Hessian
MAX_ACCELERATION = 1e3  # [rad/s²] the server's default joint acceleration bound
Q_MID = np.array([0.56, -0.5, 0.0, -1.0, 0.0, 0.0, 0.0])  # [rad] well inside the limits
Q_RECOVERABLE = np.array([0.56, -0.2, 0.0, -1.0, 0.0, 0.0, 0.0])  # paper notes
K = len(COMAN_JOINTS)
FAIL_SHSAG = np.eye(K)[0]
HANG_TIMEOUT = 300.0  # [s] a server that has not answered by then hangs (not a speed claim)


@pytest.fixture(scope='module')
def tsid_python() -> str:
    """Build (or reuse) .venv-tsid; the suite must be able to do this itself."""
    return str(ensure_tsid_env())


@pytest.fixture(scope='module')
def peer(tsid_python: str) -> Iterator[TsidPeer]:
    settings = TsidSettings(
        posture=tuple(Q_MID), kp=KP, kv=KV, kvj=KVJ, posture_weight=POSTURE_WEIGHT
    )
    with TsidPeer(settings) as p:
        yield p


@pytest.fixture(scope='module')
def model() -> RobotModel:
    return RobotModel(urdf_path(), 'RBall', list(COMAN_JOINTS))


def random_case(
    model: RobotModel, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray, TaskTarget, RobotState]:
    """A state near Q_MID (±0.2 rad, |q̇| ≤ 0.5 rad/s) and a target within 2 cm of the hand."""
    q = Q_MID + rng.uniform(-0.2, 0.2, K)
    v = rng.uniform(-0.5, 0.5, K)
    state = model.new_state()
    model.update(state, q, v)
    target = TaskTarget(
        state.x + rng.uniform(-0.02, 0.02, 3),
        rng.uniform(-0.1, 0.1, 3),
        rng.uniform(-1.0, 1.0, 3),
    )
    return q, v, target, state


def x_dd_star(state: RobotState, target: TaskTarget) -> np.ndarray:
    """ẍ* of eq. 11 from the package's model."""
    return task_reference(KP, KV, state.x, state.xd, target)


def test_tsid_tracks_task_acceleration_without_failure(peer: TsidPeer, model: RobotModel) -> None:
    """All joints actuated: TSID's torque, applied through Pinocchio's ABA, gives q̈ equal to
    the closed-form minimiser of ‖J q̈ + J̇q̇ − ẍ*‖² + w‖q̈ + k_vj q̇‖² + ε‖q̈‖² (relative 1e-8),
    and an end-effector acceleration within 0.5 % of ẍ* (TSID solves the same task; the
    residual comes from the posture weight w = 1e-5, measured ≤ 0.08 %). The compute time
    the server reports is a positive finite figure; how large it is is
    benchmarks/bench_tick_vs_tsid.py's to print, not a pass/fail bound here."""
    rng = np.random.default_rng(11)
    for _ in range(6):
        q, v, target, state = random_case(model, rng)
        tau, compute_time = peer.solve(q, v, target, np.zeros(K))
        assert peer.status == 'ok'
        assert np.all(np.abs(tau) < model.limits.effort)
        assert np.isfinite(compute_time) and compute_time > 0.0
        q_dd = model.forward_dynamics(q, v, tau)
        x_dd = state.J @ q_dd + state.jdot_qdot
        ref = x_dd_star(state, target)
        J = state.J
        hessian = J.T @ J + (POSTURE_WEIGHT + HESSIAN_REG) * np.eye(K)
        q_dd_ls = np.linalg.solve(
            hessian, J.T @ (ref - state.jdot_qdot) + POSTURE_WEIGHT * (-KVJ * v)
        )
        assert np.max(np.abs(q_dd - q_dd_ls)) <= 1e-8 * np.max(np.abs(q_dd_ls))
        assert np.linalg.norm(x_dd - ref) <= 5e-3 * np.linalg.norm(ref)


def test_tsid_failed_joint_gets_zero_torque(peer: TsidPeer, model: RobotModel) -> None:
    """RShSag failed: TSID's torque on it is 0 within 1e-9 N·m (its [0, 0] actuation bounds,
    not overwritten by the server). Where the closed-form minimiser over τ_a of TSID's
    weighted cost with q̈ = A⁻¹(Sᵀτ_a − h) keeps the actuated joints' q̈ within TSID's
    acceleration bound (MAX_ACCELERATION) and τ_a within the effort limits, the other six
    torques are that minimiser (relative 1e-8); where it does not, the arm's q̈ under TSID's
    torque (Pinocchio's ABA) keeps the bound on every actuated joint and reaches it on one.
    At least four of the six cases are of the first kind (seeded; 2026-12-25: five)."""
    rng = np.random.default_rng(12)
    S = np.eye(K)[1:]
    closed_form_cases = 0
    for _ in range(6):
        q, v, target, state = random_case(model, rng)
        tau, _ = peer.solve(q, v, target, FAIL_SHSAG)
        assert peer.status == 'ok'
        assert abs(tau[0]) <= 1e-9
        a_inv_st = np.linalg.solve(state.A, S.T)
        a_inv_h = np.linalg.solve(state.A, state.h)
        ref = x_dd_star(state, target)
        w, e = np.sqrt(POSTURE_WEIGHT), np.sqrt(HESSIAN_REG)
        lhs = np.vstack([state.J @ a_inv_st, w * a_inv_st, e * a_inv_st])
        rhs = np.concatenate(
            [ref - state.jdot_qdot + state.J @ a_inv_h, w * (-KVJ * v + a_inv_h), e * a_inv_h]
        )
        tau_a = np.linalg.lstsq(lhs, rhs, rcond=None)[0]
        q_dd_a = (a_inv_st @ tau_a - a_inv_h)[1:]
        if np.all(np.abs(q_dd_a) <= MAX_ACCELERATION) and np.all(
            np.abs(tau_a) <= model.limits.effort[1:]
        ):
            closed_form_cases += 1
            assert np.max(np.abs(tau[1:] - tau_a)) <= 1e-8 * np.max(np.abs(tau_a))
        else:
            q_dd = model.forward_dynamics(q, v, tau)[1:]
            assert np.max(np.abs(q_dd)) <= MAX_ACCELERATION * (1.0 + 1e-9)
            assert np.max(np.abs(q_dd)) >= MAX_ACCELERATION * (1.0 - 1e-9)
    assert closed_form_cases >= 4


def test_tsid_survives_mask_changes(peer: TsidPeer, model: RobotModel) -> None:
    """Switching the mask back and forth reconfigures the bounds: each mask gives the same
    torque as the first time it was used (to 1e-12 N·m), zero on the failed joint, and the
    server keeps running."""
    q, v, target, _ = random_case(model, np.random.default_rng(13))
    masks = [np.zeros(K), FAIL_SHSAG, np.zeros(K), np.eye(K)[6], FAIL_SHSAG, np.zeros(K)]
    first: dict[bytes, np.ndarray] = {}
    for mask in masks:
        tau, _ = peer.solve(q, v, target, mask)
        assert peer.status == 'ok'
        assert np.all(np.abs(tau[mask == 1.0]) <= 1e-9)
        assert np.all(tau[mask == 0.0] != 0.0)
        key = mask.tobytes()
        if key in first:
            np.testing.assert_allclose(tau, first[key], rtol=0.0, atol=1e-12)
        first[key] = tau
    assert not np.allclose(first[masks[0].tobytes()], first[FAIL_SHSAG.tobytes()])
    assert peer._proc.poll() is None


def test_tsid_state_outside_limits_is_answered_finite(peer: TsidPeer, model: RobotModel) -> None:
    """A state past a joint limit makes the joint-bound QP infeasible: the server answers from
    its formulation without joint bounds (status 'relaxed'), finite, zero on the failed joint."""
    q = Q_MID.copy()
    q[1] = 0.2  # RShLat above its upper limit 0
    state = model.new_state()
    model.update(state, q, np.zeros(K))
    tau, _ = peer.solve(q, np.zeros(K), TaskTarget(state.x), FAIL_SHSAG)
    assert peer.status == 'relaxed'
    assert np.all(np.isfinite(tau)) and abs(tau[0]) <= 1e-9


def test_tsid_server_rejects_malformed_request(tsid_python: str) -> None:
    """A mask value other than 0/1 is answered with status 2 and finite gravity torques, and
    the server exits 0 on EOF."""
    proc = subprocess.Popen(
        [tsid_python, str(SERVER), f'--urdf={urdf_path()}', '--joints=' + ','.join(COMAN_JOINTS)],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
    )
    out, _ = proc.communicate(
        np.concatenate([Q_MID, np.zeros(K), np.zeros(9), np.full(K, 0.5), [0.0]])
        .astype('<f8')
        .tobytes(),
        timeout=HANG_TIMEOUT,
    )
    reply = np.frombuffer(out, dtype='<f8')
    assert reply[0] == K and reply.size == 1 + K + 2
    assert reply[-1] == 2.0 and np.all(np.isfinite(reply)) and np.any(reply[1 : K + 1] != 0.0)
    assert proc.returncode == 0


def test_the_tsid_environment_sets_up_or_says_why() -> None:
    """``ensure_tsid_env`` runs scripts/setup_tsid_env.sh (a no-op once .venv-tsid is
    complete) and returns the environment's python, which imports tsid; a script that fails
    raises TsidUnavailableError with the script's message, which fails this test (and every
    TSID fixture) instead of skipping the TSID rows."""
    python = ensure_tsid_env()
    assert python.exists()
    subprocess.run([str(python), '-c', 'import tsid'], check=True, timeout=HANG_TIMEOUT)


def test_tsid_missing_env_and_bad_joints(
    tsid_python: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Without .venv-tsid the error says to run scripts/setup_tsid_env.sh; joints that are not
    the URDF's are refused at start-up with the server's reason."""
    monkeypatch.setenv('UOSC_TSID_VENV', str(tmp_path))
    with pytest.raises(TsidUnavailableError, match='setup_tsid_env.sh'):
        TsidPeer()
    monkeypatch.undo()
    with pytest.raises(TsidUnavailableError, match='differ'):
        TsidPeer(TsidSettings(joints=tuple(reversed(COMAN_JOINTS))))


def test_tsid_closed_loop_with_emulator_and_failure(peer: TsidPeer) -> None:
    """Closed loop on the pybullet emulator for 3 s (3000 ticks of 1 ms), RShSag failed at
    0.3 s (recoverable posture): TSID answers every tick ('ok'), never commands the failed
    joint (≤ 1e-9 N·m), and holds the hand within 2 mm of the start over the whole 3 s
    (measured about 0.2 mm)."""
    from uosc_ros.emulator.arm import ArmEmulator
    from uosc_ros.emulator.config import EmulatorConfig

    with ArmEmulator(EmulatorConfig(initial_q=tuple(Q_RECOVERABLE))) as emu:
        meas = emu.reset(Q_RECOVERABLE)
        target = TaskTarget(emu.ee_position())
        errors = []
        for i in range(3000):
            if i == 300:
                emu.fail_joint('RShSag')
            tau, _ = peer.solve(meas.q, meas.v, target, emu.fault_mask, meas.time)
            assert peer.status == 'ok' and np.all(np.isfinite(tau))
            assert np.all(np.abs(tau[emu.fault_mask == 1.0]) <= 1e-9)
            emu.set_command(tau)
            meas = emu.step()
            errors.append(np.linalg.norm(emu.ee_position() - target.x))
    assert len(errors) == 3000 and max(errors) < 2e-3, max(errors)


def naive_cases() -> list[np.ndarray]:
    """No failure, each single-joint failure, and two failed joints."""
    return [np.zeros(K)] + [np.eye(K)[i] for i in range(K)] + [np.eye(K)[0] + np.eye(K)[3]]


def test_naive_osc_equals_underactuated_osc(model: RobotModel) -> None:
    """The naive NumPy eq. 16 (explicit inverses) gives UnderactuatedOsc's torque and ẍ_u2 to
    1e-8 relative to max(1, ‖τ‖∞), on 10 random states inside the limits per mask."""
    rng = np.random.default_rng(21)
    lim = model.limits
    osc = UnderactuatedOsc(rcond=1e-6)
    state = model.new_state()
    posture = Q_MID
    naive = NaiveOsc(gains=NaiveGains(KP, KV, KVJ, 5.0), posture=posture)
    for mask in naive_cases():
        actuation = Actuation.from_mask(mask, K)
        for _ in range(10):
            q = rng.uniform(lim.lower + 0.1, lim.upper - 0.1)
            v = rng.uniform(-1.0, 1.0, K)
            model.update(state, q, v)
            target = TaskTarget(state.x + rng.uniform(-0.05, 0.05, 3), rng.uniform(-0.1, 0.1, 3))
            terms = osc.terms(state, actuation)
            assert not terms.damped
            ref = task_reference(KP, KV, state.x, state.xd, target)
            q_dd_null = null_space_acceleration(5.0, KVJ, state.q, state.v, posture)
            tau = osc.torque(terms, ref, q_dd_null)
            out = naive.compute(q, v, target, mask)
            scale = max(1.0, float(np.max(np.abs(tau))))
            assert np.max(np.abs(out.tau_raw - tau)) <= 1e-8 * scale
            assert np.max(np.abs(out.decomposition.x_u2 - terms.x_u2)) <= 1e-8 * max(
                1.0, float(np.max(np.abs(terms.x_u2)))
            )
            assert np.all(out.tau_raw[mask == 1.0] == 0.0)


def test_naive_osc_equals_controller_core_step() -> None:
    """The naive controller's clipped torque equals ControllerCore.step in 'osc' mode (1e-8
    relative), with RShSag failed, on 20 states of a near-posture neighbourhood."""
    core = ControllerCore(load_controller_config(mode='osc', osc={'posture': tuple(Q_MID)}))
    core.set_fault_mask(FAIL_SHSAG)
    naive = NaiveOsc(posture=Q_MID)
    rng = np.random.default_rng(22)
    for _ in range(20):
        q = Q_MID + rng.uniform(-0.3, 0.3, K)
        v = rng.uniform(-1.0, 1.0, K)
        target = TaskTarget(core.model.ee_position(Q_MID))
        expected = core.step(q, v, target).tau
        got = naive.compute(q, v, target, FAIL_SHSAG).tau
        assert np.max(np.abs(got - expected)) <= 1e-8 * max(1.0, float(np.max(np.abs(expected))))
