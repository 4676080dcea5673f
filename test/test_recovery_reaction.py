"""Tests of the recovery as the core's fault reaction (``fault_plan.kind: recovery``).

The core built by the factory tracks, through its ``ReactionSource``, the first plan of a
recovery and the re-plans that replace it (``InlineRecovery`` in simulated time, with a fixed
latency so that the results do not depend on the machine's speed; the worker process for
real); the pybullet emulator closes the loop. Independent references: the emulator's true
state and hand position, and the equilibrium conditions checked with Pinocchio.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np
import pinocchio as pin
import pytest

from uosc_ros.config import ControllerConfig, Mode, load_controller_config
from uosc_ros.core.controller import ControllerCore
from uosc_ros.core.reaction import Reaction, ReactionChoice, ReactionQuery
from uosc_ros.core.recovery_plan import RecoveryPlan
from uosc_ros.emulator.arm import ArmEmulator
from uosc_ros.emulator.config import EmulatorConfig
from uosc_ros.factory import build_core, build_stack
from uosc_ros.model import RobotModel
from uosc_ros.reactions.equilibrium import EquilibriumQuery
from uosc_ros.reactions.late_failure import OFF_PLAN_BASIN, Q_TOL, X_TOL, qp_alone_stands
from uosc_ros.reactions.plan_clock import FixedLatency
from uosc_ros.reactions.recovery_choice import FINAL_GAIN, RMS_ALLOWANCE, prefer_qp
from uosc_ros.reactions.recovery_policy import RecoveryPolicy
from uosc_ros.reactions.rollout import RolloutError
from uosc_ros.reactions.sources import InlineRecovery
from uosc_ros.reactions.worker import ReactionWorker
from uosc_ros.supervision.diagnostics import LoopStatistics, SupervisorDiagnostics
from uosc_ros.supervision.ramp import RAMP_TICKS
from uosc_ros.types import TaskTarget, TickStatus

Q0 = np.array([0.56, -0.2, 0.0, -1.0, 0.0, 0.0, 0.0])  # [rad]
ELBOW = 3
TIMEOUT = 300.0  # [s] for the worker's answers on a loaded 2-core machine


def recovery_config() -> ControllerConfig:
    return load_controller_config(
        mode='dynamics_qp',
        osc={'kpj': 0.0},
        fault_plan={'enabled': True, 'kind': 'recovery'},
        dynamics_qp={'task_weight': (100.0, 100.0, 100.0)},
    )


def run_failure(
    core: ControllerCore, joint: int, seconds: float, announce_delay: float = 0.0
) -> dict[str, object]:
    """The arm at rest at q₀, joint ``joint`` failing at 0.3 s, ``seconds`` after it; the
    core is told ``announce_delay`` [s] after the failure."""
    emu = ArmEmulator(EmulatorConfig(initial_q=tuple(Q0), watchdog_steps=0))
    x0 = core.model.ee_position(Q0)
    target = TaskTarget(x0)
    mask = np.zeros(7)
    mask[joint] = 1.0
    una = mask == 1.0
    effort = core.model.limits.effort
    errors, contacts, bad_torque, recovering = [], 0, 0, 0
    try:
        for i in range(int(round((0.3 + seconds) / 1e-3))):
            if i == 300:
                emu.fail_joint(core.model.joint_names[joint])
            if i == 300 + int(round(announce_delay / 1e-3)):
                core.set_fault_mask(mask)
            m = emu.measure()
            out = core.step(m.q, m.v, target, i * 1e-3)
            failed = i >= 300 + int(round(announce_delay / 1e-3)) and out.tau[joint] != 0.0
            bad_torque += int(np.any(np.abs(out.tau) > effort + 1e-9) or failed)
            emu.set_command(out.tau)
            emu.step()
            if i >= 300:
                q, _ = emu.true_q_v()
                contacts += int(np.any(emu.limit_contacts(q)[~una]))
                errors.append(float(np.linalg.norm(emu.ee_position() - x0)))
                recovering += int(core.reaction_status.chosen == 'recovery')
        q, v = emu.true_q_v()
    finally:
        emu.close()
    return {'errors': np.array(errors), 'contacts': contacts, 'bad_torque': bad_torque,
            'recovering': recovering, 'q': q, 'v': v}  # fmt: skip


def test_core_recovers_an_elbow_failure_through_its_reaction_source() -> None:
    """The factory's offline core with ``fault_plan.kind: recovery``: after the elbow fails
    at q₀ (where today's dynamics_qp ends 25.7 cm away) the hand returns within 5 mm of the
    target by 3 s; the core tracks a recovery policy on every tick after the failure and
    takes re-plans (≥ 20 in 3 s at the 0.1 s period, each arriving 50 ms after its request);
    no actuated joint touches a stop, every torque is within its limit and 0 on the elbow.
    The diagnostics report e* = 0.00 cm (the equilibrium reaches the target)."""
    config = recovery_config()
    core = build_core(config, reactions='none')
    source = InlineRecovery(RecoveryPolicy(config, core.model), clock=FixedLatency(0.05))
    core.set_reaction_source(source)
    result = run_failure(core, ELBOW, 3.0)
    errors = result['errors']
    assert isinstance(errors, np.ndarray)
    assert errors.max() > 0.01  # the failure did disturb the hand
    assert errors[-1] < 5e-3
    assert result['contacts'] == 0 and result['bad_torque'] == 0
    assert result['recovering'] == errors.size
    status = core.reaction_status
    assert status.refreshed >= 20 and source.replans == status.refreshed
    assert status.reaction is not None and status.reaction.recovery is not None
    assert status.reaction.recovery.recoverable == 'e* = 0.00 cm'
    loop = LoopStatistics(0, 0.0, 0.0, 0.0, 0.0)
    diagnostics = SupervisorDiagnostics(
        Mode.DYNAMICS_QP, 'ok', TickStatus.OK, None,
        tuple(core.actuation.unactuated.astype(float)), ('RElbj',), loop, status, {},
    )  # fmt: skip
    assert diagnostics.key_values()['recoverable'] == 'e* = 0.00 cm'


@pytest.mark.parametrize('delay', [0.02, 0.05])
def test_an_elbow_failure_known_late_is_recovered_by_the_plan_precomputed_at_rest(
    delay: float,
) -> None:
    """The inline source, the elbow failing at q₀ at rest but the core told 20 or 50 ms
    later (the mask's trip), re-plans arriving 0.5 s after their request: the plan the
    worker would have precomputed at rest is taken re-timed to the failure
    (``InlineRecovery.late``: τ within 15 ms of the delay, the failed joint's swing within
    ``OFF_PLAN_BASIN`` tolerances of the plan's) and the hand ends within 1 cm of the target
    by 3 s. A first plan from scratch instead (its solve time with the QP alone, then a
    plan for a state the arm has left) ends 10–90 cm away (docs/recovery.md)."""
    config = recovery_config()
    core = build_core(config, reactions='none')
    source = InlineRecovery(RecoveryPolicy(config, core.model), clock=FixedLatency(0.5))
    core.set_reaction_source(source)
    result = run_failure(core, ELBOW, 3.0, announce_delay=delay)
    errors = result['errors']
    assert isinstance(errors, np.ndarray)
    assert source.late is not None and source.late.usable()
    assert abs(source.late.late - delay) < 0.015, source.late
    assert errors[-1] < 0.01, errors[-1]
    assert result['bad_torque'] == 0


def test_a_failure_known_1_ms_late_takes_the_rest_plan_as_it_stands_as_the_worker_does() -> None:
    """The inline source, the elbow failing at q₀ and the core told 1 ms later (the live
    nodes' mask delay): the elbow already swings faster than the 'moving' threshold, but the
    whole arm is within the precomputed plan's start tolerances (``Q_TOL``, ``V_TOL_FAULT``),
    so the rest plan is taken as it stands, re-timed to start at that tick (no late
    location: ``InlineRecovery.late`` stays None), as ``ReactionWorker.request`` takes it
    live; the hand ends within 1 cm of the target by 3 s."""
    config = recovery_config()
    core = build_core(config, reactions='none')
    source = InlineRecovery(RecoveryPolicy(config, core.model), clock=FixedLatency(0.1))
    core.set_reaction_source(source)
    taken: list[tuple[float, float]] = []
    request = source.request

    def spy(query: ReactionQuery) -> Reaction | None:  # what the source answered, when
        r = request(query)
        if r is not None and r.recovery_plan is not None:
            taken.append((query.stamp, r.recovery_plan.t0))
        taken.append((query.stamp, float(np.abs(query.v).max())))
        return r

    source.request = spy  # type: ignore[method-assign]
    result = run_failure(core, ELBOW, 3.0, announce_delay=0.001)
    errors = result['errors']
    assert isinstance(errors, np.ndarray)
    (stamp, t0), (_, swing) = taken
    assert swing > 0.05  # 'moving': the rest state no longer holds exactly
    assert t0 == stamp and source.late is None
    assert errors[-1] < 0.01, errors[-1]
    assert result['bad_torque'] == 0


def test_stop_goal_leaves_the_failure_to_the_dynamics_qp() -> None:
    """After a shoulder-roll failure at q₀ the recovery's goal rests RShLat on its stop: the
    reaction carries no policy (the STOP law), the core runs the dynamics QP alone, and the
    hand ends within 5 mm with RShLat on its stop."""
    config = recovery_config()
    core = build_core(config, reactions='none')
    policy = RecoveryPolicy(config, core.model)
    core.set_reaction_source(InlineRecovery(policy, clock=FixedLatency(0.05)))
    result = run_failure(core, 1, 1.5)
    errors = result['errors']
    assert isinstance(errors, np.ndarray) and isinstance(result['q'], np.ndarray)
    assert result['recovering'] == 0
    status = core.reaction_status
    assert status.reaction is not None and status.reaction.recovery_plan is None
    assert status.chosen == 'QP'
    assert errors[-1] < 5e-3
    assert result['q'][1] >= core.model.limits.upper[1] - 2e-3


@pytest.mark.slow
def test_worker_precomputes_recoveries_at_rest_and_replans_after_a_failure() -> None:
    """The worker process with ``kind: recovery``: healthy ticks at rest give, per joint, a
    started recovery; at the elbow's failure the precomputed one is used at once, re-timed
    to the failure, its equilibrium static (elbow gravity torque below 1e-8 N·m, ABA at rest
    under the holding torques gives q̈ = 0); refresh then hands over re-plans from the state
    it is given, started at that state's stamp."""
    config = recovery_config()
    worker = ReactionWorker(config)
    try:
        model = RobotModel(config.resolved_urdf(), config.ee_frame, list(config.joints))
        x = model.ee_position(Q0)
        healthy = np.zeros(7, dtype=bool)
        deadline = time.monotonic() + TIMEOUT
        stamp = 0.0
        while time.monotonic() < deadline and len(worker.ready) < 7:
            for _ in range(50):
                stamp += 1e-3
                worker.observe(ReactionQuery(Q0, np.zeros(7), x, Q0, healthy, stamp))
            time.sleep(0.05)
        assert len(worker.ready) == 7, worker.diagnostics()
        una = np.eye(7, dtype=bool)[ELBOW]
        reaction = worker.request(ReactionQuery(Q0, np.zeros(7), x, Q0, una, stamp))
        assert reaction is not None and reaction.recovery_plan is not None
        assert reaction.recovery_plan.t0 == stamp
        q_e = reaction.recovery_plan.equilibrium
        data = model.model.createData()
        g = np.array(pin.computeGeneralizedGravity(model.model, data, q_e))
        assert abs(g[ELBOW]) < 1e-8
        q_dd = pin.aba(model.model, data, q_e, np.zeros(7), np.where(una, 0.0, g))
        np.testing.assert_allclose(q_dd, 0.0, atol=1e-7)
        newer = None
        deadline = time.monotonic() + TIMEOUT
        while newer is None and time.monotonic() < deadline and worker.alive:
            stamp += 1e-3
            newer = worker.refresh(ReactionQuery(Q0, np.zeros(7), x, Q0, una, stamp))
            time.sleep(1e-3)
        assert newer is not None and newer.recovery_plan is not None
        assert stamp > newer.stamp >= reaction.stamp and newer.recovery_plan.t0 == newer.stamp
        assert worker.diagnostics()['recovery_replans'].startswith('1/')
    finally:
        worker.close()


def test_inline_source_waits_for_the_first_plan_of_two_joints() -> None:
    """``InlineRecovery`` emulates the worker, which precomputes at rest only the single-joint
    failures: a single-joint failure from rest gets its first plan at once, a failure of two
    joints at once (RElbj and RWrj1) from the same rest state gets nothing at the failure and
    its plan, for exactly that pair, only ``latency`` (50 ms) later."""
    config = recovery_config()
    core = build_core(config, reactions='none')
    model = core.model
    x = model.ee_position(Q0)
    rest = np.zeros(7)
    single = np.zeros(7, dtype=bool)
    single[ELBOW] = True
    pair = single.copy()
    pair[model.joint_names.index('RWrj1')] = True

    source = InlineRecovery(RecoveryPolicy(config, model), clock=FixedLatency(0.05))
    first = source.request(ReactionQuery(Q0, rest, x, Q0, single, 0.3))
    assert first is not None and first.key == single.tobytes()

    source = InlineRecovery(RecoveryPolicy(config, model), clock=FixedLatency(0.05))
    assert source.request(ReactionQuery(Q0, rest, x, Q0, pair, 0.3)) is None
    assert source.poll(ReactionQuery(Q0, rest, x, Q0, pair, 0.349)) is None
    later = source.poll(ReactionQuery(Q0, rest, x, Q0, pair, 0.35))
    assert later is not None and later.key == pair.tobytes()


@pytest.mark.slow
def test_a_failure_known_late_takes_the_precomputed_plan_near_it_and_replans() -> None:
    """``fault_plan.precompute: [RElbj]``: the worker plans the elbow's failure alone (1/1
    ready). The failure is then known 40 ms late with the elbow where the plan has it 40 ms
    in: with the healthy joints as the plan has them too, the plan is re-timed by 40 ms
    (``fault_reactions_retimed``); with the shoulder pitch 1 rad/s off the plan (it held
    instead of following it) it is taken the same way, counted off the plan, and the
    re-plan is asked at once; with the elbow swinging against the plan (its velocity ≥ 19
    tolerances from every τ's, beyond ``OFF_PLAN_BASIN``) nothing is taken and a plan from
    the measured state is asked for instead."""
    base = recovery_config()
    config = load_controller_config(
        mode='dynamics_qp', osc={'kpj': 0.0},
        fault_plan={'enabled': True, 'kind': 'recovery', 'precompute': ('RElbj',)},
        dynamics_qp={'task_weight': (100.0, 100.0, 100.0)},
    )  # fmt: skip
    assert config.fault_plan.precompute == ('RElbj',) and not base.fault_plan.precompute
    worker = ReactionWorker(config)
    try:
        model = RobotModel(config.resolved_urdf(), config.ee_frame, list(config.joints))
        x = model.ee_position(Q0)
        healthy = np.zeros(7, dtype=bool)
        stamp = 0.0
        deadline = time.monotonic() + TIMEOUT
        while (
            time.monotonic() < deadline and worker.diagnostics()['fault_reactions_ready'] != '1/1'
        ):
            for _ in range(50):
                stamp += 1e-3
                worker.observe(ReactionQuery(Q0, np.zeros(7), x, Q0, healthy, stamp))
            time.sleep(0.05)
        assert worker.diagnostics()['fault_reactions_ready'] == '1/1', worker.diagnostics()
        assert len(worker.ready) == 1
        una = np.eye(7, dtype=bool)[ELBOW]
        plan = next(iter(worker.ready.values())).recovery_plan
        assert plan is not None
        _, x40 = plan.reference(plan.t0 + 0.040)
        q40, v40 = x40[:7], x40[7:]
        on_plan = worker.request(ReactionQuery(q40, v40, x, Q0, una, stamp))
        assert on_plan is not None and on_plan.recovery_plan is not None
        assert on_plan.recovery_plan.t0 == pytest.approx(stamp - 0.040, abs=1.5e-3)
        assert worker.diagnostics()['fault_reactions_retimed'] == '1'
        held = v40.copy()
        held[0] += 1.0  # the shoulder pitch held instead of following the plan
        off = worker.request(ReactionQuery(q40, held, x, Q0, una, stamp))
        assert off is not None and off.recovery_plan is not None
        assert off.recovery_plan.t0 == pytest.approx(stamp - 0.040, abs=0.01)  # the nearest τ
        diag = worker.diagnostics()
        assert diag['fault_reactions_off_plan'] == '1', diag
        assert 'tolerances off the precomputed plan' in diag['fault_reaction_miss'], diag
        far = v40.copy()
        far[ELBOW] = -abs(v40[ELBOW]) - 5.0  # swinging against the plan: no τ matches
        assert worker.request(ReactionQuery(q40, far, x, Q0, una, stamp)) is None
        assert una.tobytes() in worker._pending  # a plan from this state is being computed
        assert 'tolerances off the plan' in worker.diagnostics()['fault_reaction_miss']
    finally:
        worker.close()


SHOULDER_PITCH = 0


def test_the_qp_alone_is_taken_where_rollouts_predict_it_holds_the_hand_better() -> None:
    """RShSag failing at q₀: the recovery's plan to its equilibrium is predicted (rollouts on
    the model, 3 s) to swing the hand where the dynamics QP alone holds it: the reaction is
    the QP alone (no policy; ``choice.use_plan`` False) and no re-plan is asked. Checked
    against pybullet closing the loop: the hand's RMS error is within 0.5 cm of the run
    with fault plans off (the QP alone itself), and the rollout's prediction of the QP
    alone's RMS is within 0.5 cm of what pybullet measured. The elbow, where the QP alone
    loses the arm, keeps its plan (predicted RMS below the QP's)."""
    config = recovery_config()
    core = build_core(config, reactions='none')
    source = InlineRecovery(RecoveryPolicy(config, core.model), clock=FixedLatency(0.05))
    core.set_reaction_source(source)
    ranked = run_failure(core, SHOULDER_PITCH, 3.0)
    reaction = core.reaction_status.reaction
    assert reaction is not None and reaction.choice is not None
    assert not reaction.choice.use_plan and reaction.recovery_plan is None
    assert ranked['recovering'] == 0 and source.replans == 0 and not source.solve_times
    alone = build_core(load_controller_config(
        mode='dynamics_qp', osc={'kpj': 0.0}, fault_plan={'enabled': False},
        dynamics_qp={'task_weight': (100.0, 100.0, 100.0)},
    ), reactions='none')  # fmt: skip
    qp = run_failure(alone, SHOULDER_PITCH, 3.0)
    errors, qp_errors = ranked['errors'], qp['errors']
    assert isinstance(errors, np.ndarray) and isinstance(qp_errors, np.ndarray)
    rms = float(np.sqrt(np.mean(errors**2)))
    qp_rms = float(np.sqrt(np.mean(qp_errors**2)))
    assert rms <= qp_rms + 5e-3, (rms, qp_rms)
    assert abs(reaction.choice.rms_qp - qp_rms) < 5e-3, (reaction.choice, qp_rms)
    una = np.zeros(7, dtype=bool)
    una[ELBOW] = True
    x0 = core.model.ee_position(Q0)
    elbow = source.policy.start(ReactionQuery(Q0, np.zeros(7), x0, None, una, 0.3))
    assert elbow.choice is not None and elbow.choice.use_plan and elbow.recovery_plan is not None
    assert elbow.choice.rms_plan < elbow.choice.rms_qp


def test_a_qp_alone_choice_stands_for_a_failure_known_late_at_the_same_posture() -> None:
    """``qp_alone_stands``: a precomputed QP-alone choice is taken however late the failure
    is known (nothing to re-time) while the hand target is the same and the arm within
    ``OFF_PLAN_BASIN`` × ``Q_TOL`` of the posture it was chosen at; a plan choice, another
    target or an arm moved further are not."""
    una = np.zeros(7, dtype=bool)
    una[SHOULDER_PITCH] = True
    x0 = np.array([0.3, -0.2, 0.1])
    chosen = Reaction(una.tobytes(), Q0.copy(), np.zeros(7), x0, 0.3, None,
                      ReactionChoice(False, 0.02, 0.001, 0.4), 0.5)  # fmt: skip
    query = ReactionQuery(Q0 + 0.05, np.full(7, 0.8), x0.copy(), None, una, 0.35)
    assert qp_alone_stands(chosen, query, X_TOL)
    plan = dataclasses.replace(chosen, choice=ReactionChoice(True, 0.001, 0.02, 0.4))
    assert not qp_alone_stands(plan, query, X_TOL)
    assert not qp_alone_stands(dataclasses.replace(chosen, choice=None), query, X_TOL)
    moved_target = dataclasses.replace(query, x=x0 + 2 * X_TOL)
    assert not qp_alone_stands(chosen, moved_target, X_TOL)
    moved_arm = dataclasses.replace(query, q=Q0 + 1.01 * OFF_PLAN_BASIN * Q_TOL)
    assert not qp_alone_stands(chosen, moved_arm, X_TOL)


def test_the_lower_predicted_rms_wins_unless_the_plan_buys_a_better_end_cheaply() -> None:
    """``prefer_qp``: the plan whenever its predicted RMS is below gain × the QP's, whatever
    the end; otherwise the QP alone, except where the plan's RMS is within RMS_ALLOWANCE of
    the QP's and the plan ends FINAL_GAIN nearer the target."""
    qp = RolloutError(0.02, 0.05)
    assert not prefer_qp(RolloutError(0.01, 0.2), qp)  # lower RMS
    assert prefer_qp(RolloutError(0.018, 0.05), qp)  # lower, not by the gain (0.8)
    assert not prefer_qp(RolloutError(0.018, 0.05), qp, gain=1.0)
    assert prefer_qp(RolloutError(0.03, 0.05), qp)  # higher RMS, no better end
    cheap = RolloutError(0.02 + 0.5 * RMS_ALLOWANCE, 0.05 - 2 * FINAL_GAIN)
    assert not prefer_qp(cheap, qp)
    dear = RolloutError(0.02 + 2 * RMS_ALLOWANCE, 0.0)
    assert prefer_qp(dear, qp)
    assert prefer_qp(RolloutError(0.02 + 0.5 * RMS_ALLOWANCE, 0.05 - 0.5 * FINAL_GAIN), qp)


def elbow_recovery_to_another_equilibrium(policy: RecoveryPolicy) -> Reaction:
    """``policy`` starts the elbow's recovery at rest at q₀; checked: its session aims at an
    equilibrium more than 0.01 rad from the search's best, through a plan the real rollouts
    rank as kept (predicted RMS below 2 cm), with the search's e*. The reaction."""
    una = np.zeros(7, dtype=bool)
    una[ELBOW] = True
    x0 = policy.model.ee_position(Q0)
    first = policy.finder.find(EquilibriumQuery(una, Q0, x0))
    assert first.best is not None
    reaction = policy.start(ReactionQuery(Q0, np.zeros(7), x0, None, una, 0.3))
    session = policy.sessions[una.tobytes()]
    assert session.status is not None
    assert np.max(np.abs(session.status.equilibrium.q - first.best.q)) > 1e-2
    assert reaction.recovery_plan is not None and reaction.choice is not None
    assert reaction.choice.use_plan and reaction.choice.rms_plan < 0.02
    assert reaction.recovery is not None and reaction.recovery.e_star == first.e_star
    return reaction


def test_a_reaction_predicted_to_miss_plans_to_another_equilibrium(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Where the ranked reaction is predicted to end beyond e* + MISS_TOLERANCE, the policy
    plans to a further candidate equilibrium of the search and ranks it: the elbow at q₀,
    its best equilibrium's plan reported (by a wrapper around the real rollouts: no real
    case misses deterministically and fast) as predicted to end 40 cm away. The answer is
    the plan to another equilibrium (more than 0.01 rad from the first), ranked by the real
    rollouts (predicted RMS below 2 cm), with the search's e* kept."""
    config = recovery_config()
    policy = RecoveryPolicy(config)
    assert policy.ranking is not None
    real = policy.ranking.choose
    plans: list[object] = []

    def choose(plan: RecoveryPlan, query: ReactionQuery, targets: object) -> ReactionChoice:
        choice = real(plan, query, targets)  # type: ignore[arg-type]
        plans.append(plan)
        if len(plans) == 1:  # the best equilibrium's plan, as if it had not converged
            return dataclasses.replace(choice, rms_plan=0.5, rms_qp=0.6, final_plan=0.4)
        return choice

    monkeypatch.setattr(policy.ranking, 'choose', choose)
    elbow_recovery_to_another_equilibrium(policy)
    assert len(plans) >= 2


def test_a_failed_plan_to_the_best_equilibrium_tries_another_before_the_qp_alone(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Where the best equilibrium's first plan fails (its solve raises or its gains' sweep
    fails: offline, r1-028-RShYaw's sweep failed with single-threaded BLAS and the QP alone
    lost the hand, 38.7 cm RMS), the policy plans to a further candidate of the search and
    ranks it against the QP alone. The elbow at q₀, the planner's first cold solve reported
    failed (a wrapper around the real planner: no real solve fails deterministically): the
    answer is the plan to another equilibrium (more than 0.01 rad from the best), ranked by
    the real rollouts above the QP alone (predicted RMS below 2 cm), the search's e* kept."""
    from uosc_ros.reactions.recovery_settings import PlanResult, PlanStatus

    config = recovery_config()
    policy = RecoveryPolicy(config)
    real = policy.planner.plan
    calls: list[object] = []

    def plan(request: object) -> PlanResult:
        calls.append(request)
        if len(calls) == 1:  # the best equilibrium's first plan
            return PlanResult(PlanStatus.SOLVER_FAILED, None, 'the Riccati sweep failed')
        return real(request)  # type: ignore[arg-type]

    monkeypatch.setattr(policy.planner, 'plan', plan)
    reaction = elbow_recovery_to_another_equilibrium(policy)
    assert len(calls) >= 2
    assert reaction.choice is not None and reaction.choice.rms_plan < reaction.choice.rms_qp


def test_a_restore_after_a_recovery_blends_back_to_the_nominal_law() -> None:
    """The defaults' stack (supervisor, core, inline recovery), the shoulder pitch failed at
    q₀ (announced one tick late) and restored 2.5 s later, once recovered. The reaction's
    law and the nominal one differ by up to 14.5 N·m on a joint: the core's output jumps once.
    Across the restore no joint's command moves by more than ``torque_rate_limit`` · dt plus
    the law's own largest change in the other ticks (one 14.5 N·m step without it),
    the emulator's hand
    stays within 2 mm of where it was, and within ``RAMP_TICKS`` the command is the law
    again, to the bit."""
    config = load_controller_config()
    stack = build_stack(config, reactions='inline')
    stack.warm_up()
    assert isinstance(stack.core.reactions, InlineRecovery)
    stack.core.reactions.clock = FixedLatency(0.05)
    sup, model = stack.supervisor, stack.core.model
    emu = ArmEmulator(EmulatorConfig(initial_q=tuple(Q0), watchdog_steps=0))
    names, joint, dt = list(config.joints), 0, 1e-3
    fail, restore, end = 300, 2800, 3000
    step = config.supervisor.torque_rate_limit * dt
    mask, hand_before = np.zeros(7), np.zeros(3)
    sent, law = [], []
    try:
        for i in range(end):
            if i == fail:
                emu.fail_joint(names[joint])
            if i == restore:
                emu.fail_joint(names[joint], False)
            if i in (fail + 1, restore + 1):
                mask[joint] = float(i == fail + 1)
                sup.on_fault_mask(mask)
            m = emu.measure()
            cmd = sup.on_joint_state(names, m.q, m.v, i * dt, m.effort)
            assert cmd is not None and cmd.output is not None
            if i == restore:
                hand_before = model.ee_position(m.q)
            if i >= restore:
                drift = np.linalg.norm(model.ee_position(m.q) - hand_before)
                assert drift <= 2e-3, (i, drift)
            sent.append(cmd.tau.copy())
            law.append(cmd.output.tau.copy())
            emu.set_command(cmd.tau)
            emu.step()
    finally:
        emu.close()
        stack.close()
    tau, out = np.array(sent), np.array(law)
    law_steps = np.max(np.abs(np.diff(out[restore:], axis=0)), axis=1)
    assert law_steps.max() > 5.0 * step  # the law itself jumps: the blend has work to do
    smooth = np.sort(law_steps)[-2]  # the law's own change per tick, its one jump left out
    assert np.max(np.abs(np.diff(tau[restore:], axis=0))) <= step + smooth + 1e-9
    np.testing.assert_array_equal(tau[restore + 1 + RAMP_TICKS :], out[restore + 1 + RAMP_TICKS :])
