"""Tests of the dynamics QP (uosc_ros.dynamics_qp, ``mode: dynamics_qp``).

Independent references: Pinocchio's ABA for the acceleration a torque produces (the QP
never calls it), eq. 16 from ``UnderactuatedOsc``, other QP solvers, and the pybullet
emulator for the closed loop.
"""

from __future__ import annotations

import copy
from dataclasses import replace

import numpy as np
import pinocchio as pin
import pytest

from uosc_ros.config import ControllerConfig, DynamicsQpConfig, load_controller_config
from uosc_ros.config.parts import DAQP_MIN_WEIGHT
from uosc_ros.core.controller import ControllerCore
from uosc_ros.dynamics_qp.solver import (
    POSITION_MARGIN,
    SHORTCUT_RETRY,
    DynamicsQp,
    DynamicsQpSolution,
)
from uosc_ros.errors import ConfigError, MalformedInputError
from uosc_ros.model import RobotModel, RobotState
from uosc_ros.osc.spec import null_space_acceleration, task_reference
from uosc_ros.osc.terms import OscTerms, UnderactuatedOsc
from uosc_ros.qp.factory import make_backend
from uosc_ros.safe import SAFE_DAMPING, safe_torque
from uosc_ros.types import Actuation, SolveStatus, TaskTarget, TickStatus

Q0 = np.array([0.56, -0.2, 0.0, -1.0, 0.0, 0.0, 0.0])  # [rad] paper-notes' start posture
SHP = 0  # RShSag, the paper's failed shoulder pitch


@pytest.fixture(scope='module')
def config() -> ControllerConfig:
    return load_controller_config(mode='dynamics_qp')


@pytest.fixture(scope='module')
def model(config: ControllerConfig) -> RobotModel:
    return RobotModel(config.resolved_urdf(), config.ee_frame, list(config.joints))


@pytest.fixture(scope='module')
def osc(config: ControllerConfig) -> UnderactuatedOsc:
    return UnderactuatedOsc(config.osc.rcond)


def actuation(k: int, *failed: int) -> Actuation:
    mask = np.zeros(k)
    mask[list(failed)] = 1.0
    return Actuation.from_mask(mask, k)


CLARABEL_TIGHT: dict[str, object] = {'tol_gap_abs': 1e-11, 'tol_gap_rel': 1e-11, 'tol_feas': 1e-11}


def make_dqp(
    model: RobotModel,
    config: ControllerConfig,
    solver_options: dict[str, object] | None = None,
    **overrides: object,
) -> DynamicsQp:
    solver_options = dict(solver_options or {})
    solver_options.update(
        {
            key: overrides.pop(key)
            for key in list(overrides)
            if key in ('max_iter', 'eps_abs', 'equality_shortcut')
        }
    )
    cfg = replace(config.dynamics_qp, **overrides)  # type: ignore[arg-type]
    if cfg.solver == 'daqp':
        # DAQP (active set) is exact on its active rows: no accuracy setting; its cap is
        # on active-set changes.
        solver_options.pop('eps_abs', None)
        if 'max_iter' in solver_options:
            solver_options['iter_limit'] = solver_options.pop('max_iter')
    effort = model.limits.effort
    return DynamicsQp(cfg, model, -effort, effort, **solver_options)  # type: ignore[arg-type]


def state_at(model: RobotModel, q: np.ndarray, v: np.ndarray) -> RobotState:
    state = model.new_state()
    model.update(state, q, v)
    return state


def task_acceleration(model: RobotModel, state: RobotState, tau: np.ndarray) -> np.ndarray:
    """J q̈ + J̇q̇ with q̈ from Pinocchio's ABA (independent of the QP's algebra)."""
    return state.J @ model.forward_dynamics(state.q, state.v, tau) + state.jdot_qdot


def random_states(model: RobotModel, n: int, seed: int, speed: float = 0.3):
    """States well inside the position limits, moderate velocities [rad/s]."""
    rng = np.random.default_rng(seed)
    lo, hi = model.limits.lower, model.limits.upper
    mid, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
    for _ in range(n):
        q = mid + rng.uniform(-0.6, 0.6, model.nv) * half
        v = rng.normal(0.0, speed, model.nv)
        yield state_at(model, q, v), rng


def solve(
    dqp: DynamicsQp,
    osc: UnderactuatedOsc,
    state: RobotState,
    act: Actuation,
    x_dd_ref: np.ndarray,
    q_dd_null: np.ndarray | None = None,
) -> tuple[DynamicsQpSolution, OscTerms]:
    terms = osc.terms(state, act)
    if q_dd_null is None:
        q_dd_null = null_space_acceleration(0.0, 40.0, state.q, state.v, state.q)
    return dqp.solve(state, terms, x_dd_ref, q_dd_null), terms


# -- constraints --------------------------------------------------------------------------


@pytest.mark.parametrize('failed', [(SHP,), (SHP, 3), (1,)])
def test_unactuated_torque_is_exactly_zero(model, config, osc, failed):
    """Γ_i == 0.0 exactly on every failed joint, and A q̈ + b + g was already ~0 there."""
    dqp = make_dqp(model, config)
    act = actuation(model.nv, *failed)
    for state, rng in random_states(model, 15, seed=len(failed)):
        sol, _ = solve(dqp, osc, state, act, rng.normal(0.0, 5.0, 3))
        assert sol.found, sol.status
        assert np.all(sol.tau[list(failed)] == 0.0)
        # The equality held before zeroing (solver accuracy), here checked independently.
        raw = state.A @ sol.q_dd + state.h
        assert np.max(np.abs(raw[list(failed)])) < 1e-6
        assert sol.equality_residual == pytest.approx(np.max(np.abs(raw[list(failed)])), abs=1e-12)


def test_torque_limits_hold_for_large_references(model, config, osc):
    """Γ stays within the effort limits; the QP itself respects them (clip changes < 1e-6)."""
    dqp = make_dqp(model, config)
    effort = model.limits.effort
    any_active = False
    for act in (actuation(model.nv), actuation(model.nv, SHP)):
        for state, rng in random_states(model, 15, seed=3):
            sol, _ = solve(dqp, osc, state, act, rng.normal(0.0, 300.0, 3))
            assert sol.found, sol.status
            assert np.all(np.abs(sol.tau) <= effort)
            raw = state.A @ sol.q_dd + state.h
            raw[act.unactuated] = 0.0
            assert np.max(np.abs(raw - sol.tau)) < 1e-6 * (1.0 + np.max(effort))
            any_active |= bool(sol.active_torque.any())
    assert any_active, 'the references were meant to push some torque to its limit'


def test_prediction_is_the_forward_dynamics_of_the_torque(model, config, osc):
    """x_dd_predicted = J·aba(q, q̇, Γ) + J̇q̇ and q_dd = aba(q, q̇, Γ), whether or not a
    limit row is active (Γ = A q̈ + b + g; only a hard stop of the real arm breaks it)."""
    dqp = make_dqp(model, config)
    for act in (actuation(model.nv), actuation(model.nv, SHP)):
        for state, rng in random_states(model, 10, seed=4, speed=0.1):
            sol, _ = solve(dqp, osc, state, act, rng.normal(0.0, 2.0, 3))
            assert sol.found
            aba = model.forward_dynamics(state.q, state.v, sol.tau)
            np.testing.assert_allclose(
                sol.x_dd_predicted, state.J @ aba + state.jdot_qdot, rtol=0, atol=1e-9
            )
            np.testing.assert_allclose(sol.q_dd, aba, rtol=0, atol=1e-6)


# -- the task acceleration ------------------------------------------------------------------


@pytest.mark.parametrize(
    ('solver', 'smallest', 'bound'), [('proxsuite', 1e-10, 1e-6), ('daqp', 1e-8, 2e-5)]
)
def test_task_residual_vanishes_with_the_regularisation(
    model, config, osc, solver, smallest, bound
):
    """ShP failed: the task error of J·aba(Γ) + J̇q̇ − ẍ* falls monotonically as the
    regularisation and posture weights ε go 1e-2 → 1e-10 and ends below 1e-6 of ‖ẍ*‖, while
    eq. 16 on the same state misses ẍ* by exactly ẍ_u2 + J̇q̇ (the drift it leaves in).

    The error is the trade-off of the cost, ≈ 1e3·ε relative here (H_x = 1: measured
    0.75, 8.8e-2, 9.8e-4, 9.8e-6, 9.8e-8), so 1e-6 is passed at ε = 1e-10, not 1e-8.
    DAQP factorises the Hessian and refuses ε below 5e-10 (DAQP_MIN_WEIGHT): its sweep
    stops at 1e-8, where the error is ≈ 1e-5."""
    q = Q0 + np.array([0.0, 0.05, 0.1, 0.0, 0.1, 0.05, 0.0])
    v = np.array([0.3, -0.2, 0.1, 0.4, -0.3, 0.2, 0.1])
    state = state_at(model, q, v)
    act = actuation(model.nv, SHP)
    x_dd_ref = np.array([1.5, -2.0, 1.0])  # [m/s²]
    q_dd_null = null_space_acceleration(0.0, 40.0, q, v, q)
    scale = np.linalg.norm(x_dd_ref)
    errors = []
    for eps in [e for e in (1e-2, 1e-4, 1e-6, 1e-8, 1e-10) if e >= smallest]:
        dqp = make_dqp(
            model,
            config,
            regularisation=eps,
            posture_weight=eps,
            max_iter=1000,
            eps_abs=1e-11,
            solver=solver,
        )
        sol, terms = solve(dqp, osc, state, act, x_dd_ref, q_dd_null)
        assert sol.found and sol.slack_norm < 1e-9 and not sol.active_torque.any()
        errors.append(np.linalg.norm(task_acceleration(model, state, sol.tau) - x_dd_ref) / scale)
    # Monotone; from ε = 1e-4 on each step of 100 in ε divides the error by ~100 (≥ 50):
    # the cost's trade-off, no solver floor in the way; the last is below 1e-6.
    assert all(b < a for a, b in zip(errors, errors[1:], strict=False)), errors
    assert all(b < a / 50.0 for a, b in zip(errors[1:], errors[2:], strict=False)), errors
    assert errors[-1] < bound, errors
    # Eq. 16 on the same state: ẍ = ẍ* + ẍ_u2 + J̇q̇ (osc.py's convention).
    tau16 = osc.torque(terms, x_dd_ref, q_dd_null)
    error16 = task_acceleration(model, state, tau16) - x_dd_ref
    np.testing.assert_allclose(error16, terms.x_u2 + state.jdot_qdot, rtol=0, atol=1e-9)
    assert np.linalg.norm(error16) / scale > 1e3 * errors[-1]
    assert np.linalg.norm(error16) / scale > 0.05


def test_full_actuation_agrees_with_standard_osc(model, config, osc):
    """All joints actuated: eq. 16 gives ẍ = ẍ* + J̇q̇ (ẍ_u2 = 0), the dynamics QP ẍ = ẍ*;
    so the two differ by J̇q̇, and the QP fed ẍ* + J̇q̇ reproduces eq. 16's acceleration."""
    act = actuation(model.nv)
    dqp = make_dqp(
        model,
        config,
        regularisation=1e-10,
        posture_weight=1e-10,
        max_iter=1000,
        solver='proxsuite',  # weights below DAQP_MIN_WEIGHT
    )
    for state, rng in random_states(model, 5, seed=6, speed=0.5):
        assert np.linalg.norm(state.jdot_qdot) > 1e-2  # the comparison needs J̇q̇ ≠ 0
        x_dd_ref = rng.normal(0.0, 2.0, 3)
        q_dd_null = null_space_acceleration(0.0, 40.0, state.q, state.v, state.q)
        sol, terms = solve(dqp, osc, state, act, x_dd_ref, q_dd_null)
        x_osc = task_acceleration(model, state, osc.torque(terms, x_dd_ref, q_dd_null))
        x_dqp = task_acceleration(model, state, sol.tau)
        np.testing.assert_allclose(x_osc, x_dd_ref + state.jdot_qdot, rtol=0, atol=1e-9)
        np.testing.assert_allclose(x_dqp, x_dd_ref, rtol=0, atol=1e-6)
        np.testing.assert_allclose(x_osc - x_dqp, state.jdot_qdot, rtol=0, atol=1e-6)
        shifted, _ = solve(dqp, osc, state, act, x_dd_ref + state.jdot_qdot, q_dd_null)
        np.testing.assert_allclose(
            task_acceleration(model, state, shifted.tau), x_osc, rtol=0, atol=1e-6
        )


# -- infeasible and malformed situations ---------------------------------------------------------


def test_passive_joint_moving_into_its_stop(model, config, osc):
    """ShP failed at its upper stop and moving further: the hard-limit problem has no
    solution (checked with slacks fixed at 0), the QP still returns a finite torque within
    limits, zero on ShP, with slack on ShP's position row."""
    dqp = make_dqp(model, config)
    q = Q0.copy()
    q[SHP] = model.limits.upper[SHP] - 0.005
    v = np.zeros(model.nv)
    v[SHP] = 5.0  # [rad/s] into the stop
    state = state_at(model, q, v)
    act = actuation(model.nv, SHP)
    sol, _ = solve(dqp, osc, state, act, np.array([0.5, 0.5, 0.5]))
    assert sol.found, sol.status
    assert np.all(np.isfinite(sol.tau)) and sol.tau[SHP] == 0.0
    assert np.all(np.abs(sol.tau) <= model.limits.effort)
    k = model.nv
    assert sol.slack_norm > 10.0 and abs(sol.slack[SHP]) > 10.0  # s_p of ShP [rad/s²]
    assert sol.active_position[SHP]
    # The same constraints with every limit row hard (no slack) are infeasible.
    hard = dqp.slot(act).problem.copy()
    hard.soft = None
    assert not make_backend('clarabel', k, hard.n_eq, 3 * k).solve(hard).found


def test_huge_reference_gives_finite_limited_torque_with_slack(model, config, osc):
    """ẍ* of 10⁴ m/s²: finite torque inside the limits, zero on ShP, some limit row slack."""
    dqp = make_dqp(model, config)
    state = state_at(model, Q0, np.zeros(model.nv))
    act = actuation(model.nv, SHP)
    sol, _ = solve(dqp, osc, state, act, np.array([1e4, -1e4, 1e4]))
    assert sol.found, sol.status
    assert np.all(np.isfinite(sol.tau)) and sol.tau[SHP] == 0.0
    assert np.all(np.abs(sol.tau) <= model.limits.effort)
    assert sol.active_torque.any()
    assert sol.slack_norm > 0.0
    assert np.all(np.isfinite(sol.x_dd_predicted))


def test_large_slack_state_solves_within_the_iteration_cap(model, config, osc):
    """A state of the unrecoverable run (start (−0.5, −0.3, 0, −1.3, 0, 0, 0), ShP failed,
    arm thrown against several limits at 5 rad/s): proxsuite with its real-time cap solves
    it (with cost_scale = 1 it stalls at the cap, which is why the objective is scaled) and
    agrees with clarabel."""
    q = np.array([1.286, -0.054, 1.407, -2.325, -0.521, -0.835, -1.098])
    v = np.array([-5.17, 1.78, -4.68, -3.93, 1.99, 3.86, -2.37])
    state = state_at(model, q, v)
    act = actuation(model.nv, SHP)
    x_dd_ref = np.array([148.9, 11.7, -26.7])  # eq. 11 towards the start point [m/s²]
    sol, _ = solve(make_dqp(model, config), osc, state, act, x_dd_ref)
    clarabel = make_dqp(model, config, CLARABEL_TIGHT, solver='clarabel')
    ref, _ = solve(clarabel, osc, state, act, x_dd_ref)
    assert sol.found and ref.found, (sol.status, ref.status)
    assert sol.slack_norm > 1.0
    # The optimum is nearly flat along the failed joint's low-weight limit slack traded
    # against the others (cost 4.4e10, dominated by slack): the two solvers agree on the
    # cost to 1e-9 and on the torque to a few mN·m (on ~120 N·m).
    assert sol.cost == pytest.approx(ref.cost, rel=1e-9)
    np.testing.assert_allclose(sol.tau, ref.tau, rtol=1e-4, atol=1e-2)
    np.testing.assert_allclose(sol.slack, ref.slack, rtol=1e-4, atol=1e-2)


@pytest.mark.parametrize(
    ('overrides', 'message'),
    [
        ({'posture_weight': 0.4 * DAQP_MIN_WEIGHT, 'regularisation': 0.4 * DAQP_MIN_WEIGHT},
         'daqp'),  # DAQP cannot factorise P
        ({'task_weight': (1.0, 1.0)}, 'task_weight must have 3'),
        ({'task_weight': (1.0, 0.0, 1.0)}, 'task_weight must be positive'),
        ({'limit_horizon': 0.0}, 'horizon'),
        ({'velocity_horizon': 0.0}, 'horizon'),
        ({'braking_acceleration': 0.0}, 'braking_acceleration'),
        ({'slack_weight': 0.0}, 'slack weights'),
        ({'passive_limit_weight': 0.0}, 'slack weights'),
        ({'passive_speed_weight': 0.0}, 'slack weights'),
        ({'regularisation': -1e-6}, 'regularisation'),
        ({'posture_weight': -1e-6}, 'posture_weight'),
        ({'passive_speed_fraction': 1.5}, 'passive_speed_fraction'),
        ({'passive_speed_fraction': -0.1}, 'passive_speed_fraction'),
    ],
)  # fmt: skip
def test_bad_settings_are_config_errors(model, config, overrides, message):
    """Each setting the dynamics QP cannot work with fails when its configuration part is
    built (so a node refuses to start), with a message naming it, instead of falling back
    to the safe torque every tick."""
    with pytest.raises(ConfigError, match=message):
        replace(config.dynamics_qp, **overrides)
    with pytest.raises(ConfigError, match=message):
        DynamicsQpConfig(**overrides)


@pytest.mark.parametrize('where', ['x_dd_ref', 'q_dd_null', 'state'])
def test_nan_input_falls_back_to_the_safe_torque(model, config, osc, where):
    """NaN in ẍ*, q̈₀ or the state: no exception, found=False, the safe torque (or zero),
    nothing NaN; the next finite tick solves normally."""
    dqp = make_dqp(model, config)
    act = actuation(model.nv, SHP)
    state = state_at(model, Q0, np.full(model.nv, 0.1))
    terms = osc.terms(state, act)
    x_dd_ref = np.ones(3)
    q_dd_null = -40.0 * state.v
    bad_state = state
    if where == 'x_dd_ref':
        x_dd_ref = np.array([np.nan, 0.0, 0.0])
    elif where == 'q_dd_null':
        q_dd_null = q_dd_null.copy()
        q_dd_null[2] = np.nan
    else:
        bad_state = state_at(model, Q0, np.full(model.nv, 0.1))
        bad_state.A[1, 1] = np.nan
    sol = dqp.solve(bad_state, terms, x_dd_ref, q_dd_null)
    assert sol.status is SolveStatus.FALLBACK and sol.detail.startswith('non_finite_input')
    for field in ('tau', 'q_dd', 'x_dd_predicted', 'task_error', 'slack'):
        assert np.all(np.isfinite(getattr(sol, field))), field
    assert sol.tau[SHP] == 0.0
    if where != 'state':
        effort = model.limits.effort
        np.testing.assert_array_equal(sol.tau, safe_torque(state, act, -effort, effort))
    good = dqp.solve(state, terms, np.ones(3), -40.0 * state.v)
    assert good.found, good.status


def independent_safe_torque(model: RobotModel, q: np.ndarray, v: np.ndarray, failed: int):
    """Γ_i = g_i − A_ii·SAFE_DAMPING·q̇_i clipped to the effort limits, 0 on ``failed``,
    from Pinocchio's gravity and CRBA directly (not the package's state)."""
    data = model.model.createData()
    g = pin.computeGeneralizedGravity(model.model, data, q)
    a = pin.crba(model.model, data, q)
    effort = model.limits.effort
    tau = np.clip(g - np.diag(a) * SAFE_DAMPING * v, -effort, effort)
    tau[failed] = 0.0
    return tau


def check_fallback(model: RobotModel, state: RobotState, sol: DynamicsQpSolution) -> None:
    """The fallback's contract: FALLBACK, infinite cost, nothing non-finite."""
    assert sol.status is SolveStatus.FALLBACK and not sol.found
    assert sol.cost == float('inf')
    for name in ('tau', 'q_dd', 'x_dd', 'x_dd_predicted', 'task_error', 'slack'):
        assert np.all(np.isfinite(getattr(sol, name))), name


@pytest.mark.parametrize(
    ('solver', 'cap', 'reason'),
    [('daqp', {'iter_limit': 1}, 'iteration_limit'), ('proxsuite', {'max_iter': 1},
     'max_iter_reached')],
)  # fmt: skip
def test_solver_failure_falls_back_to_the_safe_torque(model, config, osc, solver, cap, reason):
    """A solver stopped by an iteration cap of 1 on a problem with active limits (ShP failed
    1 mrad from its upper stop, moving in at 5 rad/s, ẍ* = 50 m/s² per axis): FALLBACK with
    the solver's reason, the safe torque of the state (computed here from Pinocchio's
    gravity and CRBA), the prediction J·ABA(Γ) + J̇q̇ of that torque, infinite cost; the
    same problem solves with the solver's default cap. (Were the unconverged iterate used,
    the status would be SOLVED with another torque.)"""
    q = Q0.copy()
    q[SHP] = model.limits.upper[SHP] - 1e-3
    v = np.zeros(model.nv)
    v[SHP] = 5.0
    state = state_at(model, q, v)
    act = actuation(model.nv, SHP)
    x_dd_ref = np.full(3, 50.0)
    capped = make_dqp(model, config, cap, solver=solver, equality_shortcut=False)
    sol, _ = solve(capped, osc, state, act, x_dd_ref)
    check_fallback(model, state, sol)
    assert sol.detail == reason and sol.solver == solver
    np.testing.assert_allclose(sol.tau, independent_safe_torque(model, q, v, SHP), atol=1e-9)
    xdd = task_acceleration(model, state, sol.tau)
    np.testing.assert_allclose(sol.x_dd_predicted, xdd, rtol=0, atol=1e-9 * np.abs(xdd).max())
    full, _ = solve(make_dqp(model, config, solver=solver), osc, state, act, x_dd_ref)
    assert full.found and full.detail != reason


@pytest.mark.parametrize(
    ('x_dd_ref', 'q_dd_null', 'detail'),
    [
        (np.ones(2), np.zeros(7), 'wrong_shape'),
        (np.ones(3), np.zeros(6), 'wrong_shape'),
        (np.ones((3, 1)), np.zeros(7), 'wrong_shape'),
        (None, np.zeros(7), 'wrong_shape'),
        (['a', 'b', 'c'], np.zeros(7), 'malformed_input'),
        (np.ones(3), [object()] * 7, 'malformed_input'),
    ],
)
def test_malformed_references_fall_back_without_raising(
    model, config, osc, x_dd_ref, q_dd_null, detail
):
    """ẍ* or q̈₀ of the wrong shape, or not numbers at all: no exception, FALLBACK with the
    reason, the safe torque of the state (Pinocchio's, computed here), ẍ* and the task error
    reported as zeros unless ẍ* itself is well formed; the next well-formed tick solves.
    (Without the shape check the compiled kernel would read past the arrays; without the
    conversion guard a ValueError would reach the controller.)"""
    dqp = make_dqp(model, config)
    v = np.full(model.nv, 0.1)
    state = state_at(model, Q0, v)
    act = actuation(model.nv, SHP)
    terms = osc.terms(state, act)
    sol = dqp.solve(state, terms, x_dd_ref, q_dd_null)
    check_fallback(model, state, sol)
    assert sol.detail == detail
    np.testing.assert_allclose(sol.tau, independent_safe_torque(model, Q0, v, SHP), atol=1e-9)
    shaped = np.shape(x_dd_ref) == (3,) and detail == 'wrong_shape'
    reported = np.asarray(x_dd_ref, dtype=float) if shaped else np.zeros(3)
    np.testing.assert_array_equal(sol.x_dd, reported)
    expected_error = sol.x_dd_predicted - reported if shaped else np.zeros(3)
    np.testing.assert_allclose(sol.task_error, expected_error, rtol=0, atol=1e-12)
    good = dqp.solve(state, terms, np.ones(3), -40.0 * state.v)
    assert good.found, good.status


def test_build_error_falls_back_to_the_safe_torque(model, config, osc):
    """A state the problem cannot be built from (its Jacobian missing: None, as a caller's
    half-filled RobotState would have it) makes the compiled assembly raise (numba's
    TypingError): FALLBACK 'build_error:TypingError' with the safe torque of the state's
    q, q̇ (Pinocchio's, computed here), no exception; the intact state then solves.
    (Without the catch-all the TypingError would reach the controller.)"""
    dqp = make_dqp(model, config)
    v = np.full(model.nv, 0.1)
    state = state_at(model, Q0, v)
    act = actuation(model.nv, SHP)
    terms = osc.terms(state, act)
    broken = copy.copy(state)
    broken.J = None  # type: ignore[assignment]
    sol = dqp.solve(broken, terms, np.ones(3), -40.0 * v)
    check_fallback(model, state, sol)
    assert sol.detail == 'build_error:TypingError'
    np.testing.assert_allclose(sol.tau, independent_safe_torque(model, Q0, v, SHP), atol=1e-9)
    assert dqp.solve(state, terms, np.ones(3), -40.0 * v).found


def test_non_finite_safe_torque_becomes_zero_torque(model, config, osc):
    """A state whose inertia has a NaN (A_11): the problem is refused and even the safe
    torque is not finite (it uses A_ii), so the answer is exactly 0 N·m on every joint with
    the reason 'non_finite_input;zero_torque', and nothing returned is NaN. (Without the
    zero-torque guard the NaN would be the command.)"""
    dqp = make_dqp(model, config)
    state = state_at(model, Q0, np.full(model.nv, 0.1))
    act = actuation(model.nv, SHP)
    terms = osc.terms(state, act)
    broken = state_at(model, Q0, np.full(model.nv, 0.1))
    broken.A[1, 1] = np.nan
    sol = dqp.solve(broken, terms, np.ones(3), -40.0 * state.v)
    check_fallback(model, state, sol)
    assert sol.detail == 'non_finite_input;zero_torque'
    np.testing.assert_array_equal(sol.tau, np.zeros(model.nv))
    np.testing.assert_array_equal(sol.tau_raw, np.zeros(model.nv))


def test_shortcut_backs_off_after_a_failure_and_reset_clears_it(model, config, osc):
    """After the equality shortcut fails once (a limit active at the KKT point: ShP driven at
    its stop), it is not tried for SHORTCUT_RETRY − 1 ticks — problems it would solve (a
    fresh QP answers them with the shortcut) go to the solver, with the same torque to
    1e-6 N·m — and is tried again on the SHORTCUT_RETRY-th; reset() ends the back-off at
    once. (Without the back-off the second tick would already be 'kkt'.)"""
    full = actuation(model.nv)
    q_stop = Q0.copy()
    q_stop[SHP] = model.limits.upper[SHP] - 0.005
    v_stop = np.zeros(model.nv)
    v_stop[SHP] = 2.0
    at_stop = state_at(model, q_stop, v_stop)
    free = state_at(model, Q0, np.zeros(model.nv))
    x_dd_ref = np.array([0.1, -0.2, 0.1])
    fresh, _ = solve(make_dqp(model, config), osc, free, full, x_dd_ref)
    assert fresh.solver == 'kkt'  # the shortcut holds on this problem
    dqp = make_dqp(model, config)
    for reset in (False, True):
        first, _ = solve(dqp, osc, at_stop, full, np.ones(3))
        assert first.found and first.solver == 'daqp'  # the shortcut was tried and failed
        if reset:
            dqp.reset()
            again, _ = solve(dqp, osc, free, full, x_dd_ref)
            assert again.solver == 'kkt'
            continue
        for tick in range(1, SHORTCUT_RETRY):
            sol, _ = solve(dqp, osc, free, full, x_dd_ref)
            assert sol.found and sol.solver == 'daqp', tick
            np.testing.assert_allclose(sol.tau, fresh.tau, rtol=0, atol=1e-6)
        sol, _ = solve(dqp, osc, free, full, x_dd_ref)
        assert sol.solver == 'kkt'


def test_constructor_errors(model, config):
    """The dynamics QP refuses, at construction: task rows other than 3, 6 or a selection
    of distinct pose rows, or rows the model does not fill (ConfigError), torque limits of
    the wrong length (MalformedInputError), a solver that does not exist (ConfigError)."""
    effort = model.limits.effort
    pose = RobotModel(config.resolved_urdf(), config.ee_frame, list(config.joints), task='pose')
    with pytest.raises(ConfigError, match='the model has 3 task rows'):
        DynamicsQp(config.dynamics_qp, model, -effort, effort, rows=6)
    with pytest.raises(ConfigError, match=r'3 \(position\) or 6 \(pose\) rows'):
        DynamicsQp(config.dynamics_qp, pose, -effort, effort, rows=4)
    with pytest.raises(ConfigError, match='distinct pose rows'):
        DynamicsQp(config.dynamics_qp, pose, -effort, effort, rows=(0, 0))
    assert DynamicsQp(config.dynamics_qp, pose, -effort, effort, rows=6).n == 6
    assert DynamicsQp(config.dynamics_qp, pose, -effort, effort, rows=(0, 1, 5)).n == 3
    with pytest.raises(MalformedInputError, match='7 entries'):
        DynamicsQp(config.dynamics_qp, model, -effort[:6], effort[:6])
    with pytest.raises(ConfigError):
        DynamicsQp(replace(config.dynamics_qp, solver='no_such_solver'), model, -effort, effort)


@pytest.mark.parametrize('solver', ['daqp', 'osqp', 'clarabel'])
def test_solvers_agree_with_proxsuite(model, config, osc, solver):
    """DAQP (native soft rows, the default) and osqp and clarabel (through qpsolvers, soft
    rows expanded into slack variables) find the proxsuite solution to ~1e-5, with and
    without active limits."""
    # With the default posture weight (1e-4) the Hessian's weakest directions are ~1e-6, so
    # proxsuite solves to 1e-12 for a 1e-5 comparison. osqp (first-order) does not reach that
    # accuracy there (its torque is off by ~1.5e-4 N·m): it is compared on the better
    # conditioned posture weight 1e-2.
    weights = {'posture_weight': 1e-2} if solver == 'osqp' else {}
    tight = CLARABEL_TIGHT if solver == 'clarabel' else None
    reference = make_dqp(
        model,
        config,
        eps_abs=1e-12,
        equality_shortcut=False,
        solver='proxsuite',
        **weights,
    )
    other = make_dqp(model, config, tight, solver=solver, equality_shortcut=False, **weights)
    assert other.slot(actuation(model.nv)).backend.name == solver
    q_stop = Q0.copy()
    q_stop[SHP] = model.limits.upper[SHP] - 0.005
    v_stop = np.zeros(model.nv)
    v_stop[SHP] = 2.0
    cases = [
        (s, a, rng.normal(0.0, 5.0, 3))
        for s, rng in random_states(model, 4, seed=9)
        for a in (actuation(model.nv), actuation(model.nv, SHP))
    ]
    cases.append((state_at(model, q_stop, v_stop), actuation(model.nv, SHP), np.ones(3)))
    cases.append((state_at(model, Q0, np.zeros(7)), actuation(model.nv, SHP), np.full(3, 1e3)))
    for state, act, x_dd_ref in cases:
        a, _ = solve(reference, osc, state, act, x_dd_ref)
        b, _ = solve(other, osc, state, act, x_dd_ref)
        assert a.found and b.found, (a.status, b.status)
        np.testing.assert_allclose(b.tau, a.tau, rtol=1e-5, atol=1e-5)
        np.testing.assert_allclose(b.q_dd, a.q_dd, rtol=1e-5, atol=1e-5)
        np.testing.assert_allclose(b.slack, a.slack, rtol=1e-5, atol=1e-5)
        assert b.cost == pytest.approx(a.cost, rel=1e-6)


def test_equality_shortcut_is_the_solvers_optimum(model, config, osc):
    """Where no limit row is active the KKT solution of the equality-constrained problem
    (solver 'kkt') equals proxsuite's at 1e-12 (τ to 1e-6 N·m); where a limit is active (a joint
    driven at its stop) the solver is called."""
    fast = make_dqp(model, config)
    # The KKT solve is exact; proxsuite at its real-time tolerance is ~1e-4 N·m off on these
    # weakly curved problems, so the reference solves to 1e-12.
    slow = make_dqp(model, config, equality_shortcut=False, eps_abs=1e-12)
    n_kkt = 0
    for state, rng in random_states(model, 6, seed=21):
        for act in (actuation(model.nv), actuation(model.nv, SHP)):
            x_dd_ref = rng.normal(0.0, 2.0, 3)
            a, _ = solve(fast, osc, state, act, x_dd_ref)
            b, _ = solve(slow, osc, state, act, x_dd_ref)
            assert a.found and b.found
            np.testing.assert_allclose(a.tau, b.tau, rtol=0, atol=1e-6)
            n_kkt += a.solver == 'kkt'
    assert n_kkt > 0
    q_stop = Q0.copy()
    q_stop[SHP] = model.limits.upper[SHP] - 0.005
    v_stop = np.zeros(model.nv)
    v_stop[SHP] = 2.0
    sol, _ = solve(fast, osc, state_at(model, q_stop, v_stop), actuation(model.nv), np.ones(3))
    assert sol.found and sol.solver != 'kkt'


def test_passive_joint_on_its_stop_is_held_by_the_stop(model, config, osc):
    """A failed ShP resting on a hard stop (q̇ = 0), for references the free model answers by
    driving it further in: the QP is solved again with the stop
    holding it (``stop_contact``), its q̈ is 0, the stop's torque (A q̈ + b + g)_ShP
    only pushes out of the limit, and the command on ShP is still exactly 0 N·m. 5 mrad off
    the stop the joint is free (no contact model)."""
    dqp = make_dqp(model, config)
    act = actuation(model.nv, SHP)
    rng = np.random.default_rng(0)
    contacts = 0
    for side, limit in ((1, model.limits.upper[SHP]), (-1, model.limits.lower[SHP])):
        for _ in range(6):
            q = Q0.copy()
            q[SHP] = limit
            v = np.zeros(model.nv)  # resting: moving in, its braking row pushes it out
            state = state_at(model, q, v)
            x_dd_ref = rng.normal(0.0, 20.0, 3)
            sol, _ = solve(dqp, osc, state, act, x_dd_ref)
            assert sol.found and sol.tau[SHP] == 0.0
            if not sol.stop_contact:
                continue
            contacts += 1
            assert abs(sol.q_dd[SHP]) < 1e-6
            stop_torque = state.A[SHP] @ sol.q_dd + state.h[SHP]
            assert side * stop_torque <= 1e-6, (side, stop_torque)
            q[SHP] = limit - side * 5e-3
            free, _ = solve(dqp, osc, state_at(model, q, v), act, x_dd_ref)
            assert not free.stop_contact
    assert contacts >= 4


def test_no_resting_passive_joint_is_driven_into_its_stop(model, config, osc):
    """Two failed joints (ShP, ShR) resting on their upper stops, solved tick after tick with
    changing references (so a held contact is tried first and sometimes let go): in every
    solution no failed joint on its stop has q̈ pointing further in (beyond 1e-9 rad/s²),
    the commands on both are exactly 0 N·m, and contacts were held on both, alone and
    together."""
    shr = 1
    dqp = make_dqp(model, config)
    act = actuation(model.nv, SHP, shr)
    q = Q0.copy()
    q[SHP] = model.limits.upper[SHP]
    q[shr] = model.limits.upper[shr]
    state = state_at(model, q, np.zeros(model.nv))
    rng = np.random.default_rng(3)
    held_sets = set()
    for _ in range(60):
        sol, _ = solve(dqp, osc, state, act, rng.normal(0.0, 30.0, 3))
        assert sol.found and sol.tau[SHP] == 0.0 and sol.tau[shr] == 0.0
        for i in (SHP, shr):
            assert sol.q_dd[i] <= 1e-9, (i, sol.q_dd[i], sol.status)
        if sol.stop_contact:
            held_sets.add(tuple(i for i in (SHP, shr) if abs(sol.q_dd[i]) < 1e-9))
    assert (SHP, shr) in held_sets and len(held_sets) >= 2, held_sets


# -- the problem data -------------------------------------------------------------------------


def test_objective_is_the_stated_cost(model, config, osc):
    """problem.objective(q̈) equals cost_scale × (‖H^½(Jq̈ + J̇q̇ − ẍ*)‖² + w_p‖q̈ − q̈₀‖²
    + w_r‖q̈‖² + w_s‖s‖²) evaluated directly, for random q̈, with s the violation of each
    limit row (the optimal slack for that q̈); the limit rows are the stated horizon bounds
    (at the margin for actuated joints, at the hard stop for the failed one), the failed
    joint's velocity rows its speed cap, and the equality is the ShP row of
    A q̈ = −(b + g)."""
    dqp = make_dqp(model, config)
    act = actuation(model.nv, SHP)
    k = model.nv
    h = config.dynamics_qp.limit_horizon
    upper = model.limits.upper - POSITION_MARGIN
    upper[SHP] = model.limits.upper[SHP]
    w_s = np.full(k, config.dynamics_qp.slack_weight)
    w_v = w_s.copy()
    w_s[SHP] = config.dynamics_qp.passive_limit_weight  # the failed joint's position rows
    w_v[SHP] = config.dynamics_qp.passive_speed_weight  # and its speed cap
    caps: list[float] = []
    for state, rng in random_states(model, 5, seed=11):
        x_dd_ref = rng.normal(0.0, 3.0, 3)
        q_dd_null = rng.normal(0.0, 3.0, k)
        p = dqp.build(state, act, x_dd_ref, q_dd_null)
        # Position row i: the tighter of q + h q̇ + ½h²q̈ at the limit and the braking bound
        # q̇ + Δ q̈ ≤ √(2 a d); velocity row |q̇ + h_v q̈| ≤ q̇_max.
        horizon_up = 2.0 * (upper - state.q - h * state.v) / h**2
        a = config.dynamics_qp.braking_acceleration
        braking_up = (np.sqrt(2 * a * np.maximum(upper - state.q, 0.0)) - state.v) / 0.002
        np.testing.assert_allclose(p.u[:k], np.minimum(horizon_up, braking_up), rtol=1e-12)
        # Velocity rows: the URDF limit for actuated joints; for the failed one the speed
        # cap β·min_j q̇_max,j/|(J_a⁺ J_i)_j| (pseudo-inverse by numpy's SVD here).
        h_v = config.dynamics_qp.velocity_horizon
        v_max = model.limits.velocity.copy()
        act_j = np.arange(k) != SHP
        c = np.linalg.pinv(state.J[:, act_j]) @ state.J[:, SHP]
        moves = np.abs(c) > 1e-12  # RWrj2 does not move the hand point: c_j = 0
        beta = config.dynamics_qp.passive_speed_fraction
        cap = beta * np.min(v_max[act_j][moves] / np.abs(c[moves]))
        v_max[SHP] = min(cap, v_max[SHP])
        np.testing.assert_allclose(state.v + h_v * p.u[k : 2 * k], v_max, rtol=1e-6)
        np.testing.assert_allclose(state.v + h_v * p.l[k : 2 * k], -v_max, rtol=1e-6)
        caps.append(v_max[SHP])
        np.testing.assert_array_equal(p.A_eq, state.A[[SHP]])
        np.testing.assert_array_equal(p.b_eq, -state.h[[SHP]])
        for _ in range(3):
            q_dd = rng.normal(0.0, 5000.0, k)  # large enough to violate some limit rows
            rows = np.r_[q_dd, q_dd]
            s = np.maximum(rows - p.u[: 2 * k], 0.0) - np.maximum(p.l[: 2 * k] - rows, 0.0)
            assert np.any(s != 0.0)
            e = state.J @ q_dd + state.jdot_qdot - x_dd_ref
            cost = (
                e @ (np.array(config.dynamics_qp.task_weight) * e)
                + config.dynamics_qp.posture_weight * np.sum((q_dd - q_dd_null) ** 2)
                + config.dynamics_qp.regularisation * q_dd @ q_dd
                + np.r_[w_s, w_v] @ (s * s)
            )
            assert p.objective(q_dd) == pytest.approx(dqp.cost_scale * cost, rel=1e-12)
    assert min(caps) < model.limits.velocity[SHP]  # the cap does bind somewhere


# -- in the controller and in closed loop ------------------------------------------------------


def test_controller_core_runs_dynamics_qp_mode(model, osc):
    """ControllerCore(mode='dynamics_qp').step, healthy and with ShP failed: its torque is the
    optimum of the dynamics QP for ẍ* of eq. 11 and q̈₀ = −k_vj q̇ computed here (the plain
    NumPy reference), found again by another solver (clarabel, to 1e-4 N·m); 0 N·m on ShP;
    and the published prediction is the arm's acceleration under that torque,
    J·ABA(q, q̇, Γ) + J̇q̇ (Pinocchio, to 1e-9 m/s²)."""
    config = load_controller_config(mode='dynamics_qp')
    core = ControllerCore(config)
    v = np.full(core.model.nv, 0.05)
    state = state_at(model, Q0, v)
    target = TaskTarget(state.x + 0.01)
    gains = config.osc
    x_dd_ref = task_reference(gains.kp, gains.kv, state.x, state.xd, target)
    q_dd_null = null_space_acceleration(gains.kpj, gains.kvj, Q0, v, Q0)  # posture: first q
    clarabel = make_dqp(model, config, CLARABEL_TIGHT, solver='clarabel')
    for mask in (np.zeros(7), np.eye(7)[SHP]):
        core.set_fault_mask(mask)
        out = core.step(Q0, v, target)
        assert out.status is TickStatus.OK and out.mode == 'dynamics_qp'
        np.testing.assert_allclose(out.x_dd_ref, x_dd_ref, rtol=1e-12, atol=1e-12)
        act = Actuation.from_mask(mask, model.nv)
        ref, _ = solve(clarabel, osc, state, act, x_dd_ref, q_dd_null)
        assert ref.found
        np.testing.assert_allclose(out.tau, ref.tau, rtol=0, atol=1e-4)
        assert np.all(out.tau[mask == 1.0] == 0.0)
        xdd = task_acceleration(model, state, out.tau)
        np.testing.assert_allclose(out.decomposition.x_dd_predicted, xdd, rtol=0, atol=1e-9)


def closed_loop(mode: str, **overrides: object) -> dict[str, object]:
    """Hold the start point on the pybullet arm, RShSag fails at 0.3 s, 1.5 s after it."""
    from uosc_ros.emulator.arm import ArmEmulator
    from uosc_ros.emulator.config import EmulatorConfig

    core = ControllerCore(load_controller_config(mode=mode, dynamics_qp=overrides))
    model = core.model
    x0 = model.ee_position(Q0)
    mask = np.eye(model.nv)[SHP]
    meas = model.new_state()
    err, pred_gap, applied_shp = [], [], []
    contact = np.zeros(model.nv, dtype=bool)
    statuses = set()
    with ArmEmulator(EmulatorConfig(initial_q=tuple(Q0))) as emu:
        for i in range(1800):
            if i == 300:
                emu.fail_joint('RShSag')
                core.set_fault_mask(mask)
            m = emu.measure()
            out = core.step(m.q, m.v, TaskTarget(x0), stamp=m.time)
            statuses.add(out.status_text)
            emu.set_command(out.tau)
            emu.step()
            q1, v1 = emu.true_q_v()
            if i >= 300:
                model.update(meas, m.q, m.v)
                measured = meas.J @ ((v1 - m.v) / 1e-3) + meas.jdot_qdot
                pred_gap.append(np.linalg.norm(measured - out.decomposition.x_dd_predicted))
                err.append(out.x - x0)
                applied_shp.append(emu.applied_torque[SHP])
            contact |= emu.joint_limit_contacts()
    e = np.linalg.norm(np.array(err), axis=1)
    return {
        'rms': float(np.sqrt(np.mean(e**2))),
        'peak': float(e.max()),
        'pred_gap': float(np.max(pred_gap)),
        'contact': bool(contact.any()),
        'statuses': statuses,
        'applied_shp': float(np.max(np.abs(applied_shp))),
    }


def test_closed_loop_after_shoulder_failure_beats_eq16():
    """On the pybullet arm (ShP fails at 0.3 s): no fallback, no limit contact, zero torque
    at ShP, the measured task acceleration equals the QP's prediction (to 1e-6 m/s²), and
    the RMS hand error after the failure is below half of eq. 16's on the same run (with
    posture_weight 1e-4, so the weakly weighted x axis is not traded for joint damping)."""
    dqp = closed_loop('dynamics_qp', posture_weight=1e-4)
    eq16 = closed_loop('osc')
    assert dqp['statuses'] == {'ok'}
    assert not dqp['contact']
    assert dqp['applied_shp'] == 0.0
    assert dqp['pred_gap'] < 1e-6
    assert dqp['rms'] < 0.5 * eq16['rms'], (dqp, eq16)
