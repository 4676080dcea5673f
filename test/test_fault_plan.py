"""Tests of the fault plan (uosc_ros.reactions) and of dynamics_qp tracking it.

Independent references: Pinocchio's ABA integrated here (the plan comes from Crocoddyl's
solver), the URDF limits, and the pybullet emulator for the closed loop.
"""

from __future__ import annotations

import itertools
from dataclasses import replace

import numpy as np
import pinocchio as pin
import pytest

from uosc_ros.config import ControllerConfig, FaultPlanConfig, load_controller_config
from uosc_ros.core.controller import ControllerCore
from uosc_ros.core.reaction import JointPlan, ReactionQuery
from uosc_ros.errors import ConfigError
from uosc_ros.experiments.compare import run_case
from uosc_ros.experiments.compare_spec import load_compare_spec
from uosc_ros.experiments.runner import controller_config
from uosc_ros.experiments.scenarios import RunSpec
from uosc_ros.factory import build_core
from uosc_ros.model import RobotModel
from uosc_ros.reactions.planner import FaultPlanner
from uosc_ros.reactions.policy import ReactionPolicy
from uosc_ros.reactions.rollout import ROLLOUT_DT, rollout, stop_impacts
from uosc_ros.reactions.sources import InlineReactions
from uosc_ros.types import TaskTarget

pytestmark = [pytest.mark.slow]

Q0 = np.array([0.56, -0.2, 0.0, -1.0, 0.0, 0.0, 0.0])  # [rad] paper-notes' start posture
SHY = 2  # RShYaw
# This module tests today's plan (fault_plan.kind: plan) with the hand-task weights its
# figures were measured with (the configuration's default before the recovery became it).
PLAN = {'kind': 'plan'}
WEIGHTS = {'task_weight': (1.0, 100.0, 100.0)}


@pytest.fixture(scope='module')
def config() -> ControllerConfig:
    return load_controller_config(
        mode='dynamics_qp', fault_plan={'enabled': True, 'kind': 'plan'}, dynamics_qp=WEIGHTS
    )


@pytest.fixture(scope='module')
def model(config: ControllerConfig) -> RobotModel:
    return RobotModel(config.resolved_urdf(), config.ee_frame, list(config.joints))


@pytest.fixture(scope='module')
def shy_plan(model: RobotModel) -> JointPlan:
    una = np.zeros(model.nv, dtype=bool)
    una[SHY] = True
    return FaultPlanner(model).plan(Q0, np.zeros(model.nv), model.ee_position(Q0), una)


# Explicit Runge-Kutta methods on (q, q̇) as Butcher tableaux (stage coefficients a_ij,
# weights b_j): the explicit midpoint rule, Heun's third-order method, the classic RK4.
RUNGE_KUTTA: dict[str, tuple[list[list[float]], list[float]]] = {
    'rk2': ([[], [0.5]], [0.0, 1.0]),
    'rk3': ([[], [1 / 3], [0.0, 2 / 3]], [0.25, 0.0, 0.75]),
    'rk4': ([[], [0.5], [0.0, 0.5], [0.0, 0.0, 1.0]], [1 / 6, 1 / 3, 1 / 3, 1 / 6]),
}


def _step(model: RobotModel, integrator: str, q: np.ndarray, v: np.ndarray, tau: np.ndarray,
          dt: float) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """One step of the plan's integrator, written here on Pinocchio's ABA (torque held)."""

    def f(q: np.ndarray, v: np.ndarray) -> np.ndarray:
        return np.asarray(pin.aba(model.model, model.data, q, v, tau))

    if integrator == 'euler':  # semi-implicit: q moves with the new v
        v1 = v + dt * f(q, v)
        return q + dt * v1, v1
    stages, weights = RUNGE_KUTTA[integrator]
    kq: list[np.ndarray] = []
    kv: list[np.ndarray] = []
    for row in stages:
        qi = q + dt * sum((a * k for a, k in zip(row, kq, strict=False)), np.zeros_like(q))
        vi = v + dt * sum((a * k for a, k in zip(row, kv, strict=False)), np.zeros_like(v))
        kq.append(vi)
        kv.append(f(qi, vi))
    return (
        q + dt * sum(b * k for b, k in zip(weights, kq, strict=True)),
        v + dt * sum(b * k for b, k in zip(weights, kv, strict=True)),
    )


@pytest.mark.parametrize('integrator', ['rk4', 'rk3', 'rk2', 'euler'])
def test_plan_is_a_rollout_of_its_torques(model: RobotModel, integrator: str) -> None:
    """The plan's states follow from its torques by steps of its integrator written here
    on Pinocchio's ABA (to 1e-9; each Runge-Kutta order from its own Butcher tableau), and
    the failed joint's planned torque is exactly 0. (A plan integrated with another scheme
    than configured, or a wrong tableau, misses by ~dt^p.)"""
    una = np.zeros(model.nv, dtype=bool)
    una[SHY] = True
    # (the Euler plan converges over the 1.5 s horizon, not over 0.5 s)
    settings = FaultPlanConfig(
        horizon=1.5 if integrator == 'euler' else 0.5, integrator=integrator
    )
    plan = FaultPlanner(model, settings).plan(Q0, np.zeros(7), model.ee_position(Q0), una)
    assert plan.converged
    assert np.all(plan.tau[:, SHY] == 0.0)
    np.testing.assert_allclose(plan.q[0], Q0)
    worst = 0.0
    for i in range(plan.tau.shape[0]):
        q, v = _step(model, integrator, plan.q[i], plan.v[i], plan.tau[i], plan.dt)
        worst = max(worst, float(np.max(np.abs(q - plan.q[i + 1]))))
        worst = max(worst, float(np.max(np.abs(v - plan.v[i + 1]))))
    np.testing.assert_allclose(plan.a, np.diff(plan.v, axis=0) / plan.dt)
    assert worst < 1e-9, worst


def test_plan_holds_the_hand_inside_the_limits(model: RobotModel, shy_plan: JointPlan) -> None:
    """Along the ShY plan the hand stays within 5 mm of the start point (RMS under 1 mm),
    the actuated joints stay inside their position limits and q̇_max, and their torque
    inside the effort limits; the failed yaw swings far (over 1.5 rad)."""
    plan = shy_plan
    target = model.ee_position(Q0)
    err = np.array([np.linalg.norm(model.ee_position(q) - target) for q in plan.q])
    assert err.max() < 5e-3 and np.sqrt(np.mean(err**2)) < 1e-3, err.max()
    lim = model.limits
    act = np.arange(model.nv) != SHY
    assert np.all(plan.q[:, act] >= lim.lower[act]) and np.all(plan.q[:, act] <= lim.upper[act])
    assert np.all(np.abs(plan.v[:, act]) <= lim.velocity[act])
    assert np.all(np.abs(plan.tau) <= lim.effort + 1e-9)
    assert np.ptp(plan.q[:, SHY]) > 1.5


def test_plan_with_per_knot_targets_follows_them(model: RobotModel) -> None:
    """Hand targets given per knot (a 2 cm line over the 0.5 s horizon) are targets of their
    own knots: the planned hand is within 3 mm of each knot's target (RMS below 1.5 mm),
    and so ends 2 cm from where it started, while the same plan for the start point held
    ends within 3 mm of it. Through the policy, a preview of that line gives the same plan
    (its targets are the preview at the knot times). (Targets put on the wrong knots, or
    only the first used, would leave the hand centimetres off.)"""
    una = np.zeros(model.nv, dtype=bool)
    una[SHY] = True
    settings = FaultPlanConfig(horizon=0.5)
    planner = FaultPlanner(model, settings)
    x0 = model.ee_position(Q0)
    along = np.linspace(0.0, 1.0, planner.n_knots + 1)
    line = x0 + np.outer(along, [0.0, 0.02, 0.0])
    plan = planner.plan(Q0, np.zeros(7), line, una, t0=2.0)
    hand = np.array([model.ee_position(q) for q in plan.q])
    err = np.linalg.norm(hand - line, axis=1)
    assert err.max() < 3e-3 and np.sqrt(np.mean(err**2)) < 1.5e-3, err.max()
    assert np.linalg.norm(hand[-1] - x0) > 0.015
    held = planner.plan(Q0, np.zeros(7), x0, una)
    assert np.linalg.norm(model.ee_position(held.q[-1]) - x0) < 3e-3
    config = load_controller_config(
        mode='dynamics_qp', fault_plan={'horizon': 0.5, 'kind': 'plan'}, dynamics_qp=WEIGHTS
    )
    policy = ReactionPolicy(replace(config, fault_plan=replace(config.fault_plan, select=False)))

    def preview(t: float) -> TaskTarget:
        return TaskTarget(x0 + np.array([0.0, 0.02, 0.0]) * (t - 2.0) / settings.horizon)

    reaction = policy.react(ReactionQuery(Q0, np.zeros(7), x0, Q0, una, 2.0), preview)
    assert reaction.plan is not None
    np.testing.assert_allclose(reaction.plan.q, plan.q, rtol=0, atol=1e-9)


def test_a_plan_cut_by_its_iteration_cap_is_flagged_and_still_judged(model: RobotModel) -> None:
    """A ShY plan cut at 1 box-FDDP iteration says so (converged False, 1 iteration) and is
    indeed not a rollout of its torques (a gap above 1e-6 against the RK4 step written
    here), while its torques keep the box (within the effort limits, 0 on ShY). The
    rollouts judge it like any plan: kept with gain 1 when they predict it beats the QP
    alone, and not with a gain below its predicted ratio. (A plan flagged converged here,
    or kept against the rollouts' verdict, fails.)"""
    una = np.zeros(model.nv, dtype=bool)
    una[SHY] = True
    x0 = model.ee_position(Q0)
    settings = FaultPlanConfig(horizon=0.5, iterations=1)
    plan = FaultPlanner(model, settings).plan(Q0, np.zeros(7), x0, una)
    assert not plan.converged and plan.iterations == 1
    gap = max(
        float(np.max(np.abs(np.r_[_step(model, 'rk4', plan.q[i], plan.v[i], plan.tau[i],
                                        plan.dt)] - np.r_[plan.q[i + 1], plan.v[i + 1]])))
        for i in range(plan.tau.shape[0])
    )  # fmt: skip
    assert gap > 1e-6, gap
    assert np.all(np.abs(plan.tau) <= model.limits.effort) and np.all(plan.tau[:, SHY] == 0.0)
    base = load_controller_config(
        mode='dynamics_qp', fault_plan={'horizon': 0.5, 'kind': 'plan'}, dynamics_qp=WEIGHTS
    )
    query = ReactionQuery(Q0, np.zeros(7), x0, Q0, una, 0.0)
    kept = ReactionPolicy(replace(base, fault_plan=replace(settings, gain=1.0))).react(query)
    choice = kept.choice
    assert choice is not None and choice.rms_plan < choice.rms_qp
    assert choice.use_plan and kept.plan is not None and not kept.plan.converged
    gain = 0.5 * choice.rms_plan / choice.rms_qp
    refused = ReactionPolicy(replace(base, fault_plan=replace(settings, gain=gain))).react(query)
    assert refused.choice is not None and not refused.choice.use_plan and refused.plan is None
    assert refused.choice.rms_plan == pytest.approx(choice.rms_plan, rel=1e-12)


def test_sample_interpolates_and_holds_the_end() -> None:
    q = np.array([[0.0], [1.0], [3.0]])
    v = np.array([[0.0], [2.0], [4.0]])
    a = np.array([[10.0], [20.0]])
    plan = JointPlan(1.0, 0.5, q, v, a, np.zeros((2, 1)), np.zeros(1, bool), 0.0, 1, 0.0, True)
    out = [np.zeros(1) for _ in range(3)]
    plan.sample(1.75, *out)
    assert [o[0] for o in out] == [2.0, 3.0, 20.0]
    plan.sample(0.0, *out)  # before t0: the first sample
    assert [o[0] for o in out] == [0.0, 0.0, 10.0]
    plan.sample(5.0, *out)  # after the end: the last posture at rest
    assert [o[0] for o in out] == [3.0, 0.0, 0.0]
    assert plan.t_end == 2.0


@pytest.mark.parametrize(
    'settings',
    [
        {'horizon': 0.0},
        {'dt': 2.0, 'horizon': 1.0},
        {'iterations': 0},
        {'task_weight': -1.0},
        {'speed_fraction': 1.5},
        {'integrator': 'rk5'},
    ],
)
def test_bad_settings_are_config_errors(settings: dict[str, object]) -> None:
    """Each invalid plan setting is refused when the configuration is built."""
    with pytest.raises(ConfigError, match='fault_plan'):
        FaultPlanConfig(**settings)  # type: ignore[arg-type]


def test_non_finite_state_is_refused(model: RobotModel) -> None:
    una = np.zeros(model.nv, dtype=bool)
    una[SHY] = True
    q = Q0.copy()
    q[1] = np.nan
    with pytest.raises(ValueError, match='non-finite'):
        FaultPlanner(model, FaultPlanConfig(horizon=0.1)).plan(q, np.zeros(7), np.zeros(3), una)


def independent_impact(
    model: RobotModel, q: np.ndarray, v: np.ndarray, inertia_q: np.ndarray | None = None
) -> np.ndarray:
    """The inelastic impact of the joints on their stops, from Pinocchio's impulse dynamics
    (with the inertia at ``inertia_q`` if given, else at q).

    The linear complementarity problem solved by enumeration: of every set S of joints on a
    stop, the one whose impulses (``data.impulse_c``, v⁺ = q̇ + A⁻¹E_Sᵀλ) all push out of
    the stops while no other joint on a stop is left moving in; there is exactly one."""
    lo, hi = model.limits.lower, model.limits.upper
    side = (q >= hi).astype(float) - (q <= lo).astype(float)
    if not np.any(side * v > 0.0):
        return v.copy()
    on = [int(j) for j in np.flatnonzero(side)]
    data = model.model.createData()
    found = []
    for r in range(1, len(on) + 1):
        for held in itertools.combinations(on, r):
            rows = np.eye(model.nv)[list(held)]
            if inertia_q is None:
                after = np.array(pin.impulseDynamics(model.model, data, q, v, rows, 0.0))
            else:
                pin.crba(model.model, data, inertia_q)
                after = np.array(pin.impulseDynamics(model.model, data, v, rows, 0.0))
            pushes = np.all(side[list(held)] * np.array(data.impulse_c) <= 1e-12)
            free = [j for j in on if j not in held]
            if pushes and np.all(side[free] * after[free] <= 1e-12):
                found.append(after)
    assert len(found) == 1
    return found[0]


def test_stop_impact_on_two_joints_keeps_the_free_joints_momentum() -> None:
    """A two-joint arm, joint 0 arriving at its upper stop: the impulse acts on joint 0 alone,
    so joint 1's generalised momentum (A q̇)_1 = b q̇_0 + c q̇_1 is kept, which gives
    q̇⁺ = (0, q̇_1 + (b/c) q̇_0) by hand; kinetic energy is lost, not gained. Joints moving
    away from their stop or off it are not touched. (The joint's velocity zeroed alone,
    without the coupling, would leave q̇_1 unchanged.)"""
    a, b, c = 2.0, 0.7, 0.5
    A = np.array([[a, b], [b, c]])
    lower, upper = np.array([-1.0, -1.0]), np.array([1.0, 1.0])
    q = np.array([1.0, 0.2])
    v = np.array([0.8, -0.3])
    after = v.copy()
    stop_impacts(A, q, after, lower, upper)
    np.testing.assert_allclose(after, [0.0, v[1] + b / c * v[0]], rtol=0, atol=1e-15)
    assert after @ A @ after < v @ A @ v
    for q_other, v_other in (([1.0, 0.2], [-0.8, 0.4]), ([0.5, 0.2], [0.8, 0.4])):
        untouched = np.array(v_other)
        stop_impacts(A, np.array(q_other), untouched, lower, upper)
        np.testing.assert_array_equal(untouched, v_other)


def test_stop_impacts_are_pinocchios_impulse_dynamics(model: RobotModel) -> None:
    """On the arm, at random states with RShSag on its upper and RElbj on its lower stop and
    random velocities: the velocity after the impact is the one of Pinocchio's impulse
    dynamics for the set of stops that hold (independent_impact), to 1e-12 rad/s, whether
    both stops hold, one, or none; kinetic energy never grows. (Stops handled one after the
    other, as before this test, leave the first joint moving into its stop at up to
    0.5 rad/s when both act.)"""
    lo, hi = model.limits.lower, model.limits.upper
    rng = np.random.default_rng(1)
    state = model.new_state()
    held_sets: set[tuple[int, ...]] = set()
    for _ in range(120):
        q = rng.uniform(lo, hi)
        q[0], q[3] = hi[0], lo[3]
        v = rng.normal(0.0, 1.0, model.nv)
        model.update(state, q, v)
        after = v.copy()
        stop_impacts(state.A, q, after, lo, hi)
        expected = independent_impact(model, q, v)
        np.testing.assert_allclose(after, expected, rtol=0, atol=1e-12)
        assert after @ state.A @ after <= v @ state.A @ v + 1e-12
        held_sets.add(tuple(j for j in (0, 3) if after[j] == 0.0 and v[j] != 0.0))
    assert {(0, 3), (0,), (3,)} <= held_sets, held_sets


def test_rollout_error_is_the_rms_of_the_sampled_hand_error() -> None:
    """A gravity-compensated arm at rest (it stays: ABA of its torque is 0) and a target
    moving at c m/s from t0: the rollout's RMS error is ‖c‖·dt·√(Σᵢ i²/n) over the n ticks
    at t0 + i·dt, to 1e-9 relative. (A target sampled a tick off, or a mean over another
    count, changes it by ~1/n.)"""
    core = ControllerCore(load_controller_config(mode='gravity'))
    x0 = core.model.ee_position(Q0)
    c = np.array([0.03, -0.04, 0.0])  # [m/s]
    t0, duration = 7.25, 0.2

    def target(t: float) -> TaskTarget:
        return TaskTarget(x0 + c * (t - t0))

    got = rollout(core, Q0, np.zeros(7), target, t0, duration).rms
    n = round(duration / ROLLOUT_DT)
    expected = np.linalg.norm(c) * ROLLOUT_DT * np.sqrt(np.sum(np.arange(n) ** 2.0) / n)
    assert got == pytest.approx(expected, rel=1e-9)


def test_rollout_of_a_free_falling_arm_is_an_independent_integration(model: RobotModel) -> None:
    """Every joint failed (the core sends 0 N·m), RShSag 2 mrad below its upper and RElbj
    2 mrad above its lower stop, both moving in at 1 rad/s: the rollout's RMS equals the RMS
    hand error of the same fall integrated here with Pinocchio's ABA (semi-implicit Euler
    at the rollout's tick) and the stops of independent_impact (Pinocchio's impulse
    dynamics), to 1e-9 relative; the fall does hit stops, and rests on them. (A wrong
    integration order, a stop that does not hold, or an impact without the inertia coupling
    changes the RMS by far more.)"""
    core = ControllerCore(
        load_controller_config(mode='dynamics_qp', fault_plan=PLAN, dynamics_qp=WEIGHTS), model
    )
    core.set_fault_mask(np.ones(7))
    lo, hi = model.limits.lower, model.limits.upper
    q0, v0 = Q0.copy(), np.zeros(7)
    q0[0], v0[0] = hi[0] - 2e-3, 1.0
    q0[3], v0[3] = lo[3] + 2e-3, -1.0
    target = TaskTarget(model.ee_position(q0) + np.array([0.02, 0.0, -0.01]))
    duration = 0.4
    got = rollout(core, q0, v0, lambda t: target, 0.0, duration).rms
    data = model.model.createData()
    q, v = q0.copy(), v0.copy()
    total, impacts = 0.0, 0
    n = round(duration / ROLLOUT_DT)
    for _ in range(n):
        total += float(np.sum((model.ee_position(q) - target.x) ** 2))
        v = v + ROLLOUT_DT * np.asarray(pin.aba(model.model, data, q, v, np.zeros(7)))
        q_before = q.copy()
        moved = independent_impact(model, q, v)
        impacts += not np.array_equal(moved, v)
        v = moved
        q = q + ROLLOUT_DT * v
        if np.any(q < lo) or np.any(q > hi):
            q = np.clip(q, lo, hi)
            # the rollout uses the inertia of the tick's state for the arriving impact
            moved = independent_impact(model, q, v, inertia_q=q_before)
            impacts += not np.array_equal(moved, v)
            v = moved
    assert impacts > 10, impacts
    assert got == pytest.approx(np.sqrt(total / n), rel=1e-9)


def test_a_failed_plan_leaves_the_qp_alone(
    config: ControllerConfig, monkeypatch: pytest.MonkeyPatch
) -> None:
    """When the planner raises, the reaction is the QP alone (no plan, no choice) and the
    core's tick is that of a core without fault plans, bit for bit, with the reaction
    reported as 'QP'. Injected for real by a target preview that turns NaN later in the
    horizon (the planner refuses it: ValueError), and, for a solver error, by a planner
    made to raise RuntimeError (a narrow monkeypatch: no input makes Crocoddyl fail).
    (Without the policy's handler the exception would end the tick.)"""
    fast = replace(config, fault_plan=replace(config.fault_plan, horizon=0.3))
    alone = ControllerCore(replace(fast, fault_plan=replace(fast.fault_plan, enabled=False)))
    x0 = alone.model.ee_position(Q0)
    target = TaskTarget(x0)

    def broken_preview(t: float) -> TaskTarget:
        return TaskTarget(x0 if t < 0.2 else np.full(3, np.nan))

    def solver_error(*args: object, **kwargs: object) -> JointPlan:
        raise RuntimeError('box-FDDP: numerical failure')

    mask = np.eye(7)[SHY]
    alone.set_fault_mask(mask)
    expected = [alone.step(Q0, np.zeros(7), target, stamp=0.1 + 1e-3 * i) for i in range(3)]
    for inject in ('preview', 'solver'):
        core = build_core(fast, preview=broken_preview if inject == 'preview' else None)
        if inject == 'solver':
            policy = ReactionPolicy(fast, core.model)
            monkeypatch.setattr(policy.planner, 'plan', solver_error)
            core.set_reaction_source(InlineReactions(policy))
        core.set_fault_mask(mask)
        for i, ref in enumerate(expected):
            out = core.step(Q0, np.zeros(7), target, stamp=0.1 + 1e-3 * i)
            assert not out.plan_active
            np.testing.assert_array_equal(out.tau, ref.tau)
        reaction = core.reaction_status.reaction
        assert reaction is not None and reaction.plan is None and reaction.choice is None
        assert core.reaction_status.chosen == 'QP'


def test_core_plans_once_per_failure_and_tracks_it(config: ControllerConfig) -> None:
    """A new fault mask triggers one plan (same mask: no new plan), the failed joint gets
    exactly 0 N·m while the plan is tracked, a second failure re-plans, and a healthy arm
    has no plan."""
    plan = replace(config.fault_plan, horizon=0.3, select=False)
    core = build_core(replace(config, fault_plan=plan))

    def tracked() -> JointPlan | None:
        reaction = core.reaction_status.reaction
        return None if reaction is None else reaction.plan

    target = TaskTarget(core.model.ee_position(Q0))
    zero = np.zeros(7)
    out = core.step(Q0, zero, target, stamp=0.0)
    assert tracked() is None and not out.plan_active
    core.set_fault_mask([0, 0, 1, 0, 0, 0, 0])
    out = core.step(Q0, zero, target, stamp=0.1)
    first = tracked()
    assert first is not None and out.plan_active and first.t0 == 0.1
    assert out.tau[SHY] == 0.0
    core.step(Q0, zero, target, stamp=0.101)
    assert tracked() is first
    core.set_fault_mask([0, 0, 1, 0, 0, 0, 1])
    out = core.step(Q0, zero, target, stamp=0.2)
    second = tracked()
    assert second is not first and second is not None
    assert second.unactuated[[SHY, 6]].all()
    assert out.tau[SHY] == 0.0 and out.tau[6] == 0.0
    core.set_fault_mask(zero)
    out = core.step(Q0, zero, target, stamp=0.3)
    assert tracked() is None and not out.plan_active


def test_config_refuses_negative_plan_gains() -> None:
    with pytest.raises(ConfigError, match='fault_plan'):
        load_controller_config(mode='dynamics_qp', fault_plan={'kp': -1.0})


def test_closed_loop_shoulder_yaw_failure_is_held_with_the_plan() -> None:
    """fail-ShY of the comparison on the pybullet arm: with the plan the hand is held to
    an RMS error below 1 cm, 10x below the one-step QP alone, with no actuated joint on a
    stop, none more than 10 % above q̇_max, and the yaw's torque exactly 0 after the failure."""
    spec = load_compare_spec()
    case = next(c for c in spec.cases if c.name == 'fail-ShY')
    row = next(r for r in spec.rows if r.label == 'dynamics_qp')
    rms = {}
    for plan in (True, False):
        controller = {**row.controller, 'fault_plan': {'enabled': plan, 'kind': 'plan'}}
        log = run_case(case, replace(row, controller=controller))
        after = log.t >= log.t_fail
        err = np.linalg.norm(log.x - log.x_des, axis=1)[after]
        rms[plan] = float(np.sqrt(np.mean(err**2)))
        if plan:
            act = ~log.failed
            assert not log.contact[:, act].any()
            # The velocity rows are soft: when the yaw lands on its stop (0.89 s) the forearm
            # passes q̇_max by 4 % for 2 ticks.
            over = np.abs(log.v[:, act]) / log.velocity_limit[act]
            assert over.max() < 1.1 and (over > 1.0).any(axis=1).sum() <= 5
            assert np.all(log.tau[after][:, log.failed] == 0.0)
    assert rms[True] < 0.01, rms
    assert rms[True] < 0.1 * rms[False], rms


def test_rollouts_choose_the_reaction_and_predict_the_physics() -> None:
    """The reaction is chosen by rollouts on the model (the compare row's controller):
    after the ShY failure the plan (the QP alone is predicted to lose the hand, > 10x the
    plan's error); after the ShP failure of reg-q0 the QP alone (the plan is not 1/gain
    better). That QP-alone rollout predicts the RMS error the same controller then has on
    the pybullet arm to 10 %."""
    spec = load_compare_spec()
    row = next(r for r in spec.rows if r.label == 'dynamics_qp')
    choices = {}
    for name, mask in (('fail-ShY', [0, 0, 1, 0, 0, 0, 0]), ('reg-q0', [1, 0, 0, 0, 0, 0, 0])):
        sc = next(c for c in spec.cases if c.name == name).scenario
        core = build_core(controller_config(sc, RunSpec(row.label, row.mode, row.controller)))
        q0 = np.array(sc.start_q)
        target = TaskTarget(core.model.ee_position(q0))
        core.step(q0, np.zeros(7), target, stamp=0.0)
        core.set_fault_mask(mask)
        core.step(q0, np.zeros(7), target, stamp=sc.fail_time)
        reaction = core.reaction_status.reaction
        assert reaction is not None and reaction.choice is not None
        choices[name] = reaction.choice
        assert (reaction.plan is not None) == reaction.choice.use_plan
    shy, reg = choices['fail-ShY'], choices['reg-q0']
    assert shy is not None and shy.use_plan and shy.rms_qp > 10 * shy.rms_plan
    assert reg is not None and not reg.use_plan
    log = run_case(next(c for c in spec.cases if c.name == 'reg-q0'), row)
    after = log.t >= log.t_fail - 0.5 * log.dt
    measured = float(np.sqrt(np.mean(np.sum((log.x - log.x_des)[after] ** 2, axis=1))))
    assert abs(reg.rms_qp - measured) < 0.1 * measured, (reg, measured)
