"""Under-actuated OSC (eq. 4–16, 25) on the COMAN+ right arm and the Franka Panda.

Every check compares the code with an independent computation from explicit matrices
(``uosc_ros.osc.spec``: ``np.linalg.inv`` of A, W, Λ⁻¹ and Ĵ W⁻¹ Ĵᵀ, the paper's
formulas read literally), never with the code's own Cholesky / Schur-complement path.
Random states cover the joint ranges, |q̇| ≤ 2 rad/s and random fault masks: 0 … k−3
failed joints (where Ĵ W⁻¹ Ĵᵀ is invertible and the paper's properties hold) and
separately k−2 … k failed joints.

Tolerances are relative to the size of the quantities compared (Frobenius norms): 1e-9 for
matrix identities and predictions against Pinocchio's ABA (worst seen: 2e-11 for eq. 25,
5e-14 for the torque-based prediction), 1e-6 against pybullet's one-step integration (worst
seen 6e-10 on COMAN+, 1e-8 on the Panda).
"""

from __future__ import annotations

import importlib.metadata
import itertools
import xml.etree.ElementTree as ET
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pybullet as pb
import pytest
from scipy.optimize import minimize

from uosc_ros.config import COMAN_JOINTS
from uosc_ros.errors import MalformedInputError
from uosc_ros.model import RobotModel, RobotState
from uosc_ros.osc.spec import ExplicitTerms
from uosc_ros.osc.terms import OscTerms, UnderactuatedOsc
from uosc_ros.resources import urdf_path
from uosc_ros.types import Actuation

PANDA_JOINTS = [f'panda_joint{i}' for i in range(1, 8)]
RCOND = 1e-6
N_CASES = 200  # random (state, mask) pairs per arm with 0 … k−3 failed joints
N_OVER = 60  # with k−2 … k failed joints
N_BULLET = 40
REL = 1e-9
BULLET_REL = 1e-6
DT = 1e-3  # [s] pybullet time step


def panda_urdf() -> Path:
    """The Panda URDF shipped by the example-robot-data wheel."""
    path = importlib.metadata.distribution('example-robot-data').locate_file(
        'cmeel.prefix/share/example-robot-data/robots/panda_description/urdf/panda.urdf'
    )
    return Path(str(path))


@dataclass(frozen=True)
class Arm:
    name: str
    model: RobotModel
    urdf: Path


def _coman() -> Arm:
    return Arm('coman', RobotModel(urdf_path(), 'RBall', COMAN_JOINTS), urdf_path())


def _panda() -> Arm:
    return Arm('panda', RobotModel(panda_urdf(), 'panda_hand', PANDA_JOINTS), panda_urdf())


ARMS: dict[str, Callable[[], Arm]] = {'coman': _coman, 'panda': _panda}


@pytest.fixture(scope='module', params=sorted(ARMS))
def arm(request: pytest.FixtureRequest) -> Arm:
    return ARMS[request.param]()


@pytest.fixture(scope='module')
def osc() -> UnderactuatedOsc:
    return UnderactuatedOsc(rcond=RCOND)


# -- the independent computation -------------------------------------------------------------


def explicit(state: RobotState, mask: np.ndarray) -> ExplicitTerms:
    """The paper's matrices from explicit inverses (uosc_ros.osc.spec)."""
    return ExplicitTerms.of(state.A, state.J, mask == 1.0, RCOND)


def p_o_of(ref: ExplicitTerms) -> np.ndarray:
    """P_o = (J̄ᵀ)^# J̄ᵀ, (J̄ᵀ)^# = W_s⁺ J̄ (J̄ᵀ W_s⁺ J̄)⁻¹ with W_s⁺ = Sᵀ W⁻¹ S (Property 1)."""
    ws_plus = ref.S.T @ ref.w_inv @ ref.S
    jbar = ref.jbar_t.T
    weighted = ws_plus @ jbar @ np.linalg.inv(ref.jbar_t @ ws_plus @ jbar)
    return weighted @ ref.jbar_t


@dataclass
class Case:
    state: RobotState
    mask: np.ndarray
    terms: OscTerms
    ref: ExplicitTerms
    x_dd_ref: np.ndarray  # ẍ* [m/s²]
    q_dd_null: np.ndarray  # q̈₀ [rad/s²]


def random_mask(rng: np.random.Generator, k: int, failed: int) -> np.ndarray:
    mask = np.zeros(k)
    mask[rng.choice(k, size=failed, replace=False)] = 1.0
    return mask


def task_condition(state: RobotState, mask: np.ndarray) -> float:
    """Eigenvalue ratio of Ĵ W⁻¹ Ĵᵀ from explicit inverses (inf when fewer than 3 actuated)."""
    ref = explicit(state, mask)
    e = np.linalg.eigvalsh(ref.jhat @ ref.w_inv @ ref.jhat.T)
    return float(e[-1] / e[0]) if e[0] > 0.0 else float('inf')


def make_cases(
    arm: Arm,
    osc: UnderactuatedOsc,
    count: int,
    seed: int,
    failed: range,
    margin: float = 0.0,
    max_condition: float = float('inf'),
) -> list[Case]:
    """Random states within the limits (shrunk by ``margin`` of each range) and masks.

    With ``max_condition``, draws whose Ĵ W⁻¹ Ĵᵀ is worse conditioned than that (by the
    explicit computation) are redrawn: the remaining actuated joints cannot move the hand in
    some direction there, and eq. 13 needs the inverse.
    """
    rng = np.random.default_rng(seed)
    model = arm.model
    lo, up = model.limits.lower, model.limits.upper
    lo, up = lo + margin * (up - lo), up - margin * (up - lo)
    cases: list[Case] = []
    while len(cases) < count:
        state = model.new_state()
        model.update(state, rng.uniform(lo, up), rng.uniform(-2.0, 2.0, model.nv))
        mask = random_mask(rng, model.nv, int(rng.choice(failed)))
        if task_condition(state, mask) > max_condition:
            continue
        terms = osc.terms(state, Actuation.from_mask(mask, model.nv))
        cases.append(
            Case(
                state,
                mask,
                terms,
                explicit(state, mask),
                rng.uniform(-5.0, 5.0, model.task_dim),
                rng.uniform(-5.0, 5.0, model.nv),
            )
        )
    return cases


REGULAR = 1e5  # Ĵ W⁻¹ Ĵᵀ condition below which a case counts as regular (1 / rcond = 1e6)


@pytest.fixture(scope='module')
def cases(arm: Arm, osc: UnderactuatedOsc) -> list[Case]:
    """Regular cases: 0 … k−3 failed joints and Ĵ W⁻¹ Ĵᵀ conditioned better than REGULAR."""
    k = arm.model.nv
    return make_cases(arm, osc, N_CASES, seed=100, failed=range(0, k - 2), max_condition=REGULAR)


@pytest.fixture(scope='module')
def over_failed(arm: Arm, osc: UnderactuatedOsc) -> list[Case]:
    k = arm.model.nv
    return make_cases(arm, osc, N_OVER, seed=101, failed=range(k - 2, k + 1))


def test_damped_flag_follows_task_conditioning(arm: Arm, osc: UnderactuatedOsc) -> None:
    """Over all masks with ≥ 3 actuated joints, the damped flag is raised exactly when the
    explicit Ĵ W⁻¹ Ĵᵀ (or Λ⁻¹) is conditioned worse than 1 / rcond, and torques stay finite.

    Some 3-joint actuations (e.g. only yaw joints left) are near-singular for the task: this
    is where the damping matters.
    """
    k = arm.model.nv
    flags = []
    for c in make_cases(arm, osc, 300, seed=108, failed=range(0, k - 2)):
        e = np.linalg.eigvalsh(np.linalg.inv(c.ref.lam))
        worst_ratio = max(task_condition(c.state, c.mask), e[-1] / e[0])
        if abs(np.log(worst_ratio * RCOND)) > 1e-3:  # not at the switching threshold
            assert c.terms.damped == (worst_ratio > 1.0 / RCOND)
        assert np.all(np.isfinite(osc.torque(c.terms, c.x_dd_ref, c.q_dd_null)))
        flags.append(c.terms.damped)
    assert not all(flags)


def rel(a: np.ndarray, b: np.ndarray, scale: float | None = None) -> float:
    """‖a − b‖ / scale (default ‖b‖), Frobenius norms."""
    s = float(np.linalg.norm(b)) if scale is None else scale
    return float(np.linalg.norm(a - b)) / max(s, 1e-300)


def worst(values: Iterator[float] | list[float]) -> float:
    return max(values)


# -- the terms against their definitions -------------------------------------------------------


def test_terms_match_explicit_definitions(cases: list[Case]) -> None:
    """W⁻¹ (Schur path) = inv(S A⁻¹ Sᵀ); Λ, J̄, Ĵ, Ĵ⁺, Nᵀ, S̄ᵀ(b+g), ẍ_u2 match eq. 4–14, 25."""
    errors: dict[str, float] = {}
    for c in cases:
        t, r, h = c.terms, c.ref, c.state.h
        act = t.actuation.actuated_idx
        una = t.actuation.unactuated_idx
        found = {
            'w_inv': rel(t.w_inv, r.w_inv),
            'lam': rel(t.lam, r.lam),
            'jbar': rel(t.jbar, r.jbar_t.T),
            'a_inv_jt': rel(t.a_inv_jt, r.a_inv @ c.state.J.T),
            'a_inv_h': rel(t.a_inv_h, r.a_inv @ h),
            'jhat': rel(t.jhat, r.jhat),
            'jhat_pinv': rel(t.jhat_pinv, r.jhat_pinv),
            'null_proj': rel(t.null_proj, np.eye(act.size) - r.jhat_pinv @ r.jhat, 1.0),
            'task_map': rel(t.task_map, r.S.T @ r.jhat_pinv @ r.lam),
            'bias_torque': rel(t.bias_torque, r.p_a @ h),
            'x_u2': rel(
                t.x_u2,
                -c.state.J @ r.a_inv @ (np.eye(c.state.nv) - r.p_a) @ h,
                float(np.linalg.norm(c.state.J @ r.a_inv @ h)),
            ),
            'm_a': rel(t.m_a, c.state.J[:, act] @ r.jbar_t.T[act], 1.0),
            'm_u': rel(t.m_u, c.state.J[:, una] @ r.jbar_t.T[una], 1.0),
            'm_a+m_u=I': rel(t.m_a + t.m_u, np.eye(3)),
        }
        for key, value in found.items():
            errors[key] = max(errors.get(key, 0.0), value)
        assert not t.damped
    bad = {key: value for key, value in errors.items() if value > REL}
    assert not bad, f'relative errors above {REL}: {bad}'


def test_condition_numbers_match_eigenvalues(cases: list[Case]) -> None:
    """The reported conditions are eigenvalue ratios of Λ⁻¹ = J A⁻¹ Jᵀ and of Ĵ W⁻¹ Ĵᵀ."""
    for c in cases:
        e_lam = np.linalg.eigvalsh(np.linalg.inv(c.ref.lam))
        e_task = np.linalg.eigvalsh(c.ref.jhat @ c.ref.w_inv @ c.ref.jhat.T)
        assert c.terms.lambda_condition == pytest.approx(e_lam[-1] / e_lam[0], rel=1e-6)
        assert c.terms.task_condition == pytest.approx(e_task[-1] / e_task[0], rel=1e-6)


def test_sbar_is_a_right_inverse_of_st(cases: list[Case], over_failed: list[Case]) -> None:
    """S̄ᵀ Sᵀ = I for S̄ᵀ of eq. 4, built from explicit inverses and from the code's W⁻¹."""
    for c in cases + over_failed:
        if c.ref.S.shape[0] == 0:
            continue
        eye = np.eye(c.ref.S.shape[0])
        assert rel(c.ref.sbar_t @ c.ref.S.T, eye) < REL
        sbar_code = c.terms.w_inv @ c.ref.S @ c.ref.a_inv
        assert rel(sbar_code @ c.ref.S.T, eye) < REL
        assert rel(sbar_code, c.ref.sbar_t) < REL


# -- the paper's properties -------------------------------------------------------------------


def p_o_code(c: Case) -> np.ndarray:
    """P_o from the code's terms: Sᵀ Ĵ⁺ J̄ᵀ."""
    return c.ref.S.T @ c.terms.jhat_pinv @ c.terms.jbar.T


def test_property_1(cases: list[Case]) -> None:
    """Property 1: Sᵀ Ĵ⁺ J̄ᵀ = P_o = (J̄ᵀ)^# J̄ᵀ, (J̄ᵀ)^# the W_s⁺-weighted pseudo-inverse."""
    err = worst(rel(p_o_code(c), p_o_of(c.ref)) for c in cases)
    assert err < REL


def test_property_2(cases: list[Case]) -> None:
    """Property 2: J̄ᵀ (I − P_o) = 0."""
    err = worst(
        rel(c.ref.jbar_t @ (np.eye(c.state.nv) - p_o_code(c)), 0.0 * c.ref.jbar_t, _scale(c))
        for c in cases
    )
    assert err < REL


def _scale(c: Case) -> float:
    return float(np.linalg.norm(c.ref.jbar_t) * (1.0 + np.linalg.norm(p_o_code(c))))


def test_property_3(cases: list[Case]) -> None:
    """Property 3: (I − P_a)(I − P_o) Sᵀ = 0, with P_a = Sᵀ S̄ᵀ of eq. 20."""
    for c in cases:
        eye = np.eye(c.state.nv)
        value = (eye - c.ref.p_a) @ (eye - p_o_code(c)) @ c.ref.S.T
        scale = (1.0 + np.linalg.norm(c.ref.p_a)) * (1.0 + np.linalg.norm(p_o_code(c)))
        assert np.linalg.norm(value) < REL * scale


def test_pa_po_equals_po(cases: list[Case]) -> None:
    """P_a P_o = P_o (used in the proof of Property 3), and both are idempotent."""
    for c in cases:
        p_o, p_a = p_o_code(c), c.ref.p_a
        scale = float(np.linalg.norm(p_a) * np.linalg.norm(p_o))
        assert rel(p_a @ p_o, p_o, scale) < REL
        assert rel(p_o @ p_o, p_o, float(np.linalg.norm(p_o)) ** 2) < REL
        assert rel(p_a @ p_a, p_a, float(np.linalg.norm(p_a)) ** 2) < REL


def test_jhat_pinv_is_a_right_inverse(cases: list[Case]) -> None:
    """Ĵ Ĵ⁺ = I (n×n) whenever at least n joints are actuated and Ĵ has full row rank."""
    for c in cases:
        assert rel(c.terms.jhat @ c.terms.jhat_pinv, np.eye(3)) < REL


def test_null_space_does_not_reach_the_task(cases: list[Case]) -> None:
    """J A⁻¹ Sᵀ Nᵀ = 0: actuated torques through Nᵀ produce no task acceleration."""
    for c in cases:
        j_a_st = c.state.J @ c.ref.a_inv @ c.ref.S.T
        value = j_a_st @ c.terms.null_proj
        assert np.linalg.norm(value) < REL * np.linalg.norm(j_a_st) * (
            1.0 + np.linalg.norm(c.terms.null_proj)
        )


# -- the torque of eq. 16 -----------------------------------------------------------------------


def test_torque_zero_on_unactuated_joints(
    osc: UnderactuatedOsc, cases: list[Case], over_failed: list[Case]
) -> None:
    """Γ of eq. 16 is exactly 0.0 on every un-actuated joint, finite everywhere."""
    for c in cases + over_failed:
        tau = osc.torque(c.terms, c.x_dd_ref, c.q_dd_null)
        assert np.all(np.isfinite(tau))
        np.testing.assert_array_equal(tau[c.mask == 1.0], 0.0)
        np.testing.assert_array_equal(c.terms.task_map[c.mask == 1.0], 0.0)


def test_full_actuation_is_standard_osc(arm: Arm, osc: UnderactuatedOsc) -> None:
    """No failed joint: eq. 16 = Jᵀ Λ ẍ* + (I − Jᵀ J̄ᵀ) A q̈₀ + b + g (classical OSC)."""
    k = arm.model.nv
    for c in make_cases(arm, osc, 100, seed=102, failed=range(0, 1)):
        tau = osc.torque(c.terms, c.x_dd_ref, c.q_dd_null)
        J = c.state.J
        task = J.T @ c.ref.lam @ c.x_dd_ref
        null = (np.eye(k) - J.T @ c.ref.jbar_t) @ c.state.A @ c.q_dd_null
        expected = task + null + c.state.b + c.state.g
        scale = float(np.linalg.norm(task) + np.linalg.norm(null) + np.linalg.norm(c.state.h))
        assert rel(tau, expected, scale) < REL


# -- eq. 25 and the prediction against forward dynamics ----------------------------------------


def true_task_acceleration(arm: Arm, c: Case, tau: np.ndarray) -> np.ndarray:
    """ẍ = J q̈ + J̇q̇ with q̈ from Pinocchio's ABA (an algorithm independent of CRBA)."""
    q_dd = arm.model.forward_dynamics(c.state.q, c.state.v, tau)
    return c.state.J @ q_dd + c.state.jdot_qdot


def test_prediction_matches_forward_dynamics(
    arm: Arm, osc: UnderactuatedOsc, cases: list[Case], over_failed: list[Case]
) -> None:
    """x_dd_predicted = J·ABA(q, q̇, Γ) + J̇q̇ for every mask; x_dd_eq25 too while Ĵ is full rank.

    Also the closed-loop identity of the notes: ẍ = ẍ* + ẍ_u2 + J̇q̇ (perfect model).
    """
    for c in cases + over_failed:
        tau = osc.torque(c.terms, c.x_dd_ref, c.q_dd_null)
        dec = osc.decompose(c.state, c.terms, c.x_dd_ref, tau)
        truth = true_task_acceleration(arm, c, tau)
        scale = max(float(np.linalg.norm(truth)), 1.0)
        assert rel(dec.x_dd_predicted, truth, scale) < REL
        if c.terms.actuation.n_actuated >= 3:
            assert rel(dec.x_dd_eq25, truth, scale) < REL
            loop = c.x_dd_ref + c.terms.x_u2 + c.state.jdot_qdot
            assert rel(loop, truth, scale) < REL
            np.testing.assert_allclose(dec.x_a + dec.x_u1, c.x_dd_ref, rtol=0, atol=REL * scale)
        else:
            assert c.terms.damped


def test_prediction_of_arbitrary_torque(arm: Arm, osc: UnderactuatedOsc) -> None:
    """predict_task_acceleration holds for any torque, not only eq. 16's (clipped commands)."""
    rng = np.random.default_rng(103)
    for c in make_cases(arm, osc, 50, seed=104, failed=range(0, arm.model.nv + 1)):
        tau = rng.uniform(-20.0, 20.0, arm.model.nv)
        tau[c.mask == 1.0] = 0.0
        dec = osc.decompose(c.state, c.terms, c.x_dd_ref, tau)
        truth = true_task_acceleration(arm, c, tau)
        assert rel(dec.x_dd_predicted, truth, max(float(np.linalg.norm(truth)), 1.0)) < REL


# -- against pybullet ----------------------------------------------------------------------------


def bullet_urdf(arm: Arm, directory: Path) -> Path:
    """A copy pybullet can load: Panda fingers welded at 0 (as Pinocchio locks them), no meshes."""
    if arm.name == 'coman':
        return arm.urdf
    tree = ET.parse(arm.urdf)
    for joint in tree.getroot().iter('joint'):
        if joint.get('name') not in PANDA_JOINTS and joint.get('type') != 'fixed':
            joint.set('type', 'fixed')
    for link in tree.getroot().iter('link'):
        for tag in ('visual', 'collision'):
            for element in link.findall(tag):
                link.remove(element)
    path = directory / 'panda_for_bullet.urdf'
    tree.write(path)
    return path


@dataclass
class BulletArm:
    client: int
    body: int
    joints: list[int]


@pytest.fixture(scope='module')
def bullet(arm: Arm, tmp_path_factory: pytest.TempPathFactory) -> Iterator[BulletArm]:
    """A DIRECT world: fixed base, inertia from the file, g = −9.81, 1 ms steps, no damping."""
    client = pb.connect(pb.DIRECT)
    pb.setGravity(0.0, 0.0, -9.81, physicsClientId=client)
    pb.setTimeStep(DT, physicsClientId=client)
    body = pb.loadURDF(
        str(bullet_urdf(arm, tmp_path_factory.mktemp(arm.name))),
        useFixedBase=True,
        flags=pb.URDF_USE_INERTIA_FROM_FILE,
        physicsClientId=client,
    )
    count = pb.getNumJoints(body, physicsClientId=client)
    joints = [
        i
        for i in range(count)
        if pb.getJointInfo(body, i, physicsClientId=client)[2] != pb.JOINT_FIXED
    ]
    names = [pb.getJointInfo(body, i, physicsClientId=client)[1].decode() for i in joints]
    assert names == list(arm.model.joint_names)
    pb.setJointMotorControlArray(
        body, joints, pb.VELOCITY_CONTROL, forces=[0.0] * len(joints), physicsClientId=client
    )
    for link in range(-1, count):
        pb.changeDynamics(
            body,
            link,
            linearDamping=0.0,
            angularDamping=0.0,
            jointDamping=0.0,
            physicsClientId=client,
        )
    yield BulletArm(client, body, joints)
    pb.disconnect(client)


def bullet_step(world: BulletArm, q: np.ndarray, v: np.ndarray, tau: np.ndarray) -> tuple:
    """Reset to (q, q̇), apply Γ for one step; return (q₁, q̇₁)."""
    c, b = world.client, world.body
    for joint, qi, vi in zip(world.joints, q, v, strict=True):
        pb.resetJointState(b, joint, float(qi), float(vi), physicsClientId=c)
    pb.setJointMotorControlArray(
        b, world.joints, pb.TORQUE_CONTROL, forces=tau.tolist(), physicsClientId=c
    )
    pb.stepSimulation(physicsClientId=c)
    states = pb.getJointStates(b, world.joints, physicsClientId=c)
    return np.array([s[0] for s in states]), np.array([s[1] for s in states])


def test_prediction_matches_pybullet(arm: Arm, osc: UnderactuatedOsc, bullet: BulletArm) -> None:
    """Eq. 16's torque in pybullet for one step: ẍ = J (q̇₁ − q̇₀)/dt + J̇q̇ matches the prediction.

    Bullet integrates semi-implicitly, q̇₁ = q̇₀ + dt q̈(q₀, q̇₀, Γ), q₁ = q₀ + dt q̇₁ (checked
    below), so (q̇₁ − q̇₀)/dt is the acceleration at the measured state. States are kept 20 %
    of each range away from the limits, so no limit constraint is active.
    """
    k = arm.model.nv
    lo, up = arm.model.limits.lower, arm.model.limits.upper
    checked = regular = 0
    for c in make_cases(arm, osc, N_BULLET, seed=105, failed=range(0, k + 1), margin=0.2):
        tau = osc.torque(c.terms, c.x_dd_ref, c.q_dd_null)
        q1, v1 = bullet_step(bullet, c.state.q, c.state.v, tau)
        np.testing.assert_allclose(q1, c.state.q + DT * v1, rtol=0.0, atol=1e-12)
        assert np.all((q1 > lo) & (q1 < up))
        assert np.abs(v1).max() < 90.0  # Bullet clamps joint speeds at 100 rad/s
        q_dd = (v1 - c.state.v) / DT
        measured = c.state.J @ q_dd + c.state.jdot_qdot
        dec = osc.decompose(c.state, c.terms, c.x_dd_ref, tau)
        scale = max(float(np.linalg.norm(measured)), 1.0)
        assert rel(dec.x_dd_predicted, measured, scale) < BULLET_REL
        if task_condition(c.state, c.mask) < REGULAR:
            assert rel(dec.x_dd_eq25, measured, scale) < BULLET_REL
            regular += 1
        checked += 1
    assert checked == N_BULLET and regular > N_BULLET // 2


# -- inputs and degenerate cases ---------------------------------------------------------------


@pytest.mark.parametrize(
    'mask',
    [
        [0.0] * 6,
        [0.0] * 8,
        [[0.0]] * 7,
        [0.0, 0.5, 0, 0, 0, 0, 0],
        [0.0, 0, 2.0, 0, 0, 0, 0],
        [-1.0, 0, 0, 0, 0, 0, 0],
        [0.0, 0, 0, np.nan, 0, 0, 0],
        [0.0, 0, 0, 0, np.inf, 0, 0],
    ],
)
def test_bad_fault_masks_raise(mask: list) -> None:
    """Actuation.from_mask rejects a wrong length, values other than 0/1, NaN and Inf."""
    with pytest.raises(MalformedInputError):
        Actuation.from_mask(mask, 7)


def test_actuation_from_mask_round_trip() -> None:
    """Indices are sorted, S is the identity's actuated rows, as_mask gives the mask back."""
    mask = np.array([0.0, 1, 0, 0, 1, 0, 0])
    a = Actuation.from_mask(mask, 7)
    np.testing.assert_array_equal(a.actuated_idx, [0, 2, 3, 5, 6])
    np.testing.assert_array_equal(a.unactuated_idx, [1, 4])
    np.testing.assert_array_equal(a.selection_matrix() @ np.arange(7.0), [0, 2, 3, 5, 6])
    np.testing.assert_array_equal(a.as_mask(), mask)
    assert Actuation.from_mask([True, False, False, False, False, False, True], 7).n_actuated == 5


def test_actuation_for_wrong_arm_raises(arm: Arm, osc: UnderactuatedOsc) -> None:
    """terms() refuses an actuation built for a different number of joints."""
    state = arm.model.new_state()
    arm.model.update(
        state, np.clip(np.zeros(7), arm.model.limits.lower, arm.model.limits.upper), np.zeros(7)
    )
    with pytest.raises(MalformedInputError):
        osc.terms(state, Actuation.full(6))


def test_too_few_actuated_joints(arm: Arm, osc: UnderactuatedOsc) -> None:
    """Every mask with 2, 1 or 0 actuated joints: finite torque, zero where failed, damped flag."""
    k = arm.model.nv
    rng = np.random.default_rng(106)
    lo, up = arm.model.limits.lower, arm.model.limits.upper
    state = arm.model.new_state()
    for _ in range(3):
        arm.model.update(state, rng.uniform(lo, up), rng.uniform(-2.0, 2.0, k))
        for n_act in (2, 1, 0):
            for kept in itertools.combinations(range(k), n_act):
                mask = np.ones(k)
                mask[list(kept)] = 0.0
                terms = osc.terms(state, Actuation.from_mask(mask, k))
                tau = osc.torque(terms, rng.uniform(-5, 5, 3), rng.uniform(-5, 5, k))
                assert np.all(np.isfinite(tau))
                np.testing.assert_array_equal(tau[mask == 1.0], 0.0)
                assert terms.damped
                assert terms.task_condition > 1.0 / RCOND  # inf when exactly singular
                if n_act == 0:
                    np.testing.assert_array_equal(tau, 0.0)
                dec = osc.decompose(state, terms, np.zeros(3), tau)
                assert np.all(np.isfinite(dec.x_dd_eq25))
                assert np.all(np.isfinite(dec.x_dd_predicted))


def singular_configuration(model: RobotModel) -> np.ndarray:
    """A configuration where the position Jacobian loses rank (the arm stretched out)."""
    state = model.new_state()
    lo, up = model.limits.lower, model.limits.upper

    def sigma_min(q: np.ndarray) -> float:
        model.update(state, np.clip(q, lo, up), np.zeros(model.nv))
        return float(np.linalg.svd(state.J, compute_uv=False)[-1])

    best = None
    for start in (np.clip(np.zeros(model.nv), lo, up), 0.5 * (lo + up)):
        result = minimize(
            sigma_min,
            start,
            method='Nelder-Mead',
            bounds=list(zip(lo, up, strict=True)),
            options={'xatol': 1e-10, 'fatol': 1e-14, 'maxiter': 20000},
        )
        if best is None or result.fun < best.fun:
            best = result
    assert best is not None
    return np.clip(best.x, lo, up)


def test_near_singular_configuration(arm: Arm, osc: UnderactuatedOsc) -> None:
    """At and near a kinematic singularity torques stay finite and bounded, the flag is raised.

    The damped inverse bounds ‖Λ‖₂ by 1 / (rcond · λ_max(Λ⁻¹)); approaching the singularity,
    the reported condition grows past 1 / rcond exactly when the damping switches on.
    """
    model = arm.model
    q_sing = singular_configuration(model)
    state = model.new_state()
    model.update(state, q_sing, np.zeros(model.nv))
    sigma = np.linalg.svd(state.J, compute_uv=False)
    assert sigma[-1] < 1e-6 * sigma[0]  # the search really found a singularity
    masks = [np.zeros(model.nv)] + list(np.eye(model.nv))
    for mask in masks:
        terms = osc.terms(state, Actuation.from_mask(mask, model.nv))
        assert terms.damped
        assert terms.lambda_condition > 1.0 / RCOND
        e_max = np.linalg.eigvalsh(state.J @ np.linalg.solve(state.A, state.J.T))[-1]
        assert np.linalg.norm(terms.lam, 2) <= 1.0 / (RCOND * e_max) * (1 + 1e-9)
        tau = osc.torque(terms, np.full(3, 5.0), np.zeros(model.nv))
        assert np.all(np.isfinite(tau))
        np.testing.assert_array_equal(tau[mask == 1.0], 0.0)
    # Along a line towards the singularity: the flag follows the independent condition number.
    rng = np.random.default_rng(107)
    q_far = rng.uniform(model.limits.lower, model.limits.upper)
    seen = set()
    for s in np.concatenate([np.linspace(0.0, 0.999, 40), 1.0 - np.logspace(-3, -9, 30)]):
        model.update(state, (1.0 - s) * q_far + s * q_sing, np.zeros(model.nv))
        terms = osc.terms(state, Actuation.full(model.nv))
        e = np.linalg.eigvalsh(state.J @ np.linalg.solve(state.A, state.J.T))
        ratio = e[-1] / e[0] if e[0] > 0.0 else np.inf
        if abs(np.log(ratio * RCOND)) > 1e-3:  # away from the switching threshold
            assert terms.damped == (ratio > 1.0 / RCOND)
            seen.add(terms.damped)
        assert np.all(np.isfinite(osc.torque(terms, np.full(3, 5.0), np.zeros(model.nv))))
    assert seen == {True, False}


def test_a_workspace_of_other_rows_is_not_reused(osc: UnderactuatedOsc) -> None:
    """A workspace of the same actuation but another number of task rows (a pose state after
    a position one) is replaced, not written past its end: the terms of the 6-row state are
    those of a fresh workspace, bit for bit."""
    pose = RobotModel(urdf_path(), 'RBall', list(COMAN_JOINTS), task='pose')
    six = pose.new_state()
    q = np.array([0.3, -0.3, 0.2, -1.0, 0.2, 0.3, 0.1])
    pose.update(six, q, np.full(7, 0.1))
    three = RobotState.allocate(7, 3)
    three.A[:], three.J[:], three.h[:] = six.A, six.J[:3], six.h
    actuation = Actuation.from_mask(np.eye(7)[3], 7)
    small = osc.terms(three, actuation)
    terms = osc.terms(six, actuation, small)
    assert terms is not small and terms.lam.shape == (6, 6)
    fresh = osc.terms(six, actuation)
    np.testing.assert_array_equal(terms.jhat_pinv, fresh.jhat_pinv)
