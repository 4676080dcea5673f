"""Tests of the fault plan (uosc_ros.reactions) and of dynamics_qp tracking it.

Independent references: Pinocchio's ABA integrated here (the plan comes from Crocoddyl's
solver), the URDF limits, and the pybullet emulator for the closed loop.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pinocchio as pin
import pytest

from uosc_ros.config import ControllerConfig, FaultPlanConfig, load_controller_config
from uosc_ros.core.reaction import JointPlan
from uosc_ros.errors import ConfigError
from uosc_ros.experiments.compare import run_case
from uosc_ros.experiments.compare_spec import load_compare_spec
from uosc_ros.experiments.runner import controller_config
from uosc_ros.experiments.scenarios import RunSpec
from uosc_ros.factory import build_core
from uosc_ros.model import RobotModel
from uosc_ros.reactions.planner import FaultPlanner
from uosc_ros.types import TaskTarget

pytestmark = [pytest.mark.slow]

Q0 = np.array([0.56, -0.2, 0.0, -1.0, 0.0, 0.0, 0.0])  # [rad] paper-notes' start posture
SHY = 2  # RShYaw


@pytest.fixture(scope='module')
def config() -> ControllerConfig:
    return load_controller_config(mode='dynamics_qp', fault_plan={'enabled': True})


@pytest.fixture(scope='module')
def model(config: ControllerConfig) -> RobotModel:
    return RobotModel(config.resolved_urdf(), config.ee_frame, list(config.joints))


@pytest.fixture(scope='module')
def shy_plan(model: RobotModel) -> JointPlan:
    una = np.zeros(model.nv, dtype=bool)
    una[SHY] = True
    return FaultPlanner(model).plan(Q0, np.zeros(model.nv), model.ee_position(Q0), una)


def _step(model: RobotModel, integrator: str, q: np.ndarray, v: np.ndarray, tau: np.ndarray,
          dt: float) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """One step of the plan's integrator, written here on Pinocchio's ABA."""

    def f(q: np.ndarray, v: np.ndarray) -> np.ndarray:
        return np.asarray(pin.aba(model.model, model.data, q, v, tau))

    if integrator == 'euler':  # semi-implicit: q moves with the new v
        v1 = v + dt * f(q, v)
        return q + dt * v1, v1
    k1q, k1v = v, f(q, v)  # classic RK4 on (q, q̇), torque held over the step
    k2q, k2v = v + 0.5 * dt * k1v, f(q + 0.5 * dt * k1q, v + 0.5 * dt * k1v)
    k3q, k3v = v + 0.5 * dt * k2v, f(q + 0.5 * dt * k2q, v + 0.5 * dt * k2v)
    k4q, k4v = v + dt * k3v, f(q + dt * k3q, v + dt * k3v)
    return (
        q + dt / 6 * (k1q + 2 * k2q + 2 * k3q + k4q),
        v + dt / 6 * (k1v + 2 * k2v + 2 * k3v + k4v),
    )


@pytest.mark.parametrize('integrator', ['rk4', 'euler'])
def test_plan_is_a_rollout_of_its_torques(model: RobotModel, integrator: str) -> None:
    """The plan's states follow from its torques by steps of its integrator written here
    on Pinocchio's ABA (to 1e-9), and the failed joint's planned torque is exactly 0."""
    una = np.zeros(model.nv, dtype=bool)
    una[SHY] = True
    # (the Euler plan converges over the 1.5 s horizon, not over 0.5 s)
    settings = FaultPlanConfig(horizon=0.5 if integrator == 'rk4' else 1.5, integrator=integrator)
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
        controller = {**row.controller, 'fault_plan': {'enabled': plan}}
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
