"""A pose task on some of its rows (``task.rows``, :mod:`uosc_ros.core.task_rows`) against
independent computations: every law on the selected rows equals its specification on the
rows of the Jacobian Pinocchio computes here (eq. 11 and 16 in plain NumPy, the dynamics
QP's normal equations, the paper's QP at its unconstrained optimum), the hand's
acceleration under the torque (ABA) is the published prediction on all six rows, and on
the pybullet arm a masked row is left free while the others reach the goal."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from test_pose_task import (
    REGULAR,
    dynamics_qp_optimum,
    frame_jacobian_and_drift,
    hand_acceleration,
    interior_states,
    joint_dynamics,
    pose_core,
    random_rotations,
)

from uosc_ros.config import load_controller_config
from uosc_ros.config.choices import row_indices
from uosc_ros.core.controller import ControllerCore
from uosc_ros.dynamics_qp.solver import DynamicsQpSolution
from uosc_ros.errors import ConfigError
from uosc_ros.osc.spec import ExplicitTerms, osc_torque
from uosc_ros.task_qp.solver import TaskQpSolution
from uosc_ros.task_space import angle_between
from uosc_ros.types import TaskTarget, TickStatus

NAMES = ('x', 'y', 'z', 'rx', 'ry', 'rz')
MASKS = (('x', 'y', 'z', 'rx', 'ry'), ('x', 'y', 'rz'), ('y', 'z', 'rx', 'ry', 'rz'))


def eq11_six_rows(core: ControllerCore, q: np.ndarray, v: np.ndarray, target: TaskTarget,
                  J: np.ndarray) -> np.ndarray:  # fmt: skip
    """Eq. 11 on all six rows, from SciPy's rotation vector and Pinocchio's J here."""
    osc, task = core.config.osc, core.config.task
    placement = core.model.ee_placement(q)
    twist = J @ v
    e_o = Rotation.from_matrix(target.rotation @ placement.rotation.T).as_rotvec()
    return (
        np.r_[
            osc.kp * (target.x - placement.translation) + osc.kv * (target.xd[:3] - twist[:3]),
            task.kp_orientation * e_o + task.kv_orientation * (target.xd[3:] - twist[3:]),
        ]
        + target.xdd
    )


def cases(core: ControllerCore, seed: int, count: int, spread: float) -> Any:
    """Random interior states and pose targets near the hand (spread [m], 10 × it [rad])."""
    rng = np.random.default_rng(seed)
    for (q, v), turn in zip(interior_states(core.model, rng, count),
                            random_rotations(rng, count, 10 * spread), strict=True):  # fmt: skip
        placement = core.model.ee_placement(q)
        yield q, 0.2 * v, TaskTarget(
            placement.translation + rng.uniform(-spread, spread, 3),
            rng.uniform(-0.1, 0.1, 6), rng.uniform(-0.5, 0.5, 6), turn @ placement.rotation,
        )  # fmt: skip


@pytest.mark.parametrize('rows', MASKS, ids='-'.join)
def test_eq16_on_the_selected_rows_is_the_specification(rows: tuple[str, ...]) -> None:
    """``osc`` with ``task.rows``: Γ is eq. 16 of the NumPy specification on the rows of
    Pinocchio's 6-row Jacobian (1e-8 relative), ẍ* is eq. 11 on those rows and 0 on the
    others, and under Γ (ABA) the selected rows accelerate as ẍ* + J̇q̇ exactly; the
    published prediction is the ABA acceleration on all six rows, and eq. 25's terms are 0
    outside the task."""
    core = pose_core('coman', 'osc', task={'rows': list(rows)},
                     torque_lower=[-1e4] * 7, torque_upper=[1e4] * 7)  # fmt: skip
    idx = [NAMES.index(r) for r in rows]
    out_idx = [i for i in range(6) if i not in idx]
    model, osc = core.model, core.config.osc
    checked = 0
    for q, v, target in cases(core, 11, 12, 0.05):
        core.posture = q.copy()
        out = core.step(q, v, target)
        assert out.status is TickStatus.OK and out.solution.x_dd.shape == (len(idx),)
        J, jdot_qdot = frame_jacobian_and_drift(model, q, v)
        want = eq11_six_rows(core, q, v, target, J)
        np.testing.assert_allclose(out.x_dd_ref[idx], want[idx], rtol=1e-10, atol=1e-9)
        assert not out.x_dd_ref[out_idx].any()
        A, h = joint_dynamics(model, q, v)
        terms = ExplicitTerms.of(A, J[idx], np.zeros(model.nv, dtype=bool))
        if terms.lambda_condition > REGULAR:
            continue
        checked += 1
        tau = osc_torque(terms, A, h, want[idx], -osc.kvj * v)
        np.testing.assert_allclose(out.tau, tau, rtol=1e-8, atol=1e-8 * np.abs(tau).max())
        measured = hand_acceleration(model, q, v, out.tau)
        scale = 1.0 + np.abs(want).max() + np.abs(measured).max()
        np.testing.assert_allclose(measured[idx], want[idx] + jdot_qdot[idx], atol=1e-7 * scale)
        d = out.decomposition
        np.testing.assert_allclose(d.x_dd_predicted, measured, rtol=0, atol=1e-7 * scale)
        np.testing.assert_allclose(d.jdot_qdot, jdot_qdot, rtol=0, atol=1e-9 * scale)
        for term in (d.x_a, d.x_u1, d.x_u2):
            assert not term[out_idx].any()
    assert checked >= 8


@pytest.mark.parametrize('rows', MASKS, ids='-'.join)
def test_dynamics_qp_on_the_selected_rows_solves_its_normal_equations(
    rows: tuple[str, ...],
) -> None:
    """``dynamics_qp`` with ``task.rows``, no limit near: q̈ solves (J_sᵀ H_s J_s + (w_p +
    w_r) I) q̈ = J_sᵀ H_s (ẍ*_s − J̇q̇_s) + w_p q̈₀ on the selected rows s of Pinocchio's J
    and of diag(task_weight, orientation_weight) (1e-7 relative)."""
    core = pose_core('coman', 'dynamics_qp', task={'rows': list(rows)},
                     dynamics_qp={'orientation_weight': [5.0, 6.0, 7.0]})  # fmt: skip
    idx = [NAMES.index(r) for r in rows]
    cfg = core.config.dynamics_qp
    checked = 0
    for q, v, target in cases(core, 12, 12, 0.01):
        core.posture = q.copy()
        out = core.step(q, v, target)
        sol = out.solution
        assert isinstance(sol, DynamicsQpSolution) and sol.found
        if sol.active_torque.any() or sol.active_position.any() or sol.active_velocity.any():
            continue
        checked += 1
        J, jdot_qdot = frame_jacobian_and_drift(core.model, q, v)
        weights = np.r_[cfg.task_weight, cfg.orientation_weight][idx]
        want = eq11_six_rows(core, q, v, target, J)[idx]
        q_dd = dynamics_qp_optimum(cfg, J[idx], weights, want, jdot_qdot[idx],
                                   -core.config.osc.kvj * v)  # fmt: skip
        np.testing.assert_allclose(sol.q_dd, q_dd, rtol=0, atol=1e-7 * (1 + np.abs(q_dd).max()))
    assert checked >= 6


def test_paper_qp_on_the_selected_rows_is_its_unconstrained_optimum() -> None:
    """``qp`` with ``task.rows`` and limits far away: ẍ′ = ẍ* − J̇q̇ on the selected rows
    (every joint actuated, M_a = I, M_u = 0: eq. 28's minimum is zero), sized by the rows;
    Γ = T ẍ′ + τ₀ of the specification on those rows of Pinocchio's J."""
    rows = ('x', 'y', 'z', 'ry')
    core = pose_core('coman', 'qp', task={'rows': list(rows)},
                     torque_lower=[-1e4] * 7, torque_upper=[1e4] * 7)  # fmt: skip
    idx = [NAMES.index(r) for r in rows]
    for q, v, target in cases(core, 13, 8, 0.02):
        core.posture = q.copy()
        out = core.step(q, v, target)
        sol = out.solution
        assert isinstance(sol, TaskQpSolution) and sol.found and sol.x_dd.shape == (4,)
        J, jdot_qdot = frame_jacobian_and_drift(core.model, q, v)
        A, h = joint_dynamics(core.model, q, v)
        terms = ExplicitTerms.of(A, J[idx], np.zeros(7, dtype=bool))
        want = eq11_six_rows(core, q, v, target, J)[idx]
        scale = 1.0 + np.abs(want).max()
        np.testing.assert_allclose(sol.x_dd, want - jdot_qdot[idx], atol=1e-8 * scale)
        tau0 = terms.S.T @ (terms.null_t @ terms.sbar_t @ A @ (-core.config.osc.kvj * v)
                            + terms.sbar_t @ h)  # fmt: skip
        tau = terms.S.T @ terms.jhat_pinv @ terms.lam @ sol.x_dd + tau0
        np.testing.assert_allclose(out.tau, tau, rtol=1e-7, atol=1e-7 * np.abs(tau).max())


@pytest.mark.parametrize('mode', ['osc', 'dynamics_qp'])
def test_a_masked_rotation_is_left_free_on_the_physics_engine(mode: str) -> None:
    """Keep-upright (rows x y z rx ry: the rotation about the world vertical free), on the
    pybullet arm: a goal 3 cm away, tilted 12° and turned 30° about the vertical, is
    reached in position (≤ 5 mm) and in tilt — each hand axis's vertical component as the
    goal's (≤ 0.01, about 0.6°) — while the turn about the vertical is not made (≥ 20°
    left); the full pose task on the same goal makes it (≤ 2°)."""
    from uosc_ros.emulator.arm import ArmEmulator
    from uosc_ros.emulator.config import EmulatorConfig

    q0 = (0.2, -0.3, 0.1, -1.2, 0.1, 0.2, 0.0)
    ends = {}
    for rows in (['x', 'y', 'z', 'rx', 'ry'], []):
        core = pose_core('coman', mode, task={'rows': rows})
        placement = core.model.ee_placement(np.array(q0))
        turn = Rotation.from_rotvec([0.0, 0.0, np.radians(30.0)]).as_matrix()
        tilt = Rotation.from_rotvec([np.radians(12.0), 0.0, 0.0]).as_matrix()
        target = TaskTarget(placement.translation + [0.02, -0.02, 0.01],
                            rotation=turn @ tilt @ placement.rotation)  # fmt: skip
        with ArmEmulator(EmulatorConfig(initial_q=q0)) as emu:
            m = emu.measure()
            for _ in range(3000):
                out = core.step(m.q, m.v, target, stamp=m.time)
                assert np.isfinite(out.tau).all()
                emu.set_command(out.tau)
                m = emu.step()
            x, rotation = emu.ee_pose()
        assert np.linalg.norm(x - target.x) <= 5e-3
        ends[bool(rows)] = (rotation, target.rotation)
    rotation, goal = ends[True]
    assert np.abs(rotation[2] - goal[2]).max() <= 0.01  # tilt reached
    assert np.degrees(angle_between(rotation, goal)) >= 20.0  # the free turn not made
    assert np.degrees(angle_between(*ends[False])) <= 2.0


def test_task_rows_are_checked_and_weighted_per_row() -> None:
    """Unknown, repeated or position-space rows are refused; the QPs' weights and the box
    of eq. 31 are those of the selected rows; the rollouts' position task drops the rows;
    a failure runs the three position rows."""
    for bad, match in ((['x', 'yaw'], 'unknown'), (['x', 'x'], 'repeats')):
        with pytest.raises(ConfigError, match=match):
            load_controller_config(task={'space': 'pose', 'rows': bad})
    with pytest.raises(ConfigError, match='task.space'):
        load_controller_config(task={'rows': ['x', 'y']})
    with pytest.raises(ConfigError, match='distinct'):
        row_indices((0, 6))
    config = load_controller_config(
        task={'space': 'pose', 'rows': ['rz', 'x', 'ry']},
        task_qp={'h_orientation': [2.0, 3.0, 4.0], 'angular_bound': 7.0},
        dynamics_qp={'orientation_weight': [5.0, 6.0, 7.0]},
    )
    assert config.task.indices == (0, 4, 5) and config.task.masked
    h_a, h_u = config.task_qp.weights(config.task.indices)
    np.testing.assert_array_equal(h_a, [config.task_qp.h_a[0], 3.0, 4.0])
    np.testing.assert_array_equal(h_u, [config.task_qp.h_u[0], 3.0, 4.0])
    lower, upper = config.task_qp.box(config.task.indices)
    np.testing.assert_array_equal(upper, [config.task_qp.x_dd_upper[0], 7.0, 7.0])
    np.testing.assert_array_equal(lower, [config.task_qp.x_dd_lower[0], -7.0, -7.0])
    np.testing.assert_array_equal(config.dynamics_qp.weights(config.task.indices),
                                  [config.dynamics_qp.task_weight[0], 6.0, 7.0])  # fmt: skip
    assert config.position_task().task.rows == ()
    core = ControllerCore(config)
    q, v = np.array([0.3, -0.3, 0.2, -1.0, 0.2, 0.3, 0.1]), np.zeros(7)
    core.update_state(q, v)
    core.set_fault_mask(np.eye(7)[3])
    out = core.step(q, v, TaskTarget(core.state.x + 0.01, rotation=core.state.rotation))
    assert out.x_dd_ref.shape == (3,) and out.decomposition.x_a.shape == (3,)
