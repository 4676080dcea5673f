"""Tests of the task QP (eq. 26–31, uosc_ros.task_qp) and the QP backends (uosc_ros.qp).

Reference values are computed here independently: M_a, M_u, ẍ_u2 and Λ from A, J with
dense inverses (not the package's factorisations), minimisers from the normal equations,
feasibility from scipy's linprog, the closed loop from Pinocchio's ABA.
"""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np
import pytest
from scipy.optimize import linprog

from uosc_ros.config import TaskQpConfig, load_controller_config
from uosc_ros.core.controller import ControllerCore
from uosc_ros.errors import ConfigError
from uosc_ros.model import RobotModel, RobotState
from uosc_ros.osc.spec import (
    ExplicitTerms,
    null_space_acceleration,
    osc_torque,
    task_reference,
)
from uosc_ros.osc.terms import OscTerms, UnderactuatedOsc
from uosc_ros.qp.factory import make_backend
from uosc_ros.qp.problem import QpProblem
from uosc_ros.qp.proxsuite_backend import ProxsuiteBackend
from uosc_ros.task_qp.solver import TaskQp, TaskQpSolution
from uosc_ros.types import Actuation, SolveStatus, TaskTarget, TickStatus

SOLVERS = ['proxsuite', 'osqp', 'quadprog', 'daqp', 'clarabel']
K = 7
SHP = 0  # RShSag, the failed joint of the paper
Q_NEAR_EQUILIBRIUM = np.array([0.56, -0.2, 0.0, -1.0, 0.0, 0.0, 0.0])  # paper-notes


@dataclasses.dataclass
class Case:
    state: RobotState
    terms: OscTerms
    x_dd_ref: np.ndarray
    q_dd_null: np.ndarray


@pytest.fixture(scope='module')
def model() -> RobotModel:
    cfg = load_controller_config()
    return RobotModel(cfg.resolved_urdf(), cfg.ee_frame, list(cfg.joints))


@pytest.fixture(scope='module')
def actuation() -> Actuation:
    mask = np.zeros(K)
    mask[SHP] = 1.0
    return Actuation.from_mask(mask, K)


def make_case(
    model: RobotModel, actuation: Actuation, rng: np.random.Generator, ref_scale: float = 5.0
) -> Case:
    """A random state within the joint limits, q̇ ~ N(0, 1), ẍ* ~ N(0, ref_scale)."""
    q = rng.uniform(model.limits.lower, model.limits.upper)
    v = rng.normal(0.0, 1.0, K)
    state = model.new_state()
    model.update(state, q, v)
    terms = UnderactuatedOsc(1e-6).terms(state, actuation)
    return Case(state, terms, rng.normal(0.0, ref_scale, 3), -40.0 * v)


@pytest.fixture(scope='module')
def cases(model: RobotModel, actuation: Actuation) -> list[Case]:
    rng = np.random.default_rng(7)
    return [make_case(model, actuation, rng) for _ in range(12)]


def independent_maps(case: Case) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """M_a = J SᵀS J̄, M_u = J (I − SᵀS) J̄, ẍ_u2 from dense inverses (eq. 4, 6, 7, 25)."""
    A, J, h = case.state.A, case.state.J, case.state.h
    a_inv = np.linalg.inv(A)
    lam = np.linalg.inv(J @ a_inv @ J.T)
    jbar = a_inv @ J.T @ lam
    sts = np.diag(np.r_[0.0, np.ones(K - 1)])  # SᵀS with RShSag failed
    S = np.eye(K)[1:]
    sbar_t = np.linalg.inv(S @ a_inv @ S.T) @ S @ a_inv
    p_a = S.T @ sbar_t
    x_u2 = -J @ a_inv @ (np.eye(K) - p_a) @ h
    return J @ sts @ jbar, J @ (np.eye(K) - sts) @ jbar, x_u2


def eq28(case: Case, x: np.ndarray, h_a: np.ndarray, h_u: np.ndarray) -> float:
    """½(χ_aᵀH_aχ_a + χ_uᵀH_uχ_u) of eq. 28 with the package's convention, independently."""
    m_a, m_u, x_u2 = independent_maps(case)
    chi_a = case.x_dd_ref - m_a @ x - case.state.jdot_qdot
    chi_u = m_u @ x + x_u2
    return 0.5 * float(chi_a @ (h_a * chi_a) + chi_u @ (h_u * chi_u))


def normal_equations(case: Case, h_a: np.ndarray, h_u: np.ndarray) -> np.ndarray:
    """Unconstrained minimiser of eq. 28, from the normal equations

    (M_aᵀH_aM_a + M_uᵀH_uM_u) ẍ′ = M_aᵀH_a r_a − M_uᵀH_u ẍ_u2.
    """
    m_a, m_u, x_u2 = independent_maps(case)
    r_a = case.x_dd_ref - case.state.jdot_qdot
    lhs = m_a.T @ np.diag(h_a) @ m_a + m_u.T @ np.diag(h_u) @ m_u
    rhs = m_a.T @ (h_a * r_a) - m_u.T @ (h_u * x_u2)
    return np.linalg.solve(lhs, rhs)


def wide_qp(solver: str = 'proxsuite', shortcut: bool = True, **overrides: object) -> TaskQp:
    cfg = TaskQpConfig(solver=solver, x_dd_lower=(-1e4,) * 3, x_dd_upper=(1e4,) * 3, **overrides)
    return TaskQp(cfg, np.full(K, -1e6), np.full(K, 1e6), unconstrained_shortcut=shortcut)


def tight_qp(model: RobotModel, solver: str = 'proxsuite', shortcut: bool = True) -> TaskQp:
    """Torque limits at 40 % of the URDF's and |ẍ′| ≤ 20 m/s²: constraints become active."""
    cfg = TaskQpConfig(solver=solver, x_dd_lower=(-20.0,) * 3, x_dd_upper=(20.0,) * 3)
    effort = model.limits.effort
    return TaskQp(cfg, -0.4 * effort, 0.4 * effort, unconstrained_shortcut=shortcut)


def solve(qp: TaskQp, case: Case, ref_gain: float = 1.0) -> TaskQpSolution:
    return qp.solve(case.state, case.terms, ref_gain * case.x_dd_ref, case.q_dd_null)


# -- eq. 28–30 as data ------------------------------------------------------------------------


def test_build_is_eq28_and_eq29(cases: list[Case]) -> None:
    """The built objective equals eq. 28 (constant included) at random ẍ′, to 1e-9 relative,
    and C ẍ′ + τ₀ equals the torque of eq. 16 with ẍ′ in place of ẍ*, to 1e-9 N·m."""
    qp = wide_qp()
    rng = np.random.default_rng(1)
    osc = UnderactuatedOsc(1e-6)
    for case in cases[:6]:
        problem = qp.build(case.state, case.terms, case.x_dd_ref, case.q_dd_null)
        for _ in range(3):
            x = rng.normal(0.0, 10.0, 3)
            expected = eq28(case, x, qp.h_a, qp.h_u)
            assert problem.objective(x) == pytest.approx(expected, rel=1e-9)
            tau16 = osc.torque(case.terms, x, case.q_dd_null)
            np.testing.assert_allclose(problem.C @ x + qp.tau0, tau16, rtol=0, atol=1e-9)
        assert np.all(problem.C[SHP] == 0.0) and qp.tau0[SHP] == 0.0
        assert problem.l[SHP] < 0.0 < problem.u[SHP]


def test_unconstrained_minimiser_matches_normal_equations(cases: list[Case]) -> None:
    """With no constraint active, ẍ′ equals the normal-equation minimiser to 1e-8 (max abs,
    m/s²), the cost equals eq. 28 there, nothing is flagged active and the torque is eq. 29."""
    qp = wide_qp()
    for case in cases:
        sol = solve(qp, case)
        expected = normal_equations(case, qp.h_a, qp.h_u)
        assert sol.status is SolveStatus.SOLVED or sol.status is SolveStatus.SHORTCUT, sol.detail
        np.testing.assert_allclose(sol.x_dd, expected, rtol=0, atol=1e-8)
        assert sol.cost == pytest.approx(eq28(case, expected, qp.h_a, qp.h_u), rel=1e-9)
        assert not sol.active_torque.any() and not sol.active_bounds.any()
        tau = UnderactuatedOsc(1e-6).torque(case.terms, sol.x_dd, case.q_dd_null)
        np.testing.assert_allclose(sol.tau, tau, rtol=0, atol=1e-9)


def test_limits_respected_and_unactuated_torque_zero(model: RobotModel, cases: list[Case]) -> None:
    """With tight limits and large ẍ*: Γ within [Γ_lb, Γ_ub] before its final clip (the
    rows of eq. 30 with τ₀), ẍ′ within its box (exactly),
    Γ_ShP == 0.0, and some constraint is active (so the test has teeth)."""
    qp = tight_qp(model)
    any_active = False
    for case in cases:
        sol = solve(qp, case, ref_gain=20.0)
        assert sol.found, sol.status
        assert np.all(sol.tau >= qp.torque_lower) and np.all(sol.tau <= qp.torque_upper)
        assert np.all(sol.x_dd >= -20.0) and np.all(sol.x_dd <= 20.0)
        assert sol.tau[SHP] == 0.0 and not sol.active_torque[SHP]
        # Γ = T ẍ′ + τ₀ (eq. 29) holds for the reported ẍ′, to the solver's tolerance, and
        # is within the limits before the final clip (the rows of eq. 30 bound it, not the
        # clip).
        np.testing.assert_allclose(sol.tau, case.terms.task_map @ sol.x_dd + qp.tau0, atol=1e-6)
        assert np.all(sol.tau_raw >= qp.torque_lower - 1e-6)
        assert np.all(sol.tau_raw <= qp.torque_upper + 1e-6)
        any_active |= bool(sol.active_torque.any() or sol.active_bounds.any())
    assert any_active


# -- weights (eq. 28, Fig. 5–7) ---------------------------------------------------------------


def residual(sol: TaskQpSolution, axes: list[int]) -> float:
    """Σ over ``axes`` of χ_a,i² + χ_u,i² — the unweighted residual of those axes."""
    return float(np.sum(sol.chi_a[axes] ** 2 + sol.chi_u[axes] ** 2))


def test_raising_a_weight_trades_residuals(cases: list[Case]) -> None:
    """Raising w_z (w_x = w_y = 1 fixed) does not raise the z residual χ_a,z² + χ_u,z² and
    does not lower the x+y residual Σ_{x,y}(χ_a,i² + χ_u,i²); raising w_y = w_z with w_x
    fixed does not lower the x residual χ_a,x² + χ_u,x². (Both follow from comparing the
    optimality of the two minimisers; strict on most random states.)"""
    strict = 0
    for case in cases:
        low = solve(wide_qp(h_a=[1.0, 1.0, 1.0], h_u=[1.0, 1.0, 1.0]), case)
        high = solve(wide_qp(h_a=[1.0, 1.0, 100.0], h_u=[1.0, 1.0, 100.0]), case)
        assert residual(high, [2]) <= residual(low, [2]) * (1 + 1e-9) + 1e-12
        assert residual(high, [0, 1]) >= residual(low, [0, 1]) * (1 - 1e-9) - 1e-12
        paper = solve(wide_qp(h_a=[1.0, 100.0, 100.0], h_u=[1.0, 100.0, 100.0]), case)
        assert residual(paper, [0]) >= residual(low, [0]) * (1 - 1e-9) - 1e-12
        assert residual(paper, [1, 2]) <= residual(low, [1, 2]) * (1 + 1e-9) + 1e-12
        strict += residual(high, [2]) < 0.99 * residual(low, [2])
        strict += residual(paper, [0]) > 1.01 * residual(low, [0])
    assert strict >= len(cases)  # at least half of the 2 × 12 comparisons change by > 1 %


@pytest.mark.parametrize(
    'weights',
    [(1.0, 100.0, 100.0), (100.0, 100.0, 100.0), (100.0, 1.0, 100.0), (100.0, 100.0, 1.0)],
)
def test_paper_weights_load_from_config(
    weights: tuple[float, float, float], cases: list[Case]
) -> None:
    """The weights of Fig. 5 and the four of Fig. 7 load from config overrides and reach the
    built cost: P equals M_aᵀH_aM_a + M_uᵀH_uM_u built independently, to 1e-9 relative."""
    cfg = load_controller_config(mode='qp', task_qp={'h_a': list(weights), 'h_u': list(weights)})
    assert cfg.task_qp.h_a == weights and cfg.task_qp.h_u == weights
    qp = TaskQp(cfg.task_qp, -np.ones(K), np.ones(K))
    case = cases[0]
    problem = qp.build(case.state, case.terms, case.x_dd_ref, case.q_dd_null)
    m_a, m_u, _ = independent_maps(case)
    h = np.diag(weights)
    np.testing.assert_allclose(problem.P, m_a.T @ h @ m_a + m_u.T @ h @ m_u, rtol=1e-9, atol=1e-9)


def test_default_weights_are_the_papers_and_bad_weights_rejected() -> None:
    """config/controller.yaml gives H_a = H_u = diag(1, 100, 100) (Fig. 5); non-positive
    weights raise ConfigError."""
    cfg = load_controller_config().task_qp
    assert cfg.h_a == (1.0, 100.0, 100.0) and cfg.h_u == (1.0, 100.0, 100.0)
    with pytest.raises(ConfigError):
        load_controller_config(task_qp={'h_a': [0.0, 1.0, 1.0]})


# -- solvers ----------------------------------------------------------------------------------


@pytest.mark.parametrize('solver', SOLVERS[1:])
def test_solvers_agree_with_proxsuite(solver: str, model: RobotModel, cases: list[Case]) -> None:
    """Every solver gives proxsuite's ẍ′ to 1e-6 (max abs, m/s²) on 6 unconstrained and 6
    constrained problems, and flags the same active torque rows."""
    for case in cases[:6]:
        ref = solve(wide_qp(shortcut=False), case)
        other = solve(wide_qp(solver, shortcut=False), case)
        assert ref.found and other.found, other.status
        np.testing.assert_allclose(other.x_dd, ref.x_dd, rtol=0, atol=1e-6)
    ref_qp = tight_qp(model, shortcut=False)
    other_qp = tight_qp(model, solver, shortcut=False)
    n_active = 0
    for case in cases[6:]:
        ref, other = solve(ref_qp, case, 20.0), solve(other_qp, case, 20.0)
        assert ref.found and other.found, other.status
        np.testing.assert_allclose(other.x_dd, ref.x_dd, rtol=0, atol=1e-6)
        np.testing.assert_array_equal(other.active_torque, ref.active_torque)
        n_active += int(ref.active_torque.sum() + ref.active_bounds.sum())
    assert n_active > 0


# -- failures ---------------------------------------------------------------------------------


def torque_feasible(case: Case, qp: TaskQp) -> bool:
    """Is there ẍ′ in the box with Γ_lb ≤ Tẍ′ + τ₀ ≤ Γ_ub? (scipy linprog, independent)."""
    T = case.terms.task_map
    tau0 = UnderactuatedOsc.null_space_torque(case.terms, case.q_dd_null) + case.terms.bias_torque
    res = linprog(
        np.zeros(3),
        A_ub=np.vstack([T, -T]),
        b_ub=np.r_[qp.torque_upper - tau0, tau0 - qp.torque_lower],
        bounds=list(zip(qp.problem.lb, qp.problem.ub, strict=True)),
        method='highs',
    )
    return bool(res.status == 0)


@pytest.mark.parametrize('solver', ['proxsuite', 'daqp'])
def test_infeasible_gives_fallback(solver: str, cases: list[Case]) -> None:
    """Torque limits of ±0.05 N·m cannot hold the arm (certified by linprog): found=False,
    fallback=True, Γ = clip(T clip(ẍ*) + τ₀) within limits, Γ_ShP = 0, all finite; the next
    feasible problem is solved again."""
    cfg = TaskQpConfig(solver=solver)
    qp = TaskQp(cfg, np.full(K, -0.05), np.full(K, 0.05))
    checked = 0
    for case in cases[:4]:
        if torque_feasible(case, qp):
            continue
        checked += 1
        sol = solve(qp, case)
        assert sol.status is SolveStatus.FALLBACK and not sol.found and sol.detail
        x_fb = np.clip(case.x_dd_ref, qp.problem.lb, qp.problem.ub)
        np.testing.assert_array_equal(sol.x_dd, x_fb)
        tau0 = UnderactuatedOsc.null_space_torque(case.terms, case.q_dd_null)
        raw = case.terms.task_map @ x_fb + tau0 + case.terms.bias_torque
        np.testing.assert_allclose(sol.tau, np.clip(raw, -0.05, 0.05), atol=1e-12)
        assert sol.tau[SHP] == 0.0 and np.all(np.abs(sol.tau) <= 0.05)
        assert all(np.all(np.isfinite(a)) for a in (sol.tau, sol.x_dd, sol.chi_a, sol.chi_u))
        assert np.isfinite(sol.cost)
    assert checked >= 2
    wide = TaskQp(cfg, np.full(K, -1e6), np.full(K, 1e6), qp.backend)
    again = solve(wide, cases[5])
    assert again.found, again.status
    np.testing.assert_allclose(again.x_dd, solve(wide_qp(), cases[5]).x_dd, atol=1e-6)


def test_nan_inputs_give_fallback(cases: list[Case]) -> None:
    """NaN in ẍ* or in the OSC terms: no exception, found=False, finite outputs within the
    limits, Γ_ShP = 0; NaN entries of ẍ* count as 0 in the fallback reference."""
    qp = wide_qp()
    case = cases[0]
    ref = case.x_dd_ref.copy()
    ref[1] = np.nan
    sol = qp.solve(case.state, case.terms, ref, case.q_dd_null)
    assert sol.status is SolveStatus.FALLBACK and 'non_finite' in sol.detail
    np.testing.assert_array_equal(sol.x_dd, [ref[0], 0.0, ref[2]])
    bad_terms = dataclasses.replace(case.terms, task_map=np.full((K, 3), np.nan))
    sol2 = qp.solve(case.state, bad_terms, case.x_dd_ref, case.q_dd_null)
    assert not sol2.found and 'safe_torque' in sol2.detail
    for s in (sol, sol2):
        assert all(np.all(np.isfinite(a)) for a in (s.tau, s.x_dd, s.chi_a, s.chi_u))
        assert not np.isnan(s.cost) and s.tau[SHP] == 0.0
        assert np.all(s.tau >= qp.torque_lower) and np.all(s.tau <= qp.torque_upper)
    assert solve(qp, case).found  # and it recovers on the next good tick


# -- backend ----------------------------------------------------------------------------------


def test_proxsuite_warm_start_really_happens(cases: list[Case]) -> None:
    """The default proxsuite backend is in WARM_START_WITH_PREVIOUS_RESULT mode and initialises
    once: a repeated identical solve takes 0 iterations, fewer than the first; without warm
    start (EQUALITY_CONSTRAINED_INITIAL_GUESS) the repeat costs as many as the first."""
    qp = wide_qp(shortcut=False)
    assert isinstance(qp.backend, ProxsuiteBackend)
    assert qp.backend.initial_guess == 'WARM_START_WITH_PREVIOUS_RESULT'
    first, second = solve(qp, cases[1]), solve(qp, cases[1])
    assert first.iterations > 0 and second.iterations == 0
    third = solve(qp, cases[2])
    assert third.found and qp.backend.cold_solves == 1
    cold_backend = ProxsuiteBackend(3, 0, K, initial_guess='none')
    cold = TaskQp(TaskQpConfig(), np.full(K, -1e6), np.full(K, 1e6), cold_backend, False)
    a, b = solve(cold, cases[1]), solve(cold, cases[1])
    assert a.iterations > 0 and b.iterations == a.iterations
    np.testing.assert_allclose(b.x_dd, second.x_dd, atol=1e-8)


def test_unconstrained_shortcut_is_the_solvers_optimum(
    model: RobotModel, cases: list[Case]
) -> None:
    """Where −P⁻¹q is feasible the shortcut skips the solver and returns proxsuite's ẍ′ (1e-8);
    where a constraint is active the solver is called and the answer is the solver's."""
    shortcut, solver = wide_qp(), wide_qp(shortcut=False)
    for case in cases[:6]:
        fast, ref = solve(shortcut, case), solve(solver, case)
        assert fast.status is SolveStatus.SHORTCUT and fast.iterations == 0
        np.testing.assert_allclose(fast.x_dd, ref.x_dd, rtol=0, atol=1e-8)
        np.testing.assert_allclose(fast.tau, ref.tau, rtol=0, atol=1e-6)
    tight, tight_ref = tight_qp(model), tight_qp(model, shortcut=False)
    n_solver = 0
    for case in cases[6:]:
        fast, ref = solve(tight, case, 20.0), solve(tight_ref, case, 20.0)
        np.testing.assert_allclose(fast.x_dd, ref.x_dd, rtol=0, atol=1e-6)
        if ref.active_torque.any() or ref.active_bounds.any():
            assert fast.status is not SolveStatus.SHORTCUT
            n_solver += 1
    assert n_solver > 0


def test_the_shortcut_is_refused_when_only_a_torque_row_is_violated(
    model: RobotModel, cases: list[Case]
) -> None:
    """With the box of eq. 31 out of reach (±1e4 m/s²) and the torque limits at 40 % of the
    URDF's, a large ẍ* makes −P⁻¹q violate a torque row (eq. 30) and nothing else: the
    shortcut checks the rows, so the solver is called and its optimum returned (1e-6), and
    some case has a torque row active (the test has teeth). A shortcut blind to the rows
    returns the unconstrained minimiser there, whose torque is then merely clipped."""
    cfg = TaskQpConfig(x_dd_lower=(-1e4,) * 3, x_dd_upper=(1e4,) * 3)
    effort = 0.4 * model.limits.effort
    fast = TaskQp(cfg, -effort, effort)
    reference = TaskQp(cfg, -effort, effort, unconstrained_shortcut=False)
    rows = 0
    for case in cases:
        got, ref = solve(fast, case, 20.0), solve(reference, case, 20.0)
        assert ref.found and not ref.active_bounds.any()
        np.testing.assert_allclose(got.x_dd, ref.x_dd, rtol=0, atol=1e-6)
        if ref.active_torque.any():
            assert got.status is not SolveStatus.SHORTCUT
            rows += 1
    assert rows > 0


def kkt_solution(problem: QpProblem) -> np.ndarray:
    """Minimiser of an equality-constrained QP from its KKT system (no inequality active)."""
    n, m = problem.n, problem.n_eq
    kkt = np.block([[problem.P, problem.A_eq.T], [problem.A_eq, np.zeros((m, m))]])
    return np.linalg.solve(kkt, np.r_[-problem.q, problem.b_eq])[:n]


@pytest.mark.parametrize('solver', SOLVERS)
def test_backend_general_problem(solver: str) -> None:
    """A general problem (equalities, infinite and finite bounds, a zero row): every backend
    matches the KKT solution to 1e-6 while inequalities are slack, and honours an active
    inequality (value at its bound to 1e-6, flagged active, dual sign > 0 for an upper bound).
    Active flags are primal: the zero row with u = 0 is flagged (it sits at its bound)."""
    rng = np.random.default_rng(3)
    n, n_eq, n_in = 6, 2, 4
    backend = make_backend(solver, n, n_eq, n_in)
    p = QpProblem.allocate(n, n_eq, n_in)
    M = rng.normal(size=(n, n))
    p.P[:] = M @ M.T + np.eye(n)
    p.q[:] = rng.normal(size=n)
    p.A_eq[:] = rng.normal(size=(n_eq, n))
    p.b_eq[:] = rng.normal(size=n_eq)
    p.C[:3] = rng.normal(size=(3, n))  # row 3 stays zero, bounds [-inf, 0] contain 0
    p.u[3] = 0.0
    p.lb[:3] = -50.0
    p.ub[:3] = 50.0
    x_kkt = kkt_solution(p)
    p.l[:3] = p.C[:3] @ x_kkt - 1.0
    p.u[:3] = p.C[:3] @ x_kkt + 1.0
    res = backend.solve(p)
    assert res.found, res.status
    np.testing.assert_allclose(res.x, x_kkt, atol=1e-6)
    # The zero row sits at its bound u = 0: weakly active, flagged as such.
    assert not res.active_in[:3].any() and res.active_in[3] and not res.active_box.any()
    assert res.objective == pytest.approx(0.5 * x_kkt @ p.P @ x_kkt + p.q @ x_kkt, rel=1e-6)
    p.u[0] = p.C[0] @ x_kkt - 0.5  # cut off the unconstrained minimiser
    res = backend.solve(p)
    assert res.found, res.status
    assert p.C[0] @ res.x == pytest.approx(p.u[0], abs=1e-6)
    np.testing.assert_allclose(p.A_eq @ res.x, p.b_eq, atol=1e-6)
    assert res.active_in[0] and not res.active_in[1:3].any()
    assert res.z is not None and res.z[0] > 0.0


@pytest.mark.parametrize('solver', ['proxsuite', 'quadprog', 'daqp'])
def test_backend_rejects_bad_problems(solver: str) -> None:
    """NaN data, crossed bounds and a zero row whose bounds exclude 0 come back as found=False
    with a reason and finite x — never an exception."""
    backend = make_backend(solver, 2, 0, 2)
    p = QpProblem.allocate(2, 0, 2)
    p.P[:] = np.eye(2)
    p.C[0] = [1.0, 0.0]
    p.l[:] = [-1.0, 0.5]  # row 1 is zero: 0 ∉ [0.5, inf]
    res = backend.solve(p)
    assert not res.found and np.all(np.isfinite(res.x))
    p.l[1] = -1.0
    assert backend.solve(p).found
    p.q[0] = np.nan
    res = backend.solve(p)
    assert not res.found and 'non_finite' in res.status and np.all(np.isfinite(res.x))
    p.q[0] = 0.0
    p.lb[:] = 1.0
    p.ub[:] = 0.0
    assert backend.solve(p).status == 'crossed_bounds'


def soft_problem(rng: np.random.Generator) -> tuple[QpProblem, np.ndarray]:
    """A QP with one equality, four soft rows (two cut off the equality-constrained optimum)
    and two hard rows (one cuts it off); and the soft rows' indices."""
    n, n_eq, n_in = 5, 1, 6
    p = QpProblem.allocate(n, n_eq, n_in)
    M = rng.normal(size=(n, n))
    p.P[:] = M @ M.T + 0.1 * np.eye(n)
    p.q[:] = rng.normal(size=n) * 10.0
    p.A_eq[:] = rng.normal(size=(n_eq, n))
    p.b_eq[:] = rng.normal(size=n_eq)
    p.C[:] = rng.normal(size=(n_in, n))
    x0 = kkt_solution(p)
    cx = p.C @ x0
    # Soft rows 0-3: rows 0 and 2 cut off the unconstrained optimum; hard rows 4-5 too.
    p.l[:] = cx - 1.0
    p.u[:] = cx + 1.0
    p.l[0], p.u[0] = cx[0] - 4.0, cx[0] - 2.0
    p.l[2], p.u[2] = cx[2] + 1.5, cx[2] + 3.0
    p.u[4] = cx[4] - 0.3
    p.soft = np.array([30.0, 5.0, 100.0, 1.0, 0.0, 0.0])
    return p, np.arange(4)


def explicit_slack_solution(p: QpProblem, rows: np.ndarray) -> np.ndarray:
    """The soft problem as written with slack variables s (l ≤ C x − s ≤ u on soft rows,
    cost + ½ Σ soft s²), solved by clarabel through qpsolvers directly: x."""
    import qpsolvers

    n, ns = p.n, rows.size
    P = np.zeros((n + ns, n + ns))
    P[:n, :n] = p.P
    P[n:, n:] = np.diag(p.soft[rows])  # type: ignore[index]
    C = np.hstack([p.C, np.zeros((p.n_in, ns))])
    C[rows, n + np.arange(ns)] = -1.0
    G = np.vstack([C, -C])
    h = np.r_[p.u, -p.l]
    keep = np.isfinite(h)
    A = np.hstack([p.A_eq, np.zeros((p.n_eq, ns))])
    with warnings.catch_warnings():
        warnings.simplefilter('ignore')  # clarabel wants sparse matrices; these are tiny
        x = qpsolvers.solve_qp(
            P,
            np.r_[p.q, np.zeros(ns)],
            G[keep],
            h[keep],
            A,
            p.b_eq,
            solver='clarabel',
            tol_gap_abs=1e-10,
            tol_gap_rel=1e-10,
            tol_feas=1e-10,
        )
    assert x is not None
    return np.asarray(x[:n])


@pytest.mark.parametrize('solver', ['daqp', 'proxsuite', 'osqp'])
def test_soft_rows_are_the_slack_formulation(solver: str) -> None:
    """Soft rows (DAQP natively, proxsuite and osqp through SoftRowsExpansion) give the
    minimiser of the explicit slack QP, solved independently by clarabel, to 1e-6; the
    reported objective includes ½·soft·violation²; the violated soft rows are flagged active.
    A backend built without ``soft_rows`` refuses such a problem instead of making its soft
    rows hard."""
    options = {'eps_abs': 1e-10, 'eps_rel': 1e-10} if solver == 'osqp' else {}
    for seed in range(4):
        p, rows = soft_problem(np.random.default_rng(seed))
        backend = make_backend(solver, p.n, p.n_eq, p.n_in, soft_rows=rows, **options)
        res = backend.solve(p)
        assert res.found, res.status
        x_ref = explicit_slack_solution(p, rows)
        np.testing.assert_allclose(res.x, x_ref, atol=1e-6)
        cx = p.C @ res.x
        violation = np.maximum(cx - p.u, 0.0) + np.maximum(p.l - cx, 0.0)
        assert violation[:4].max() > 1e-3  # soft rows did give way
        assert violation[4:].max() < 1e-6  # the hard ones did not
        assert res.active_in[violation > 1e-6].all()
        expected = 0.5 * res.x @ p.P @ res.x + p.q @ res.x + 0.5 * p.soft @ violation**2
        assert res.objective == pytest.approx(expected, rel=1e-9)
        assert p.objective(res.x) == pytest.approx(expected, rel=1e-12)
        if solver != 'daqp':
            plain = make_backend(solver, p.n, p.n_eq, p.n_in, **options)
            refused = plain.solve(p)
            assert not refused.found and refused.status == 'soft_rows_unsupported'


def test_daqp_warm_start_follows_a_changing_problem() -> None:
    """One DaqpBackend solving a sequence of slowly changing problems (active set changing
    along the way) gives, every time, the solution of a fresh backend to 1e-9."""
    rng = np.random.default_rng(5)
    p, rows = soft_problem(rng)
    warm = make_backend('daqp', p.n, p.n_eq, p.n_in, soft_rows=rows)
    changes = 0
    previous = None
    q_base, direction = p.q.copy(), rng.normal(size=p.n)
    p.u[5] = np.inf
    free = make_backend('daqp', p.n, p.n_eq, p.n_in, soft_rows=rows).solve(p)
    u5 = p.C[5] @ free.x  # where row 5 would sit without its upper bound
    for step in range(40):
        p.q[:] = q_base + 0.2 * np.sin(step / 4.0) * direction
        p.u[5] = u5 + 0.5 * np.sin(step / 3.0)  # hard row 5 cuts in and out
        a = warm.solve(p)
        b = make_backend('daqp', p.n, p.n_eq, p.n_in, soft_rows=rows).solve(p)
        assert a.found and b.found
        np.testing.assert_allclose(a.x, b.x, atol=1e-9)
        if previous is not None and not np.array_equal(previous, a.active_in):
            changes += 1
        previous = a.active_in.copy()
    assert changes > 0


def test_unknown_solver_is_a_config_error() -> None:
    """An unknown qp_solver fails at construction (ConfigError), not at the first tick."""
    with pytest.raises(ConfigError):
        TaskQp(TaskQpConfig(solver='nope'), -np.ones(K), np.ones(K))


# -- plug-in ----------------------------------------------------------------------------------


def test_controller_qp_mode_closed_loop(model: RobotModel) -> None:
    """ControllerCore in qp mode with RShSag failed (no limit active): its ẍ′ is the minimiser
    of eq. 28 from the normal equations with dense inverses, for ẍ* of eq. 11 and
    q̈₀ = −k_vj q̇ computed here (1e-8 m/s²); its torque is eq. 16 of the plain NumPy
    reference at that ẍ′ (1e-9 N·m), 0 on RShSag; and the arm's acceleration under it
    (Pinocchio's ABA) is ẍ′ + ẍ_u2 + J̇q̇ to 1e-8 m/s², the closed loop stated in
    uosc_ros.task_qp, and the published prediction."""
    config = load_controller_config(mode='qp')
    core = ControllerCore(config)
    mask = np.zeros(K)
    mask[SHP] = 1.0
    core.set_fault_mask(mask)
    q, v = Q_NEAR_EQUILIBRIUM, np.full(K, 0.1)
    state = model.new_state()
    model.update(state, q, v)
    target = TaskTarget(state.x + np.array([0.0, 0.01, -0.01]))
    out = core.step(q, v, target)
    sol = out.solution
    assert isinstance(sol, TaskQpSolution) and sol.found and out.status is TickStatus.OK
    assert not sol.active_torque.any() and not out.saturated
    gains = config.osc
    x_dd_ref = task_reference(gains.kp, gains.kv, state.x, state.xd, target)
    q_dd_null = null_space_acceleration(gains.kpj, gains.kvj, q, v, q)  # posture: first q
    actuation = Actuation.from_mask(mask, K)
    terms = UnderactuatedOsc(1e-6).terms(state, actuation)
    case = Case(state, terms, x_dd_ref, q_dd_null)
    h_a, h_u = np.array(config.task_qp.h_a), np.array(config.task_qp.h_u)
    x_dd = normal_equations(case, h_a, h_u)
    np.testing.assert_allclose(out.x_dd_cmd, x_dd, rtol=0, atol=1e-8)
    explicit = ExplicitTerms.of(state.A, state.J, actuation.unactuated)
    tau16 = osc_torque(explicit, state.A, state.h, out.x_dd_cmd, q_dd_null)
    np.testing.assert_allclose(out.tau, tau16, rtol=0, atol=1e-9)
    assert out.tau[SHP] == 0.0
    measured = state.J @ model.forward_dynamics(q, v, out.tau) + state.jdot_qdot
    np.testing.assert_allclose(measured, x_dd + terms.x_u2 + state.jdot_qdot, atol=1e-8)
    np.testing.assert_allclose(out.decomposition.x_dd_predicted, measured, atol=1e-8)
