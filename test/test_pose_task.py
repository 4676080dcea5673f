"""The pose task (``task.space: pose``, :mod:`uosc_ros.task_space`) against independent
computations: the log-map error against SciPy's rotations and finite differences, eq. 11 /
16 / 25 with six rows against the plain NumPy specification on Jacobians Pinocchio computes
here, the closed loop of every law against Pinocchio's forward dynamics (ABA), the two QPs
against their normal equations and an independent solve (clarabel), the failure's switch
to the position rows, and the regulation to a rotated goal on the pybullet arm."""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np
import pinocchio as pin
import pytest
import qpsolvers
from scipy.spatial.transform import Rotation

from uosc_ros.config import load_controller_config
from uosc_ros.core.controller import ControllerCore
from uosc_ros.dynamics_qp.solver import DynamicsQpSolution
from uosc_ros.errors import ConfigError, MalformedInputError
from uosc_ros.experiments.robots import robot_description
from uosc_ros.model import RobotModel
from uosc_ros.osc.spec import ExplicitTerms, osc_torque
from uosc_ros.task_qp.solver import TaskQpSolution
from uosc_ros.task_space import angle_between, orientation_error
from uosc_ros.types import TaskTarget, TickStatus

LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
ARMS = ('coman', 'panda')
REGULAR = 1e5  # condition of J A⁻¹ Jᵀ below which Λ is not damped (1 / rcond = 1e6)


def pose_core(arm: str, mode: str, **overrides: Any) -> ControllerCore:
    """A core of ``arm`` in ``mode`` with the pose task (the packaged defaults otherwise)."""
    description = robot_description(arm)
    task = {'space': 'pose', **overrides.pop('task', {})}
    config = load_controller_config(
        mode=mode, task=task, **description.controller_overrides(), **overrides
    )
    return ControllerCore(config)


def random_rotations(rng: np.random.Generator, count: int, max_angle: float) -> list[np.ndarray]:
    axes = rng.normal(size=(count, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    angles = rng.uniform(0.0, max_angle, count)
    return [Rotation.from_rotvec(a * u).as_matrix() for a, u in zip(angles, axes, strict=True)]


def interior_states(
    model: RobotModel, rng: np.random.Generator, count: int
) -> list[tuple[np.ndarray, np.ndarray]]:
    lo, up = model.limits.lower, model.limits.upper
    lo, up = lo + 0.15 * (up - lo), up - 0.15 * (up - lo)
    return [(rng.uniform(lo, up), rng.uniform(-0.5, 0.5, model.nv)) for _ in range(count)]


def frame_jacobian_and_drift(
    model: RobotModel, q: np.ndarray, v: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """J (6, k) and J̇q̇ (6,) of the hand in LOCAL_WORLD_ALIGNED, from Pinocchio here."""
    m, d = model.model, model.model.createData()
    J = pin.computeFrameJacobian(m, d, q, model.ee_frame_id, LWA)
    pin.forwardKinematics(m, d, q, v, np.zeros(model.nv))
    pin.updateFramePlacements(m, d)
    acc = pin.getFrameClassicalAcceleration(m, d, model.ee_frame_id, LWA)
    return np.array(J), np.r_[acc.linear, acc.angular]


def joint_dynamics(model: RobotModel, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, ...]:
    """A (CRBA, symmetrised) and b + g (RNEA at q̈ = 0), from Pinocchio here."""
    data = model.model.createData()
    A = pin.crba(model.model, data, q)
    return np.triu(A) + np.triu(A, 1).T, pin.rnea(model.model, data, q, v, np.zeros(model.nv))


def dynamics_qp_optimum(
    cfg: Any, J: np.ndarray, weights: np.ndarray, x_dd_ref: np.ndarray,
    jdot_qdot: np.ndarray, q_dd0: np.ndarray,
) -> np.ndarray:  # fmt: skip
    """q̈ of the dynamics QP where no limit is active, from its normal equations
    (JᵀHJ + (w_p + w_r)I) q̈ = JᵀH(ẍ* − J̇q̇) + w_p q̈₀, H = diag(weights)."""
    H = np.diag(weights)
    lhs = J.T @ H @ J + (cfg.posture_weight + cfg.regularisation) * np.eye(J.shape[1])
    return np.linalg.solve(lhs, J.T @ H @ (x_dd_ref - jdot_qdot) + cfg.posture_weight * q_dd0)


def hand_acceleration(model: RobotModel, q: np.ndarray, v: np.ndarray, tau: np.ndarray):
    """(a, α) of the hand under torque τ: ABA, then the frame's classical acceleration."""
    m, d = model.model, model.model.createData()
    a = pin.aba(m, d, q, v, tau)
    pin.forwardKinematics(m, d, q, v, a)
    pin.updateFramePlacements(m, d)
    acc = pin.getFrameClassicalAcceleration(m, d, model.ee_frame_id, LWA)
    return np.r_[acc.linear, acc.angular]


# -- the error --------------------------------------------------------------------------


def test_orientation_error_is_the_world_rotation_vector_to_the_goal() -> None:
    """e_o = log₃(R_d Rᵀ) is the rotation vector (SciPy's, independent of Pinocchio) that
    turns R into R_d when applied in the world frame: exp(e_o) R = R_d, |e_o| the angle
    between them, for random pairs up to 179°."""
    rng = np.random.default_rng(3)
    starts = random_rotations(rng, 50, np.pi)
    goals = random_rotations(rng, 50, np.radians(179.0))
    for r, turn in zip(starts, goals, strict=True):
        r_des = turn @ r
        e = orientation_error(r, r_des)
        expected = Rotation.from_matrix(r_des @ r.T).as_rotvec()
        np.testing.assert_allclose(e, expected, atol=1e-9)
        np.testing.assert_allclose(Rotation.from_rotvec(e).as_matrix() @ r, r_des, atol=1e-9)
        assert angle_between(r, r_des) == pytest.approx(Rotation.from_matrix(turn).magnitude())


def test_orientation_error_rate_is_the_angular_velocity_error() -> None:
    """Along R(t) = exp([ω]t) R₀ (ω in the world frame) with R_d fixed, the central finite
    difference of e_o(t) is −ω up to the log map's first-order term: |ė_o + ω| ≤
    0.55 |e_o| |ω| for |e_o| ≤ 0.2 rad (the exact derivative is −J_l⁻¹(e_o) ω, J_l⁻¹ = I −
    ½[e_o]× + O(|e_o|²)). A sign or frame error (ė = +ω, or ω in the hand frame) fails."""
    rng = np.random.default_rng(4)
    h = 1e-6
    for r0, offset in zip(random_rotations(rng, 40, np.pi), random_rotations(rng, 40, 0.2),
                          strict=True):  # fmt: skip
        r_des = offset @ r0
        omega = rng.normal(size=3)
        e0 = orientation_error(r0, r_des)
        plus = orientation_error(Rotation.from_rotvec(omega * h).as_matrix() @ r0, r_des)
        minus = orientation_error(Rotation.from_rotvec(-omega * h).as_matrix() @ r0, r_des)
        rate = (plus - minus) / (2 * h)
        bound = 0.55 * np.linalg.norm(e0) * np.linalg.norm(omega) + 1e-6
        assert np.linalg.norm(rate + omega) <= bound


def test_target_rotation_is_checked() -> None:
    """A target orientation must be a finite rotation matrix; 6-entry ẋ_d, ẍ_d are taken."""
    with pytest.raises(MalformedInputError, match='rotation matrix'):
        TaskTarget(np.zeros(3), rotation=np.diag([1.0, 1.0, -1.0]))
    with pytest.raises(MalformedInputError, match='finite'):
        TaskTarget(np.zeros(3), rotation=np.full((3, 3), np.nan))
    with pytest.raises(MalformedInputError, match='3 or 6'):
        TaskTarget(np.zeros(3), xd=np.zeros(4))
    assert TaskTarget(np.zeros(3), np.zeros(6), np.zeros(6), np.eye(3)).xd.shape == (6,)


# -- every law, one tick, all joints actuated ---------------------------------------------


@pytest.mark.parametrize('arm', ARMS)
def test_eq16_with_six_rows_is_the_specification_and_tracks_exactly(arm: str) -> None:
    """``osc`` in pose: ẍ* is eq. 11 on (x_d − x, e_o) with the orientation gains (e_o from
    SciPy), Γ is eq. 16 of the plain NumPy specification on the 6-row Jacobian Pinocchio
    computes here (1e-8 relative; states where J A⁻¹ Jᵀ is conditioned better than 1e5, so
    that no inverse is damped), and — all joints actuated, 6 rows ≤ k — the arm's hand
    acceleration under Γ (ABA, then the frame's classical acceleration) is ẍ* + J̇q̇ on all
    six rows (eq. 25 with ẍ_a = ẍ*, ẍ_u1 = ẍ_u2 = 0; eq. 16 has no −ΛJ̇q̇ term), which the
    published prediction and the eq. 25 sum both equal."""
    core = pose_core(arm, 'osc', task={'kp_orientation': 225.0, 'kv_orientation': 30.0},
                     torque_lower=[-1e4] * 7, torque_upper=[1e4] * 7)  # fmt: skip
    model = core.model
    osc, task = core.config.osc, core.config.task
    rng = np.random.default_rng(5)
    checked = 0
    for (q, v), turn in zip(interior_states(model, rng, 12), random_rotations(rng, 12, 0.5),
                            strict=True):  # fmt: skip
        core.posture = q.copy()
        J, jdot_qdot = frame_jacobian_and_drift(model, q, v)
        placement = model.ee_placement(q)
        target = TaskTarget(placement.translation + rng.uniform(-0.05, 0.05, 3),
                            rng.uniform(-0.2, 0.2, 6), rng.uniform(-1, 1, 6),
                            turn @ placement.rotation)  # fmt: skip
        out = core.step(q, v, target)
        assert out.status is TickStatus.OK and out.x_dd_ref.shape == (6,)
        twist = J @ v
        e_o = Rotation.from_matrix(target.rotation @ placement.rotation.T).as_rotvec()
        want = (
            np.r_[
                osc.kp * (target.x - placement.translation) + osc.kv * (target.xd[:3] - twist[:3]),
                task.kp_orientation * e_o + task.kv_orientation * (target.xd[3:] - twist[3:]),
            ]
            + target.xdd
        )
        np.testing.assert_allclose(out.x_dd_ref, want, rtol=1e-10, atol=1e-9)
        A, h = joint_dynamics(model, q, v)
        terms = ExplicitTerms.of(A, J, np.zeros(model.nv, dtype=bool))
        if terms.lambda_condition > REGULAR:  # damped Λ: eq. 25's J̄ is not J's inverse
            continue
        checked += 1
        q_dd_null = -osc.kvj * v + osc.kpj * (q - q)
        tau = osc_torque(terms, A, h, want, q_dd_null)
        np.testing.assert_allclose(out.tau, tau, rtol=1e-8, atol=1e-8 * np.abs(tau).max())
        measured = hand_acceleration(model, q, v, out.tau)
        scale = 1.0 + np.abs(want).max()
        np.testing.assert_allclose(measured, want + jdot_qdot, rtol=0, atol=1e-7 * scale)
        d = out.decomposition
        np.testing.assert_allclose(d.x_dd_predicted, measured, rtol=0, atol=1e-7 * scale)
        np.testing.assert_allclose(d.x_dd_eq25, measured, rtol=0, atol=1e-7 * scale)
        np.testing.assert_allclose(d.x_a, want, rtol=0, atol=1e-7 * scale)
        assert np.abs(d.x_u1).max() < 1e-9 * scale and np.abs(d.x_u2).max() < 1e-7 * scale
    assert checked >= 8


def _clarabel(P: np.ndarray, q: np.ndarray, G: np.ndarray, h: np.ndarray) -> np.ndarray:
    with warnings.catch_warnings():
        warnings.simplefilter('ignore')  # clarabel prefers sparse matrices; these are tiny
        x = qpsolvers.solve_qp(P, q, G, h, solver='clarabel', tol_gap_abs=1e-10,
                               tol_gap_rel=1e-10, tol_feas=1e-10)  # fmt: skip
    assert x is not None
    return np.asarray(x)


@pytest.mark.parametrize('arm', ARMS)
def test_paper_qp_with_six_rows_is_the_independent_optimum(arm: str) -> None:
    """``qp`` in pose with torque limits tight enough to bind: ẍ′ is the optimum of eq.
    28–31 built here from the specification's terms (M_a = J SᵀS J̄ = I, M_u = 0 with every
    joint actuated; weights (h_a, h_orientation); the box with ``angular_bound`` on the
    orientation rows; Γ = T ẍ′ + τ₀ in the limits) and solved by clarabel, to 1e-5; its
    torque is eq. 29 at that ẍ′. Without binding limits it is ẍ* itself."""
    core = pose_core(arm, 'qp', task_qp={'h_orientation': [2.0, 3.0, 4.0],
                                          'angular_bound': 60.0})  # fmt: skip
    model = core.model
    cfg = core.config.task_qp
    rng = np.random.default_rng(6)
    bound = 0
    for q, v in interior_states(model, rng, 12):
        core.posture = q.copy()
        placement = model.ee_placement(q)
        turn = Rotation.from_rotvec(rng.uniform(-0.6, 0.6, 3)).as_matrix()
        target = TaskTarget(placement.translation + rng.uniform(-0.2, 0.2, 3),
                            rotation=turn @ placement.rotation)  # fmt: skip
        out = core.step(q, v, target)
        sol = out.solution
        assert isinstance(sol, TaskQpSolution) and sol.found and sol.x_dd.shape == (6,)
        J, jdot_qdot = frame_jacobian_and_drift(model, q, v)
        A, h = joint_dynamics(model, q, v)
        terms = ExplicitTerms.of(A, J, np.zeros(model.nv, dtype=bool))
        task_map = terms.S.T @ terms.jhat_pinv @ terms.lam  # T of eq. 29
        tau0 = terms.S.T @ (terms.null_t @ terms.sbar_t @ A @ (-core.config.osc.kvj * v)
                            + terms.sbar_t @ h)  # fmt: skip
        h_a = np.r_[cfg.h_a, cfg.h_orientation]
        r_a = out.x_dd_ref - jdot_qdot
        m_a = J @ terms.jbar_t.T  # I, every joint actuated
        P = m_a.T @ np.diag(h_a) @ m_a
        qv = -m_a.T @ np.diag(h_a) @ r_a
        box = np.r_[cfg.x_dd_upper, [cfg.angular_bound] * 3]
        G = np.vstack([task_map, -task_map, np.eye(6), -np.eye(6)])
        hv = np.r_[core.torque_upper - tau0, tau0 - core.torque_lower, box,
                   np.r_[-np.array(cfg.x_dd_lower), [cfg.angular_bound] * 3]]  # fmt: skip
        x = _clarabel(P, qv, G, hv)
        scale = 1.0 + np.abs(x).max()
        np.testing.assert_allclose(sol.x_dd, x, rtol=0, atol=1e-5 * scale)
        raw = task_map @ sol.x_dd + tau0
        np.testing.assert_allclose(out.tau, np.clip(raw, core.torque_lower, core.torque_upper),
                                   atol=1e-6 * (1 + np.abs(raw).max()))  # fmt: skip
        binding = sol.active_torque.any() or sol.active_bounds.any()
        bound += binding
        if not binding:
            np.testing.assert_allclose(sol.x_dd, r_a, atol=1e-8 * scale)
    assert bound > 0  # the limits bound somewhere: the constrained optimum was checked


@pytest.mark.parametrize('arm', ARMS)
def test_dynamics_qp_with_six_rows_solves_its_normal_equations(arm: str) -> None:
    """``dynamics_qp`` in pose, every joint actuated, no limit near: q̈ solves the normal
    equations (JᵀHJ + (w_p + w_r)I) q̈ = JᵀH(ẍ* − J̇q̇) + w_p q̈₀ with J, J̇q̇ from Pinocchio
    here and H = diag(task_weight, orientation_weight) (1e-7 relative); Γ = A q̈ + b + g;
    the hand's acceleration under Γ (ABA) is the published prediction."""
    core = pose_core(arm, 'dynamics_qp', dynamics_qp={'orientation_weight': [5.0, 6.0, 7.0]})
    model = core.model
    cfg = core.config.dynamics_qp
    rng = np.random.default_rng(7)
    checked = 0
    for q, v in interior_states(model, rng, 12):
        v = 0.1 * v
        core.posture = q.copy()
        placement = model.ee_placement(q)
        turn = Rotation.from_rotvec(rng.uniform(-0.05, 0.05, 3)).as_matrix()
        target = TaskTarget(placement.translation + rng.uniform(-0.01, 0.01, 3),
                            rotation=turn @ placement.rotation)  # fmt: skip
        out = core.step(q, v, target)
        sol = out.solution
        assert isinstance(sol, DynamicsQpSolution) and sol.found
        if sol.active_torque.any() or sol.active_position.any() or sol.active_velocity.any():
            continue
        checked += 1
        J, jdot_qdot = frame_jacobian_and_drift(model, q, v)
        weights = np.r_[cfg.task_weight, cfg.orientation_weight]
        q_dd = dynamics_qp_optimum(cfg, J, weights, out.x_dd_ref, jdot_qdot,
                                   -core.config.osc.kvj * v)  # fmt: skip
        np.testing.assert_allclose(sol.q_dd, q_dd, rtol=0, atol=1e-7 * (1 + np.abs(q_dd).max()))
        measured = hand_acceleration(model, q, v, out.tau)
        np.testing.assert_allclose(out.decomposition.x_dd_predicted, measured, atol=1e-8)
    assert checked >= 6


# -- failures -----------------------------------------------------------------------------


@pytest.mark.parametrize('mode', ['osc', 'qp', 'dynamics_qp'])
def test_a_failure_keeps_the_position_rows(mode: str) -> None:
    """With a failed joint the pose core runs the position task: the same torque, bit for
    bit, as a position core on the same state and mask; with two failed joints (five
    actuated < six rows) the position task is kept, not dropped; with five failed (two
    actuated < three rows) it is dropped."""
    pose = pose_core('coman', mode)
    position = ControllerCore(load_controller_config(mode=mode))
    q = np.array([0.3, -0.3, 0.2, -1.0, 0.2, 0.3, 0.1])
    v = np.full(7, 0.05)
    pose.update_state(q, v)
    x0, r0 = pose.state.x.copy(), pose.state.rotation.copy()
    target_pose = TaskTarget(
        x0 + 0.01, rotation=Rotation.from_rotvec([0, 0, 0.2]).as_matrix() @ r0
    )
    for failed in ([3], [0, 3], [0, 1, 2, 3, 4]):
        mask = np.zeros(7)
        mask[failed] = 1.0
        for core in (pose, position):
            core.set_fault_mask(mask)
        a = pose.step(q, v, target_pose)
        b = position.step(q, v, TaskTarget(x0 + 0.01))
        np.testing.assert_array_equal(a.tau, b.tau)
        assert a.x_dd_ref.shape == (3,) and a.status is b.status
        dropped = len(failed) > 4
        assert (a.status is TickStatus.TASK_DROPPED) is dropped


def test_pose_needs_a_pose_model() -> None:
    """A shared model whose task is the position cannot serve a pose configuration."""
    config = load_controller_config(task={'space': 'pose'})
    position_model = ControllerCore(load_controller_config()).model
    with pytest.raises(ConfigError, match='task rows'):
        ControllerCore(config, model=position_model)


# -- the closed loop on the pybullet arm --------------------------------------------------


@pytest.mark.parametrize('mode', ['osc', 'qp', 'dynamics_qp'])
def test_regulation_to_a_rotated_goal_on_the_physics_engine(mode: str) -> None:
    """Every law in pose, on the pybullet COMAN+ arm (its own dynamics): a goal 4 cm and 25°
    away is reached within 3 s, position ≤ 5 mm and orientation ≤ 2° (the angle of
    R_d R_measuredᵀ, R from pybullet's link frame)."""
    from uosc_ros.emulator.arm import ArmEmulator
    from uosc_ros.emulator.config import EmulatorConfig

    q0 = (0.2, -0.3, 0.1, -1.2, 0.1, 0.2, 0.0)
    core = pose_core('coman', mode)
    placement = core.model.ee_placement(np.array(q0))
    turn = Rotation.from_rotvec(np.radians(25.0) * np.array([0.6, -0.64, 0.48])).as_matrix()
    target = TaskTarget(placement.translation + [0.02, -0.03, 0.02],
                        rotation=turn @ placement.rotation)  # fmt: skip
    with ArmEmulator(EmulatorConfig(initial_q=q0)) as emu:
        m = emu.measure()
        for _ in range(3000):
            out = core.step(m.q, m.v, target, stamp=m.time)
            emu.set_command(out.tau)
            m = emu.step()
        x, rotation = emu.ee_pose()
    assert np.linalg.norm(x - target.x) <= 5e-3
    assert np.degrees(angle_between(rotation, target.rotation)) <= 2.0


def test_a_failure_reacts_as_in_the_position_task() -> None:
    """The default reaction (``dynamics_qp`` with the recovery, computed inline here) of a
    pose core after RElbj fails is the position core's, bit for bit, re-plans included: both
    cores are given
    the same measured states (a closed loop of the position core on the pybullet arm, the
    elbow failing at 0.2 s) and, from the failure on, send the same torque every tick; the
    rollouts of a pose configuration run the position task on the pose model."""
    from uosc_ros.emulator.arm import ArmEmulator
    from uosc_ros.emulator.config import EmulatorConfig
    from uosc_ros.reactions.plan_clock import FixedLatency
    from uosc_ros.reactions.recovery_policy import RecoveryPolicy
    from uosc_ros.reactions.sources import InlineRecovery

    def core(config: Any) -> ControllerCore:
        # Re-plans arrive 20 ms after their request: the wall clock's solve time would
        # make the two cores' re-plans land on different ticks.
        c = ControllerCore(config)
        c.set_reaction_source(InlineRecovery(RecoveryPolicy(config, c.model), None,
                                             clock=FixedLatency(0.02)))  # fmt: skip
        c.warm_up()
        return c

    q0 = (0.56, -0.2, 0.0, -1.0, 0.0, 0.0, 0.0)
    position = core(load_controller_config())
    pose = core(load_controller_config(task={'space': 'pose'}))
    assert pose.model.task_dim == 6 and pose.config.fault_plan.kind == 'recovery'
    x0 = position.model.ee_position(np.array(q0))
    mask = np.eye(7)[3]
    differences, ticks = 0, 0
    with ArmEmulator(EmulatorConfig(initial_q=q0)) as emu:
        m = emu.measure()
        for i in range(700):
            if i == 200:
                emu.fail_joint('RElbj')
                position.set_fault_mask(mask)
                pose.set_fault_mask(mask)
            a = position.step(m.q, m.v, TaskTarget(x0), stamp=m.time)
            b = pose.step(m.q, m.v, TaskTarget(x0), stamp=m.time)
            if i >= 200:
                ticks += 1
                differences += not np.array_equal(a.tau, b.tau)
                assert a.plan_active == b.plan_active
            emu.set_command(a.tau)
            m = emu.step()
    assert ticks == 500 and differences == 0
    assert position.reaction_status.tracking and position.reaction_status.refreshed > 0
