"""Tests of the recovery plan, its receding-horizon session and the 1 kHz tracking law
(uosc_ros.reactions.recovery_planner, .receding; uosc_ros.core.plan_tracking).

Independent references: an RK4 integrator on Pinocchio's ABA written here (the plan comes
from Crocoddyl), the equilibrium search's own conditions, and the pybullet emulator for the
closed loop (re-plans are installed at fixed simulated times, so the tests do not depend on
the machine's speed).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pinocchio as pin
import pytest

from uosc_ros.config import ControllerConfig, DynamicsQpConfig, FaultPlanConfig
from uosc_ros.core.controller import ControllerCore
from uosc_ros.core.plan_tracking import PlanTracker
from uosc_ros.core.recovery_plan import RecoveryPlan
from uosc_ros.emulator.arm import ArmEmulator
from uosc_ros.emulator.config import EmulatorConfig
from uosc_ros.errors import MalformedInputError
from uosc_ros.model import RobotModel
from uosc_ros.osc.terms import UnderactuatedOsc
from uosc_ros.reactions.equilibrium import EquilibriumQuery
from uosc_ros.reactions.equilibrium_search import EquilibriumFinder
from uosc_ros.reactions.receding import (
    RecoveryGoal,
    RecoveryLaw,
    RecoverySession,
    recovery_law,
)
from uosc_ros.reactions.recovery_planner import RecoveryPlanner
from uosc_ros.reactions.recovery_settings import PlanRequest, PlanStatus, RecoveryPlanSettings
from uosc_ros.resources import urdf_path
from uosc_ros.types import Actuation, TaskTarget

Q0 = np.array([0.56, -0.2, 0.0, -1.0, 0.0, 0.0, 0.0])  # [rad]
WRIST_PITCH = 5  # RWrj1
SETTINGS = RecoveryPlanSettings(horizon=1.5, limit_weight=1e3)
QP = DynamicsQpConfig(task_weight=(100.0, 100.0, 100.0))


@pytest.fixture(scope='module')
def model() -> RobotModel:
    return RobotModel(urdf_path(), 'RBall')


@pytest.fixture(scope='module')
def failed() -> np.ndarray:
    una = np.zeros(7, dtype=bool)
    una[WRIST_PITCH] = True
    return una


@pytest.fixture(scope='module')
def plan(model: RobotModel, failed: np.ndarray) -> RecoveryPlan:
    target = model.ee_position(Q0)
    eq = EquilibriumFinder(model).find(EquilibriumQuery(failed, Q0, target)).best
    assert eq is not None
    result = RecoveryPlanner(model, SETTINGS).plan(
        PlanRequest(Q0, np.zeros(7), 0.0, failed, eq.q, target)
    )
    assert result.status.has_plan and result.plan is not None
    return result.plan


def _rk4(model: RobotModel, x: np.ndarray, tau: np.ndarray, dt: float) -> np.ndarray:
    """One classic RK4 step of (q, q̇) under torque tau held over the step (ABA)."""
    k = model.nv
    data = model.model.createData()

    def f(s: np.ndarray) -> np.ndarray:
        return np.r_[s[k:], pin.aba(model.model, data, s[:k], s[k:], tau)]

    k1 = f(x)
    k2 = f(x + 0.5 * dt * k1)
    k3 = f(x + 0.5 * dt * k2)
    k4 = f(x + dt * k3)
    return x + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)


def test_plan_is_a_rollout_ending_at_the_equilibrium(
    model: RobotModel, failed: np.ndarray, plan: RecoveryPlan
) -> None:
    """The plan's states follow from its torques by RK4 on ABA (1e-8), the failed joint's
    torque is exactly 0, the others within f·τ_max, and the last state is the goal
    equilibrium at rest (2e-2 rad, 5e-2 rad/s) with the hand on the target (5 mm)."""
    assert np.all(plan.us[:, failed] == 0.0)
    bound = SETTINGS.torque_fraction * model.limits.effort
    assert np.all(np.abs(plan.us) <= bound + 1e-9)
    worst = max(
        float(np.max(np.abs(_rk4(model, plan.xs[i], plan.us[i], plan.dt) - plan.xs[i + 1])))
        for i in range(plan.knots)
    )
    assert worst < 1e-8
    np.testing.assert_allclose(plan.xs[-1, :7], plan.equilibrium, atol=2e-2)
    np.testing.assert_allclose(plan.xs[-1, 7:], 0.0, atol=5e-2)
    assert np.linalg.norm(model.ee_position(plan.xs[-1, :7]) - model.ee_position(Q0)) < 5e-3


def test_the_hold_law_after_the_plan_holds_the_equilibrium(
    model: RobotModel, failed: np.ndarray, plan: RecoveryPlan
) -> None:
    """After the plan's end its feedback law is the hold law Γ_e − K_∞(x − x_e): at the goal at
    rest it is Γ_e, exactly 0 on the failed joint and the gravity torque g(q_e) on the
    others (Pinocchio), and under it the arm is at rest there (ABA: |q̈| ≤ 1e-3 rad/s²,
    the equilibrium search's tolerance on the passive joint's gravity torque). A hold
    torque not zeroed on the failed joint asks the passive joint for its gravity torque."""
    assert np.all(plan.hold_torque[failed] == 0.0)
    gravity = model.gravity_torque(plan.equilibrium)
    np.testing.assert_allclose(plan.hold_torque[~failed], gravity[~failed], rtol=0, atol=1e-9)
    after = plan.t0 + plan.dt * plan.knots + 0.5
    tau = plan.feedback_torque(after, plan.equilibrium, np.zeros(7))
    np.testing.assert_allclose(tau, plan.hold_torque, rtol=0, atol=1e-12)
    qdd = pin.aba(model.model, model.model.createData(), plan.equilibrium, np.zeros(7), tau)
    assert np.max(np.abs(qdd)) <= 1e-3, qdd


def _deviation(
    model: RobotModel, plan: RecoveryPlan, kick: np.ndarray, law: Callable[..., np.ndarray]
) -> float:
    """|x − x_k| at the plan's end, rolled out by RK4 from x₀ + kick under ``law``."""
    x = plan.xs[0] + kick
    for i in range(plan.knots):
        tau = law(i, x)
        tau[plan.unactuated] = 0.0
        x = _rk4(model, x, tau, plan.dt)
    return float(np.max(np.abs(x - plan.xs[-1])))


def test_gains_stabilise_the_plan(model: RobotModel, plan: RecoveryPlan) -> None:
    """From a start 0.05 rad off on the failed joint, the plan's feedback law u_k − K_k(x − x_k)
    brings the state back to the plan's end (≤ 20 % of the kick) while the open-loop torques
    leave it swinging (> 50 %): the gains are those of the returned trajectory."""
    kick = np.zeros(14)
    kick[WRIST_PITCH] = 0.05
    closed = _deviation(
        model, plan, kick, lambda i, x: plan.us[i] - plan.gains[i] @ (x - plan.xs[i])
    )
    opened = _deviation(model, plan, kick, lambda i, x: plan.us[i].copy())
    assert closed < 0.2 * 0.05 < 0.5 * 0.05 < opened


@pytest.mark.parametrize(('cap', 'bound'), [(10, 0.5), (20, 2e-4)])
def test_a_plan_cut_by_its_iteration_cap_has_the_gains_of_its_own_trajectory(
    model: RobotModel, failed: np.ndarray, cap: int, bound: float
) -> None:
    """A plan stopped by its iteration cap carries the Riccati gains swept at the trajectory
    it returns, not the solver's last ones (computed one step earlier, at the trajectory
    before the last step). Rolled out by RK4 from x₀ + 0.05 rad on the failed joint under
    u_k − K_k(x − x_k), it ends within ``bound`` of its last state: 0.5 rad while its
    trajectory still has gaps (10 iterations; the stale gains end 3.8 rad off), 2e-4 rad
    once it is a rollout (20 iterations; stale: 9e-4, fresh: 4e-5)."""
    target = model.ee_position(Q0)
    eq = EquilibriumFinder(model).find(EquilibriumQuery(failed, Q0, target)).best
    assert eq is not None
    result = RecoveryPlanner(model, SETTINGS).plan(
        PlanRequest(Q0, np.zeros(7), 0.0, failed, eq.q, target, max_iterations=cap)
    )
    assert result.status is PlanStatus.ITERATION_CAP and result.plan is not None
    plan = result.plan
    kick = np.zeros(14)
    kick[WRIST_PITCH] = 0.05
    closed = _deviation(
        model, plan, kick, lambda i, x: plan.us[i] - plan.gains[i] @ (x - plan.xs[i])
    )
    assert closed < bound


def test_tracker_reproduces_the_feedback_law_inside_the_limits(
    model: RobotModel, failed: np.ndarray, plan: RecoveryPlan
) -> None:
    """Where no limit row is active, the tracking QP returns the plan's feedback torque to
    1e-4 N·m (the QP's regularisation w_r‖q̈‖², w_r/w_p = 1e-6, biases q̈ by that relative
    amount), exactly 0 on the failed joint; the direct law returns it exactly."""
    effort = model.limits.effort
    tracker = PlanTracker(QP, model, -effort, effort)
    state = model.new_state()
    t = 0.25
    _, x_ref = plan.reference(t)
    q, v = x_ref[:7] + 0.003, x_ref[7:] - 0.01
    model.update(state, q, v)
    expected = np.clip(plan.feedback_torque(t, q, v), -effort, effort)
    terms = UnderactuatedOsc().terms(state, Actuation.from_mask(failed.astype(float), 7))
    out = tracker.track(plan, t, state, terms)
    assert out.solution is not None and out.solution.found
    assert not out.solution.active_position.any() and not out.solution.active_velocity.any()
    np.testing.assert_allclose(out.tau, expected, atol=1e-4)
    assert out.tau[WRIST_PITCH] == 0.0
    np.testing.assert_allclose(tracker.direct(plan, t, state).tau, expected, atol=1e-12)


def _closed_loop(
    model: RobotModel,
    failed: np.ndarray,
    target: np.ndarray,
    push: tuple[float, float, np.ndarray] | None,
    seconds: float,
) -> tuple[RecoverySession, list[float], np.ndarray, np.ndarray, int, int]:
    """The pybullet arm failed at t = 0, tracking the session's plans; a re-plan from the
    measured state every 0.1 s, installed 0.05 s later (a failed one leaves the last plan).
    Returns the session, the hand error every 10 ms, the final q and q̇, the ticks with an
    actuated joint on a stop and the failed re-plans."""
    effort = model.limits.effort
    tracker = PlanTracker(QP, model, -effort, effort)
    session = RecoverySession(RecoveryPlanner(model, SETTINGS), EquilibriumFinder(model))
    plan = session.start(Q0, np.zeros(7), 0.0, failed, lambda t: target).plan
    assert plan is not None
    actuation = Actuation.from_mask(failed.astype(float), 7)
    osc, terms = UnderactuatedOsc(), None
    state = model.new_state()
    emu = ArmEmulator(EmulatorConfig(initial_q=tuple(Q0), watchdog_steps=0))
    errors, contacts, pending, failures = [], 0, None, 0
    try:
        emu.fail_joint(model.joint_names[int(np.flatnonzero(failed)[0])])
        for i in range(int(round(seconds / 1e-3))):
            t = i * 1e-3
            if push is not None:
                emu.set_external_force(push[2] if push[0] <= t < push[1] else np.zeros(3))
            m = emu.measure()
            if pending is not None and t >= pending[0] - 1e-9:
                plan, pending = pending[1], None
            if i % 100 == 99:
                result = session.replan(m.q, m.v, t)
                if result.plan is None:  # a failed re-plan leaves the last plan in force
                    failures += 1
                else:
                    pending = (t + 0.05, result.plan)
            model.update(state, m.q, m.v)
            terms = osc.terms(state, actuation, terms)
            out = tracker.track(plan, t, state, terms)
            assert out.tau[failed][0] == 0.0 and np.all(np.abs(out.tau) <= effort + 1e-9)
            emu.set_command(out.tau)
            emu.step()
            q, _ = emu.true_q_v()
            contacts += int(np.any(emu.limit_contacts(q)[~failed]))
            if i % 10 == 0:
                errors.append(float(np.linalg.norm(emu.ee_position() - target)))
        q, v = emu.true_q_v()
    finally:
        emu.close()
    return session, errors, q, v, contacts, failures


def test_replanning_converges_after_a_push(model: RobotModel, failed: np.ndarray) -> None:
    """A 15 N push at the hand for 0.15 s, 0.6 s after the wrist-pitch failure, moves it
    more than 1 cm; re-planning from the measured state (every re-plan succeeding) brings it
    back within 5 mm by 2.5 s, with no actuated joint on a stop."""
    target = model.ee_position(Q0)
    push = (0.6, 0.75, np.array([0.0, 15.0, 0.0]))
    session, errors, _, _, contacts, failures = _closed_loop(model, failed, target, push, 2.5)
    assert max(errors[60:90]) > 0.01
    assert errors[-1] < 5e-3
    assert contacts == 0 and failures == 0
    assert session.status is not None and session.status.goal is RecoveryGoal.TARGET


def test_degradation_holds_still_when_the_target_is_out_of_reach(
    model: RobotModel, failed: np.ndarray
) -> None:
    """A target 1.5 m away gives e* far above the threshold: the goal becomes the nearest
    equilibrium, the plan drops the hand task, and the arm comes to rest there (every joint
    below 0.05 rad/s and within 0.05 rad of it after 3 s) with no actuated joint on a stop."""
    target = model.ee_position(Q0) + np.array([1.5, 0.0, 0.0])
    session, _, q, v, contacts, _ = _closed_loop(model, failed, target, None, 3.0)
    assert session.status is not None
    assert session.status.goal is RecoveryGoal.NEAREST
    assert session.status.e_star > session.settings.unreachable_error
    assert np.max(np.abs(v)) < 0.05
    np.testing.assert_allclose(q, session.status.equilibrium.q, atol=0.05)
    assert contacts == 0


def test_bad_requests_are_errors(model: RobotModel, failed: np.ndarray) -> None:
    """Non-finite states and targets, wrong shapes and a request without a failed joint are
    MalformedInputErrors, raised before any solve."""
    planner = RecoveryPlanner(model, SETTINGS)
    target = model.ee_position(Q0)
    bad_q = Q0.copy()
    bad_q[0] = np.nan
    with pytest.raises(MalformedInputError):
        planner.plan(PlanRequest(bad_q, np.zeros(7), 0.0, failed, Q0, target))
    with pytest.raises(MalformedInputError):
        planner.plan(PlanRequest(Q0[:6], np.zeros(7), 0.0, failed, Q0, target))
    with pytest.raises(MalformedInputError):
        planner.plan(PlanRequest(Q0, np.zeros(7), 0.0, np.zeros(7, bool), Q0, target))


def test_a_goal_on_a_stop_is_left_to_the_dynamics_qp(model: RobotModel) -> None:
    """After a shoulder-roll failure at q0 the goal rests RShLat on its stop: the session makes
    no plan and calls for the STOP law, the dynamics QP alone (the core's law), which lands the
    joint on its stop and holds the hand within 5 mm after 1.5 s, with 0 N·m on RShLat, every
    torque within its limits and no actuated joint on a stop."""
    una = np.zeros(7, dtype=bool)
    una[1] = True
    target = model.ee_position(Q0)
    session = RecoverySession(RecoveryPlanner(model, SETTINGS), EquilibriumFinder(model))
    start = session.start(Q0, np.zeros(7), 0.0, una, lambda t: target)
    assert start.status is PlanStatus.STOP_GOAL and start.plan is None
    assert recovery_law(session.status, None) is RecoveryLaw.STOP
    config = ControllerConfig(
        mode='dynamics_qp', dynamics_qp=QP, fault_plan=FaultPlanConfig(enabled=False)
    )
    core = ControllerCore(config, model)
    core.set_fault_mask(una.astype(float))
    effort = model.limits.effort
    emu = ArmEmulator(EmulatorConfig(initial_q=tuple(Q0), watchdog_steps=0))
    contacts = 0
    try:
        emu.fail_joint('RShLat')
        for i in range(1500):
            m = emu.measure()
            tau = core.step(m.q, m.v, TaskTarget(target), i * 1e-3).tau
            assert tau[1] == 0.0 and np.all(np.abs(tau) <= effort + 1e-9)
            emu.set_command(tau)
            emu.step()
            q, _ = emu.true_q_v()
            contacts += int(np.any(emu.limit_contacts(q)[~una]))
        error = float(np.linalg.norm(emu.ee_position() - target))
    finally:
        emu.close()
    assert q[1] >= model.limits.upper[1] - 2e-3  # resting on its stop
    assert error < 5e-3
    assert contacts == 0


def test_feedback_at_the_knots_is_the_plan(plan: RecoveryPlan) -> None:
    """Re-timed to a start that is not a multiple of dt (t0 = 0.3 s, as at a failure), the
    feedback law at t0 + i·dt (computed in floating point) on the plan's own state x_i is
    exactly the planned torque Γ_i: the knot is not taken for the end of knot i − 1."""
    from dataclasses import replace

    retimed = replace(plan, t0=0.3)
    for i in range(plan.knots):
        x = plan.xs[i]
        tau = retimed.feedback_torque(0.3 + i * plan.dt, x[:7], x[7:])
        np.testing.assert_allclose(tau, plan.us[i], rtol=0.0, atol=1e-9)


def test_compiled_feedback_torque_is_the_plans_feedback_clipped() -> None:
    """``clipped_feedback_torque`` (the 1 kHz path's compiled feedback law) equals
    ``RecoveryPlan.feedback_torque`` clipped to the limits with the failed joints at 0, to
    1e-12 N·m, on a random plan (no solve: random knots, torques and gains) at times
    before the start, exactly on knots, between knots and after the end, with limits
    tight enough that some torques are clipped; its flag says whether the clip changed a
    torque."""
    from uosc_ros.core.plan_tracking import clipped_feedback_torque, feedback_arrays

    rng = np.random.default_rng(5)
    k, n = 7, 20
    unactuated = np.zeros(k, dtype=bool)
    unactuated[[2, 5]] = True
    us = rng.normal(0.0, 5.0, (n, k))
    us[:, unactuated] = 0.0
    gains = rng.normal(0.0, 2.0, (n, k, 2 * k))
    gains[:, unactuated, :] = 0.0
    hold_gain = rng.normal(0.0, 2.0, (k, 2 * k))
    hold_gain[unactuated] = 0.0
    plan = RecoveryPlan(
        t0=0.3, dt=0.01, xs=rng.normal(0.0, 0.5, (n + 1, 2 * k)), us=us, gains=gains,
        unactuated=unactuated, equilibrium=rng.normal(0.0, 0.5, k),
        hold_torque=np.where(unactuated, 0.0, rng.normal(0.0, 5.0, k)), hold_gain=hold_gain,
        cost=0.0, iterations=0, solve_time=0.0, converged=True,
    )  # fmt: skip
    arrays = feedback_arrays(plan)
    limit = np.full(k, 12.0)
    times = [0.0, 0.3, *(0.3 + i * 0.01 for i in range(n)), 0.3047, 0.4999, 0.5, 0.7]
    out = np.zeros(k)
    clipped_any = 0
    for t in times:
        q, v = rng.normal(0.0, 0.5, k), rng.normal(0.0, 1.0, k)
        raw = plan.feedback_torque(t, q, v)
        expected = np.clip(raw, -limit, limit)
        expected[unactuated] = 0.0
        saturated = clipped_feedback_torque(t, arrays, (q, v), (-limit, limit), out)
        np.testing.assert_allclose(out, expected, rtol=0.0, atol=1e-12)
        assert np.all(out[unactuated] == 0.0)
        assert saturated == bool(np.any(expected != raw)), t
        clipped_any += int(saturated)
    assert 0 < clipped_any < len(times)  # both branches of the flag were exercised


def test_a_recovery_plan_known_late_is_retimed_to_where_the_arm_is_on_it() -> None:
    """A plan whose knots (every 10 ms) carry a joint swinging from rest with constant
    acceleration: a state taken from its own reference 23 ms in is found 23 ms in (1 ms
    grid) at distance 0; a state 0.6 rad/s off the plan on a healthy joint is 1.2
    tolerances of 0.5 rad/s off it; one past the window is more than a tolerance off. At
    the plan's start state the answer is τ = 0 (the on-time case is unchanged)."""
    from uosc_ros.core.recovery_plan import RecoveryPlan

    k, n, dt, acc = 2, 20, 0.01, 30.0
    t = np.arange(n + 1) * dt
    xs = np.zeros((n + 1, 2 * k))
    xs[:, 0] = 0.5 * acc * t**2  # the failed joint falls
    xs[:, k] = acc * t
    plan = RecoveryPlan(
        t0=1.0, dt=dt, xs=xs, us=np.zeros((n, k)), gains=np.zeros((n, k, 2 * k)),
        unactuated=np.array([True, False]), equilibrium=np.zeros(k), hold_torque=np.zeros(k),
        hold_gain=np.zeros((k, 2 * k)), cost=0.0, iterations=0, solve_time=0.0,
        converged=True,
    )  # fmt: skip
    _, x23 = plan.reference(1.023)
    tolerance = (0.02, 0.5)
    tau, d = plan.nearest(x23[:k], x23[k:], tolerance, 0.1)
    assert tau == pytest.approx(0.023) and d <= 1e-9
    assert plan.nearest(xs[0, :k], xs[0, k:], tolerance, 0.1) == (0.0, 0.0)
    off = x23[k:] + np.array([0.0, 0.6])
    assert plan.nearest(x23[:k], off, tolerance, 0.1)[1] == pytest.approx(0.6 / 0.5)
    _, x150 = plan.reference(1.15)
    assert plan.nearest(x150[:k], x150[k:], tolerance, 0.1)[1] > 1.0


def test_a_failure_a_few_ms_late_is_not_retimed_to_where_the_plan_swings_as_fast() -> None:
    """``locate_late`` on a plan whose failed joint swings from rest at 4 rad/s² and whose
    healthy joint starts at 20 rad/s² (the plan's reaction from its first tick). The arm 1 ms
    after a failure known that late: the failed joint at 0.1 rad/s (free fall under the held
    torques, 25 × the plan's), the healthy joint still at rest. The failed joint's swing alone
    matches the plan ~20 ms in, where the healthy joint is 0.8 tolerances off; the whole arm is
    within the tolerances of the plan at τ ≤ 5 ms, and that τ is taken. With the healthy
    joint 1 rad/s off the plan (2 tolerances: no τ has the whole arm within them) the
    failed joint's swing decides, as before."""
    from uosc_ros.core.reaction import Reaction, ReactionQuery
    from uosc_ros.reactions.late_failure import locate_late

    k, n, dt, a_failed, a_healthy = 2, 30, 0.01, 4.0, 20.0
    t = np.arange(n + 1) * dt
    xs = np.zeros((n + 1, 2 * k))
    xs[:, 0], xs[:, k] = 0.5 * a_failed * t**2, a_failed * t
    xs[:, 1], xs[:, k + 1] = 0.5 * a_healthy * t**2, a_healthy * t
    una = np.array([True, False])
    plan = RecoveryPlan(
        t0=1.0, dt=dt, xs=xs, us=np.zeros((n, k)), gains=np.zeros((n, k, 2 * k)),
        unactuated=una, equilibrium=np.zeros(k), hold_torque=np.zeros(k),
        hold_gain=np.zeros((k, 2 * k)), cost=0.0, iterations=0, solve_time=0.0,
        converged=True,
    )  # fmt: skip
    x = np.zeros(3)
    rest = Reaction(b'', np.zeros(k), np.zeros(k), x, 1.0, None, None, 0.0, recovery_plan=plan)
    tolerance = (0.02, 0.5)
    q = np.array([0.5 * 100.0 * 1e-6, 0.0])  # 1 ms of free fall at 100 rad/s²
    v = np.array([0.1, 0.0])
    late = locate_late(rest, ReactionQuery(q, v, x, q, una, 1.001), tolerance, 1e-3)
    assert late is not None and late.distance <= 1.0
    assert late.late <= 0.005, late
    swing_only = plan.nearest(q, v, tolerance, 0.2, una)[0]
    assert swing_only >= 0.015  # (20 ms: its position lags, its velocity matches at 25)
    held = np.array([0.1, -1.0])  # the healthy joint 1 rad/s off every τ's reference
    off = locate_late(rest, ReactionQuery(q, held, x, q, una, 1.001), tolerance, 1e-3)
    assert off is not None and off.distance > 1.0
    assert off.late == pytest.approx(swing_only, abs=1e-9)


def test_compiled_feedback_torque_is_zero_on_failed_joints_whatever_the_plan() -> None:
    """``clipped_feedback_torque`` gives exactly 0 N·m on a failed joint even for a plan whose
    torques and gains on that joint are not zero (the planner zeroes them; the 1 kHz law
    does not rely on it), before the end and after it (the hold law), and the actuated
    joints' torques are those of the same plan with the failed rows zeroed. Breaking the
    zero: the failed joint gets the plan's torque for it, clipped to its limit."""
    from uosc_ros.core.plan_tracking import clipped_feedback_torque, feedback_arrays

    rng = np.random.default_rng(7)
    k, n = 7, 10
    unactuated = np.zeros(k, dtype=bool)
    unactuated[[1, 4]] = True
    plan = RecoveryPlan(
        t0=0.0, dt=0.01, xs=rng.normal(0.0, 0.5, (n + 1, 2 * k)),
        us=rng.normal(0.0, 5.0, (n, k)), gains=rng.normal(0.0, 2.0, (n, k, 2 * k)),
        unactuated=unactuated, equilibrium=rng.normal(0.0, 0.5, k),
        hold_torque=rng.normal(0.0, 5.0, k), hold_gain=rng.normal(0.0, 2.0, (k, 2 * k)),
        cost=0.0, iterations=0, solve_time=0.0, converged=True,
    )  # fmt: skip
    arrays = feedback_arrays(plan)
    zeroed = list(arrays)
    for i in (3, 4):  # us, gains: the failed joints' rows
        zeroed[i] = arrays[i].copy()
        zeroed[i][:, unactuated] = 0.0
    zeroed[7] = np.where(unactuated, 0.0, arrays[7])  # hold torque
    zeroed[8] = arrays[8].copy()
    zeroed[8][unactuated] = 0.0  # hold gain
    limits = (np.full(k, -50.0), np.full(k, 50.0))
    out, expected = np.zeros(k), np.zeros(k)
    for t in (0.0, 0.035, 0.05, 0.2):
        q, v = rng.normal(0.0, 0.5, k), rng.normal(0.0, 1.0, k)
        clipped_feedback_torque(t, arrays, (q, v), limits, out)
        clipped_feedback_torque(t, tuple(zeroed), (q, v), limits, expected)
        assert np.all(out[unactuated] == 0.0), t
        np.testing.assert_array_equal(out, expected)
        assert np.all(out[~unactuated] != 0.0)


def test_a_re_plan_whose_cost_jumps_is_refused_and_the_plan_in_force_stays(
    model: RobotModel,
) -> None:
    """The elbow's plan from rest at q₀ (t = 0), re-planned at t = 0.1 s from q₀ still at
    rest: the plan's closed-loop rollout from there leaves its velocity bounds, so the
    re-plan starts from the shifted plan, and its default 3 iterations end at a cost above
    ``REPLAN_COST_JUMP`` × max(the plan's, ``REPLAN_COST_FLOOR``) (millions: limits
    crossed). It is refused (``DIVERGED``), the plan in force and the goal stay. That the
    refusal is right is checked independently: 50 iterations from the same state and guess
    (another session) end at a cost below the floor."""
    from uosc_ros.reactions.receding import REPLAN_COST_FLOOR, REPLAN_COST_JUMP

    una = np.zeros(7, dtype=bool)
    una[3] = True  # RElbj
    target = model.ee_position(Q0)
    sessions = [
        RecoverySession(RecoveryPlanner(model, RecoveryPlanSettings()), EquilibriumFinder(model))
        for _ in range(2)
    ]
    for session in sessions:
        assert session.start(Q0, np.zeros(7), 0.0, una, lambda t: target).plan is not None
    refused, solved = sessions
    in_force, status = refused.plan, refused.status
    assert in_force is not None
    result = refused.replan(Q0, np.zeros(7), 0.1)
    assert result.status is PlanStatus.DIVERGED and result.plan is None, result
    assert (
        result.failed
        and f'> {REPLAN_COST_JUMP * max(in_force.cost, REPLAN_COST_FLOOR):.3g}' in result.detail
    )
    assert refused.plan is in_force and refused.status is status
    longer = solved.replan(Q0, np.zeros(7), 0.1, 50)
    assert longer.plan is not None and longer.plan.cost < REPLAN_COST_FLOOR, longer
