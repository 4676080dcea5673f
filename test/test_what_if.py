"""Tests of the what-if plans kept fresh while the healthy arm moves (``reactions.what_if``).

A failure in the middle of a motion takes its joint's newest what-if plan re-timed to the
failure and re-plans it at once. Independent references: Pinocchio's forward dynamics for
the plan's start, the pybullet emulator's hand position for the recovery, the same run
without what-if plans for what they change.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np
import pytest

from uosc_ros.config import ControllerConfig, load_controller_config
from uosc_ros.core.reaction import Reaction, ReactionQuery
from uosc_ros.experiments.recovery import load_recovery_spec, run
from uosc_ros.experiments.robots import arm_model
from uosc_ros.reactions import sources as sources_module
from uosc_ros.reactions.plan_clock import FixedLatency
from uosc_ros.reactions.recovery_policy import RecoveryPolicy
from uosc_ros.reactions.sources import InlineRecovery
from uosc_ros.reactions.what_if import (
    WHATIF_AGE,
    WHATIF_BASIN,
    WHATIF_ITERATIONS,
    WHATIF_PERIOD,
    WhatIfRotation,
    take_what_if,
)
from uosc_ros.reactions.worker import OBSERVE_EVERY, ReactionWorker

Q0 = np.array([0.56, -0.2, 0.0, -1.0, 0.0, 0.0, 0.0])  # [rad]
ELBOW = 3
TIMEOUT = 300.0  # [s] for the worker's answers on a loaded 2-core machine


def recovery_config(**fault_plan: object) -> ControllerConfig:
    return load_controller_config(
        mode='dynamics_qp',
        osc={'kpj': 0.0},
        fault_plan={'enabled': True, 'kind': 'recovery', **fault_plan},
        dynamics_qp={'task_weight': (100.0, 100.0, 100.0)},
    )


def elbow() -> np.ndarray:
    return np.eye(7, dtype=bool)[ELBOW]


def test_a_refresh_plans_the_failure_from_the_new_state_warm_started() -> None:
    """``RecoveryPolicy.what_if`` from a moving state starts the elbow's session; from a
    state 30 mrad further along it refreshes the same session (no new search), a plan
    that starts at the new state and its stamp, solved in at most ``WHATIF_ITERATIONS``
    box-FDDP iterations, with no torque on the elbow."""
    config = recovery_config()
    policy = RecoveryPolicy(config)
    model = policy.model
    una = elbow()
    v = np.zeros(7)
    v[0] = 0.3  # [rad/s] the shoulder pitch moving
    first = policy.what_if(ReactionQuery(Q0, v, model.ee_position(Q0), Q0, una, 1.0))
    session = policy.sessions[una.tobytes()]
    assert first.recovery_plan is not None and session.plan is not None
    q1 = Q0.copy()
    q1[0] += 0.03
    second = policy.what_if(ReactionQuery(q1, v, model.ee_position(q1), Q0, una, 1.1))
    assert policy.sessions[una.tobytes()] is session  # refreshed, not started again
    plan = second.recovery_plan
    assert plan is not None and plan.t0 == 1.1
    assert plan.iterations <= WHATIF_ITERATIONS
    np.testing.assert_allclose(plan.xs[0], np.r_[q1, v], atol=1e-9)
    assert np.all(plan.us[:, ELBOW] == 0.0)


def _reaction(v: np.ndarray, stamp: float, q: np.ndarray = Q0) -> Reaction:
    config = recovery_config()
    policy = RecoveryPolicy(config)
    x = policy.model.ee_position(q)
    return policy.what_if(ReactionQuery(q, v, x, Q0, elbow(), stamp))


def test_a_what_if_plan_is_taken_only_while_fresh_near_and_made_while_moving() -> None:
    """``take_what_if``: a what-if plan of the failed joint, made while moving, is taken
    re-timed to the failure (t0 = the failure's stamp); not one older than ``WHATIF_AGE``
    or started more than ``WHATIF_BASIN`` away in any joint. A plan precomputed at rest is
    taken however old where the arm moved before the failure (the motion has just begun);
    neither is taken for a failure of an arm at rest, known late or not (the late-failure
    rules decide there)."""
    v = np.zeros(7)
    v[0] = 0.3
    r = _reaction(v, 1.0)
    x = r.x
    failure = ReactionQuery(Q0, v, x, Q0, elbow(), 1.0 + 0.5 * WHATIF_AGE)
    taken = take_what_if(r, failure, True)
    assert taken is not None and taken.recovery_plan is not None
    assert taken.recovery_plan.t0 == failure.stamp
    assert r.recovery_plan is not None and r.recovery_plan.t0 == 1.0  # r itself untouched
    old = dataclasses.replace(failure, stamp=1.0 + 1.01 * WHATIF_AGE)
    assert take_what_if(r, old, True) is None
    far_q = Q0.copy()
    far_q[1] += 1.01 * WHATIF_BASIN
    assert take_what_if(r, dataclasses.replace(failure, q=far_q), True) is None
    at_rest = dataclasses.replace(r, v=np.zeros(7), stamp=-100.0)  # precomputed long ago
    from_rest = take_what_if(at_rest, failure, True)  # the arm moved: the motion has begun
    assert from_rest is not None and from_rest.recovery_plan is not None
    assert from_rest.recovery_plan.t0 == failure.stamp
    # A failure at rest known late: the arm swings now, it did not before.
    assert take_what_if(at_rest, failure, False) is None
    assert take_what_if(r, failure, False) is None


def test_the_rotation_asks_one_joint_at_a_time_in_turn() -> None:
    """``WhatIfRotation``: one request in flight, at most one per ``WHATIF_PERIOD``, the
    joints in turn, passing over those whose reaction at rest is the QP alone."""
    singles = list(np.eye(3, dtype=bool))
    rotation = WhatIfRotation(singles)
    first = rotation.due(0.0)
    assert first is not None and first[0]
    assert rotation.due(1.0) is None  # the first is still in flight
    rotation.answered(0.0)
    assert rotation.due(0.5 * WHATIF_PERIOD) is None  # too soon
    second = rotation.due(WHATIF_PERIOD)
    assert second is not None and second[1]
    rotation.answered(WHATIF_PERIOD)
    third = rotation.due(2 * WHATIF_PERIOD)
    assert third is not None and third[2]
    rotation.answered(2 * WHATIF_PERIOD)
    skip = {singles[0].tobytes()}  # its ranked reaction at rest is the QP alone
    again = rotation.due(3 * WHATIF_PERIOD, skip)
    assert again is not None and again[1] and rotation.sent == 4


def _triangle_elbow(what_ifs: bool) -> tuple[float, float, InlineRecovery]:
    """The recovery grid's triangle-RElbj (the Fig. 5 triangle from q₀, the elbow failing
    at 1.5 s, announced 1 ms late), plans arriving 0.1 s after their request; (RMS, final)
    hand error [m] from the emulator and the source."""
    spec = load_recovery_spec(None)
    case = next(c for c in spec.cases if c.name == 'triangle-RElbj')
    row = next(r for r in spec.rows if r.label == 'recovery')
    sources: list[InlineRecovery] = []
    original = InlineRecovery.__init__

    def keep(self: InlineRecovery, *args: object, **kwargs: object) -> None:
        original(self, *args, **kwargs)  # type: ignore[arg-type]
        if not what_ifs:
            self.rotation.singles = []
        sources.append(self)

    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(InlineRecovery, '__init__', keep)
        if not what_ifs:  # nor the rest plans early in a motion: the first plan from scratch
            patch.setattr(sources_module, 'take_what_if', lambda *args: None)
        result = run(case, row, arm_model(case.scenario.robot), FixedLatency(0.1), None, 1e-3)
    return result.rms, result.final, sources[0]


def test_a_failure_mid_triangle_is_recovered_through_its_what_if_plan() -> None:
    """The elbow failing mid-way through the triangle: with what-if plans the failure takes
    the elbow's (one taken, several sent along the motion) and the hand ends within 1 cm
    of the target, RMS below 8 cm (the grid's RMS, over the whole run); without them (the
    first plan from scratch, the QP alone meanwhile) the same run ends more than 5 cm away
    with at least twice the RMS."""
    rms, final, source = _triangle_elbow(True)
    rms_off, final_off, off = _triangle_elbow(False)
    figures = {'with': (rms, final), 'without': (rms_off, final_off)}
    assert source.rotation.taken == 1 and source.rotation.sent >= 7, figures
    assert off.rotation.taken == 0
    assert final < 0.01 and rms < 0.08, figures
    assert final_off > 0.05 and rms < 0.5 * rms_off, figures


@pytest.mark.slow
def test_the_worker_keeps_what_if_plans_along_a_motion_and_a_failure_takes_one() -> None:
    """The worker process (``precompute: [RElbj]``): healthy ticks of a moving arm (the
    shoulder pitch at 0.3 rad/s) send what-if requests; once one has come, the elbow's
    failure from a state further along takes it at once, re-timed to the failure, says so
    on ``/diagnostics`` and asks for a re-plan from the measured state at once."""
    config = recovery_config(precompute=('RElbj',))
    worker = ReactionWorker(config)
    try:
        model = arm_model('coman')
        v = np.zeros(7)
        v[0] = 0.3
        healthy = np.zeros(7, dtype=bool)
        stamp, q = 0.0, Q0.copy()

        def moving_query(unactuated: np.ndarray) -> ReactionQuery:
            return ReactionQuery(q.copy(), v, model.ee_position(q), Q0, unactuated, stamp)

        deadline = time.monotonic() + TIMEOUT
        key = elbow().tobytes()
        while time.monotonic() < deadline and key not in worker.ready:
            for _ in range(50):
                stamp += 1e-3
                q[0] = Q0[0] + 0.3 * stamp * 1e-2  # slowly: the motion stays near q₀
                worker.observe(moving_query(healthy))
            time.sleep(0.05)
        assert key in worker.ready, worker.diagnostics()
        made = worker.ready[key]
        assert made.stamp > 0.0 and np.max(np.abs(made.v)) > 0.05
        # A rest job under way when the motion began answers after the what-ifs: not kept.
        worker._keep(dataclasses.replace(made, stamp=made.stamp - 0.5, v=np.zeros(7)))
        assert worker.ready[key] is made
        stamp = made.stamp + 0.2
        reaction = worker.request(moving_query(elbow()))
        assert reaction is not None and reaction.recovery_plan is not None
        assert reaction.recovery_plan.t0 == stamp
        diag = worker.diagnostics()
        assert diag['fault_reactions_what_if'].startswith('1/'), diag
        assert 'the what-if plan 200 ms old' in diag['fault_reaction_miss'], diag
        for _ in range(10):  # refresh looks at the pipe every few ticks
            stamp += 1e-3
            worker.refresh(moving_query(elbow()))
        assert worker.replans_sent == 1
        # The arm restarts on a new time base: the plans of the old one are forgotten and
        # the rotation asks again at once.
        sent = worker.rotation.sent
        stamp = 1e-3
        for _ in range(OBSERVE_EVERY):
            stamp += 1e-3
            worker.observe(moving_query(healthy))
        assert all(r.stamp <= stamp for r in worker.ready.values())
        assert worker.rotation.sent == sent + 1
    finally:
        worker.close()


def test_ready_means_the_rest_plan_not_a_what_if_of_the_start_up_sag() -> None:
    """The worker (``precompute: [RElbj]``): the arm moves at start-up (the shoulder pitch at
    0.3 rad/s, as when the torque ramps in and the arm sags), and the what-if plan made
    then is kept; at rest the elbow's rest plan is computed. ``fault_reactions_ready``
    counts the elbow only once the plan kept is the one made at rest (a rest state: its
    stamp after the rest began, its q̇ zero), never while the rest job is under way with
    the what-if plan in its place: live, a failure then took that unranked plan, and its
    re-plans waited behind the rest job (0 of 1 answered in 3 s, 2026-12-24)."""
    config = recovery_config(precompute=('RElbj',))
    worker = ReactionWorker(config)
    try:
        model = arm_model('coman')
        key = elbow().tobytes()
        healthy = np.zeros(7, dtype=bool)
        stamp, q = 0.0, Q0.copy()

        def query(v: np.ndarray) -> ReactionQuery:
            return ReactionQuery(q.copy(), v, model.ee_position(q), Q0, healthy, stamp)

        sag = np.zeros(7)
        sag[0] = 0.3
        deadline = time.monotonic() + TIMEOUT
        while time.monotonic() < deadline and key not in worker.ready:
            for _ in range(50):
                stamp += 1e-3
                worker.observe(query(sag))
            time.sleep(0.05)
        assert key in worker.ready, worker.diagnostics()
        assert np.max(np.abs(worker.ready[key].v)) > 0.05  # the what-if's, made moving
        rest_from = stamp
        seen: list[tuple[str, float]] = []
        while time.monotonic() < deadline:
            for _ in range(50):
                stamp += 1e-3
                worker.observe(query(np.zeros(7)))
            ready = worker.diagnostics()['fault_reactions_ready']
            seen.append((ready, worker.ready[key].stamp))
            if ready == '1/1':
                break
            time.sleep(0.05)
        assert seen[-1][0] == '1/1', seen[-5:]
        assert seen[0][0] == '0/1', seen[:5]  # not ready while the rest plan is computed
        made = worker.ready[key]
        assert made.stamp > rest_from and np.all(made.v == 0.0), (made.stamp, rest_from)
    finally:
        worker.close()


def test_a_replan_without_a_preview_aims_at_the_target_it_is_given() -> None:
    """The worker has no preview of a trajectory: its re-plans aim at the target of the
    state they are given (the triangle goes on after a failure). The elbow's session
    started at q₀ holding the hand there, re-planned 0.1 s later from the plan's own state
    then (the arm on its plan) with the target 3 cm higher: the goal equilibrium's hand
    (Pinocchio's forward kinematics) is within e* + 1 mm of the new target and more than
    2 cm from the old one. (From q₀ still at rest the plan's rollout leaves its bounds and
    the re-plan's cost jumps: refused, ``test_reactions_plan.py``.)"""
    config = recovery_config()
    policy = RecoveryPolicy(config)
    model = policy.model
    una = elbow()
    x0 = model.ee_position(Q0)
    first = policy.start(ReactionQuery(Q0, np.zeros(7), x0, Q0, una, 0.0))
    assert first.recovery_plan is not None
    x1 = x0 + np.array([0.0, 0.0, 0.03])
    plan = first.recovery_plan
    k = plan.knots // 20  # 0.1 s into the 2 s plan
    q1, v1 = plan.xs[k][:7].copy(), plan.xs[k][7:].copy()
    state = (q1, v1, x1, plan.t0 + k * plan.dt)
    again = policy.replan(una.tobytes(), state, plan.t0)
    assert again is not None and again.recovery_plan is not None and again.recovery is not None
    hand = model.ee_position(again.recovery_plan.equilibrium)
    assert np.linalg.norm(hand - x1) <= again.recovery.e_star + 1e-3
    assert np.linalg.norm(hand - x0) > 0.02
