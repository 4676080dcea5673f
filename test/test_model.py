"""RobotModel on two arms: the COMAN+ right arm and the Franka Panda (fingers locked).

Every quantity of ``RobotState`` is checked against a computation that does not share its
code path: A against finite differences of RNEA in q̈ (exact, RNEA is linear in q̈), b + g and
g against RNEA on a fresh Pinocchio data, J and J̇q̇ against central finite differences of
the end-effector position and of J(q) q̇ (step 1e-6, truncation O(ε²) ≈ 1e-12, round-off
≈ 1e-10; checked at 1e-7 relative).
"""

from __future__ import annotations

import importlib.metadata
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from uosc_ros.config import COMAN_JOINTS
from uosc_ros.errors import ConfigError, MalformedInputError
from uosc_ros.model import RobotModel, RobotState
from uosc_ros.resources import urdf_path

PANDA_JOINTS = [f'panda_joint{i}' for i in range(1, 8)]
N_STATES = 40
EPS = 1e-6  # [rad] finite-difference step
FD_REL = 1e-7


def panda_urdf() -> Path:
    """The Panda URDF shipped by the example-robot-data wheel (no Python module in it)."""
    path = importlib.metadata.distribution('example-robot-data').locate_file(
        'cmeel.prefix/share/example-robot-data/robots/panda_description/urdf/panda.urdf'
    )
    return Path(str(path))


ARMS = {
    'coman': lambda: RobotModel(urdf_path(), 'RBall', COMAN_JOINTS),
    'panda': lambda: RobotModel(panda_urdf(), 'panda_hand', PANDA_JOINTS),
}


@pytest.fixture(scope='module', params=sorted(ARMS))
def arm(request: pytest.FixtureRequest) -> RobotModel:
    return ARMS[request.param]()


def random_states(model: RobotModel, count: int, seed: int) -> list[tuple[np.ndarray, np.ndarray]]:
    rng = np.random.default_rng(seed)
    lo, up = model.limits.lower, model.limits.upper
    return [(rng.uniform(lo, up), rng.uniform(-2.0, 2.0, model.nv)) for _ in range(count)]


def filled(model: RobotModel, q: np.ndarray, v: np.ndarray) -> RobotState:
    state = model.new_state()
    model.update(state, q, v)
    return state


def test_models_load_with_locked_joints(arm: RobotModel) -> None:
    """Both arms give a 7-joint model in the given joint order; Panda's fingers are locked."""
    assert arm.nv == 7
    assert arm.task_dim == 3
    assert list(arm.model.names)[1:] == list(arm.joint_names)
    assert np.all(arm.limits.lower < arm.limits.upper)
    assert np.all(arm.limits.effort > 0.0) and np.all(arm.limits.velocity > 0.0)


def test_inertia_symmetric_positive_definite(arm: RobotModel) -> None:
    """A is exactly symmetric, positive definite, and equals ∂RNEA/∂q̈ column by column."""
    data = arm.model.createData()
    for q, v in random_states(arm, N_STATES, seed=10):
        state = filled(arm, q, v)
        np.testing.assert_array_equal(state.A, state.A.T)
        assert np.linalg.eigvalsh(state.A)[0] > 0.0
        base = pin.rnea(arm.model, data, q, v, np.zeros(arm.nv))
        columns = np.column_stack(
            [pin.rnea(arm.model, data, q, v, e) - base for e in np.eye(arm.nv)]
        )
        np.testing.assert_allclose(state.A, columns, rtol=0.0, atol=1e-12 * np.abs(columns).max())


def test_bias_and_gravity_match_rnea(arm: RobotModel) -> None:
    """h = b + g = RNEA(q, q̇, 0), g = RNEA(q, 0, 0), b = h − g (Pinocchio, fresh data)."""
    data = arm.model.createData()
    zero = np.zeros(arm.nv)
    for q, v in random_states(arm, N_STATES, seed=11):
        state = filled(arm, q, v)
        h = pin.rnea(arm.model, data, q, v, zero)
        g = pin.rnea(arm.model, data, q, zero, zero)
        scale = 1e-12 * max(1.0, np.abs(h).max())
        np.testing.assert_allclose(state.h, h, rtol=0.0, atol=scale)
        np.testing.assert_allclose(state.g, g, rtol=0.0, atol=scale)
        np.testing.assert_allclose(state.b, h - g, rtol=0.0, atol=scale)


def test_jacobian_matches_finite_differences(arm: RobotModel) -> None:
    """J's column i is the central difference of the end-effector position along joint i."""
    for q, v in random_states(arm, N_STATES, seed=12):
        state = filled(arm, q, v)
        fd = np.column_stack(
            [
                (arm.ee_position(q + EPS * e) - arm.ee_position(q - EPS * e)) / (2.0 * EPS)
                for e in np.eye(arm.nv)
            ]
        )
        np.testing.assert_allclose(state.J, fd, rtol=0.0, atol=FD_REL * np.abs(fd).max())
        np.testing.assert_allclose(state.x, arm.ee_position(q), rtol=0.0, atol=1e-15)
        np.testing.assert_allclose(state.xd, fd @ v, rtol=0.0, atol=FD_REL * np.abs(fd @ v).max())


def test_jdot_qdot_matches_finite_differences(arm: RobotModel) -> None:
    """J̇q̇ = d/dt (J(q) q̇) at constant q̇ = (J(q + εq̇) − J(q − εq̇)) q̇ / 2ε."""
    plus, minus = arm.new_state(), arm.new_state()
    for q, v in random_states(arm, N_STATES, seed=13):
        state = filled(arm, q, v)
        arm.update(plus, q + EPS * v, v)
        arm.update(minus, q - EPS * v, v)
        fd = (plus.J - minus.J) @ v / (2.0 * EPS)
        scale = max(1e-3, float(np.abs(fd).max()))
        np.testing.assert_allclose(state.jdot_qdot, fd, rtol=0.0, atol=FD_REL * scale)
        # ẍ = J q̈ + J̇q̇: J̇q̇ is the end-effector acceleration at q̈ = 0, a second difference
        # of the position along q̇ (step 1e-4: round-off and truncation both ≈ 1e-8).
        h2 = 1e-4
        x_dd = (arm.ee_position(q + h2 * v) - 2 * state.x + arm.ee_position(q - h2 * v)) / h2**2
        np.testing.assert_allclose(state.jdot_qdot, x_dd, rtol=0.0, atol=1e-5 * scale)


def test_pose_task_rows(arm: RobotModel) -> None:
    """With task='pose' the angular rows are ω = J_ω q̇ (finite differences of the rotation)."""
    model = RobotModel(
        urdf_path() if 'RShSag' in arm.joint_names else panda_urdf(),
        arm.ee_frame,
        arm.joint_names,
        task='pose',
    )
    assert model.task_dim == 6
    plus, minus = model.new_state(), model.new_state()
    for q, v in random_states(model, 10, seed=14):
        state = filled(model, q, v)
        np.testing.assert_allclose(state.J[:3], filled(arm, q, v).J, rtol=0.0, atol=1e-14)
        model.update(plus, q + EPS * v, v)
        model.update(minus, q - EPS * v, v)
        omega = pin.log3(plus.rotation @ minus.rotation.T) / (2.0 * EPS)
        np.testing.assert_allclose(state.xd[3:], omega, rtol=0.0, atol=FD_REL * np.abs(v).sum())
        fd = (plus.J - minus.J) @ v / (2.0 * EPS)
        np.testing.assert_allclose(
            state.jdot_qdot, fd, rtol=0.0, atol=FD_REL * max(1e-3, float(np.abs(fd).max()))
        )


@pytest.mark.parametrize(
    'q, v',
    [
        (np.zeros(6), np.zeros(7)),
        (np.zeros(8), np.zeros(7)),
        (np.zeros((7, 1)), np.zeros(7)),
        (np.zeros(7), np.zeros(6)),
        (np.array([0.0, np.nan, 0, 0, 0, 0, 0]), np.zeros(7)),
        (np.zeros(7), np.array([0.0, 0, 0, np.inf, 0, 0, 0])),
        (np.zeros(7), np.array([0.0, 0, 0, 0, 0, 0, -np.inf])),
    ],
)
def test_malformed_joint_vectors_raise(arm: RobotModel, q: np.ndarray, v: np.ndarray) -> None:
    """Wrong-length or non-finite q, q̇ raise MalformedInputError and leave the state untouched."""
    state = filled(arm, np.full(7, 0.1).clip(arm.limits.lower, arm.limits.upper), np.ones(7))
    before = {name: np.copy(getattr(state, name)) for name in ('q', 'v', 'A', 'h', 'J')}
    with pytest.raises(MalformedInputError):
        arm.update(state, q, v)
    for name, value in before.items():
        np.testing.assert_array_equal(getattr(state, name), value)


@pytest.mark.parametrize(
    'kwargs',
    [
        {'joint_names': ['RShSag', 'RShLat', 'NoSuchJoint']},
        {'joint_names': ['RShSag', 'RShSag']},
        {'joint_names': ['RShLat', 'RShSag']},  # against the kinematic order
        {'ee_frame': 'NoSuchFrame'},
        {'task': 'orientation'},
    ],
)
def test_bad_configuration_raises(kwargs: dict) -> None:
    """Unknown or duplicated joints, wrong joint order, unknown frame, bad task: ConfigError."""
    args: dict = {'urdf': urdf_path(), 'ee_frame': 'RBall', 'joint_names': COMAN_JOINTS}
    args.update(kwargs)
    with pytest.raises(ConfigError):
        RobotModel(**args)


def test_panda_unknown_frame_raises() -> None:
    """A frame that is not in the Panda URDF raises ConfigError, not a Pinocchio error."""
    with pytest.raises(ConfigError):
        RobotModel(panda_urdf(), 'RBall', PANDA_JOINTS)


def test_subset_of_joints_locks_the_rest() -> None:
    """Keeping 5 COMAN+ joints locks the wrist at zero: J equals those columns of the full J."""
    full = RobotModel(urdf_path(), 'RBall', COMAN_JOINTS)
    part = RobotModel(urdf_path(), 'RBall', COMAN_JOINTS[:5])
    rng = np.random.default_rng(15)
    for _ in range(10):
        q = rng.uniform(full.limits.lower, full.limits.upper)
        q[5:] = 0.0
        v = rng.uniform(-1.0, 1.0, 7)
        v[5:] = 0.0
        s_full, s_part = filled(full, q, v), filled(part, q[:5], v[:5])
        np.testing.assert_allclose(s_part.J, s_full.J[:, :5], rtol=0.0, atol=1e-14)
        np.testing.assert_allclose(s_part.A, s_full.A[:5, :5], rtol=0.0, atol=1e-13)
        np.testing.assert_allclose(s_part.jdot_qdot, s_full.jdot_qdot, rtol=0.0, atol=1e-13)


def test_forward_dynamics_inverts_rnea(arm: RobotModel) -> None:
    """forward_dynamics (ABA) satisfies A q̈ + b + g = τ with the state's A and h."""
    rng = np.random.default_rng(16)
    for q, v in random_states(arm, N_STATES, seed=16):
        state = filled(arm, q, v)
        tau = rng.uniform(-10.0, 10.0, arm.nv)
        q_dd = arm.forward_dynamics(q, v, tau)
        residual = state.A @ q_dd + state.h - tau
        assert np.abs(residual).max() < 1e-10 * max(1.0, float(np.abs(tau - state.h).max()))


def test_quaternion_is_scipys_and_keeps_no_memory() -> None:
    """quaternion_xyzw equals SciPy's quaternion of the matrix (up to the sign, fixed by
    w ≥ 0) for 2000 random rotations and for the four branch cases (180° about x, y, z, and
    the identity), to 1e-12; 100 000 calls leave the resident memory within 1 MB (the
    Pinocchio 4.0 quaternion it replaces kept ~7 MB)."""
    import psutil
    from scipy.spatial.transform import Rotation

    from uosc_ros.model import quaternion_xyzw

    special = [np.diag([1.0, -1.0, -1.0]), np.diag([-1.0, 1.0, -1.0]),
               np.diag([-1.0, -1.0, 1.0]), np.eye(3)]  # fmt: skip
    rotations = list(Rotation.random(2000, random_state=4).as_matrix()) + special
    for r in rotations:
        q = quaternion_xyzw(r)
        ref = Rotation.from_matrix(r).as_quat()
        ref = -ref if ref[3] < 0.0 or (ref[3] == 0.0 and np.dot(ref, q) < 0.0) else ref
        np.testing.assert_allclose(q, ref, atol=1e-12)
        assert q[3] >= 0.0
    proc = psutil.Process()
    r = rotations[0]
    for _ in range(1000):
        quaternion_xyzw(r)
    before = proc.memory_info().rss
    for _ in range(100_000):
        quaternion_xyzw(r)
    assert proc.memory_info().rss - before < 2**20
