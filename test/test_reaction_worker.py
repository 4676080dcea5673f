"""Tests of the fault-reaction worker process (uosc_ros.reactions.worker), for real.

The worker is a spawned process running Crocoddyl and the rollouts; the tests drive it
through its pipe as the controller node does, and compare its answers with the same
computation done here, in-process (``ReactionPolicy(config).react``). The plans are 0.3 s
long, so that a reaction costs about a second of CPU: the properties checked are the
worker's, not the plan's (test/test_fault_plan.py).

Each test that changes a worker's state has a worker of its own; the one precomputed at
rest is shared, built by a module fixture, and only read.
"""

from __future__ import annotations

import dataclasses
import os
import signal
import time
from collections.abc import Callable, Iterator

import numpy as np
import pytest

from uosc_ros.config import ControllerConfig, load_controller_config
from uosc_ros.config.changes import with_changes
from uosc_ros.core.controller import ControllerCore
from uosc_ros.core.reaction import Reaction, ReactionQuery
from uosc_ros.model import RobotModel
from uosc_ros.reactions.policy import ReactionPolicy
from uosc_ros.reactions.what_if import REST_DWELL
from uosc_ros.reactions.worker import OBSERVE_EVERY, ReactionWorker
from uosc_ros.types import TaskTarget

pytestmark = [pytest.mark.slow]

Q0 = np.array([0.56, -0.2, 0.0, -1.0, 0.0, 0.0, 0.0])  # [rad]
K = Q0.size
SHY = np.eye(K, dtype=bool)[2]
HEALTHY = np.zeros(K, dtype=bool)
ZERO = np.zeros(K)
TIMEOUT = 300.0  # [s] to wait for answers on a loaded 2-core machine, at nice 10
PLAN_TOL = 1e-9  # the worker's plan against the same solve in-process


@pytest.fixture(scope='module')
def config() -> ControllerConfig:
    return load_controller_config(
        mode='dynamics_qp',
        fault_plan={'enabled': True, 'horizon': 0.3, 'kind': 'plan'},  # this module's kind
        dynamics_qp={'task_weight': (100.0, 100.0, 100.0)},
    )


@pytest.fixture(scope='module')
def x_hold(config: ControllerConfig) -> np.ndarray:
    """The hand position at q₀ (the target held)."""
    return RobotModel(config.resolved_urdf(), config.ee_frame, list(config.joints)).ee_position(Q0)


def query(
    q: np.ndarray, x: np.ndarray, stamp: float, unactuated: np.ndarray = HEALTHY
) -> ReactionQuery:
    """What the core tells its reaction source at one tick (posture q₀, at rest)."""
    return ReactionQuery(q, ZERO, x, Q0, unactuated, stamp)


def wait_for(worker: ReactionWorker, answer: Callable[[], Reaction | None]) -> Reaction:
    """Call ``answer`` until it gives a reaction (or the worker dies, or TIMEOUT)."""
    deadline = time.monotonic() + TIMEOUT
    while time.monotonic() < deadline and worker.alive:
        got = answer()
        if got is not None:
            return got
        time.sleep(0.05)
    raise AssertionError(f'no answer (worker alive: {worker.alive})')


def precompute_at_rest(worker: ReactionWorker, x: np.ndarray) -> None:
    """Healthy ticks at rest at q₀ until the worker has all k reactions (or TIMEOUT)."""
    deadline = time.monotonic() + TIMEOUT
    stamp = 0.0
    while len(worker.ready) < K and time.monotonic() < deadline and worker.alive:
        for _ in range(OBSERVE_EVERY):
            stamp += 1e-3
            worker.observe(query(Q0, x, stamp))
        time.sleep(0.05)
    assert len(worker.ready) == K, f'{len(worker.ready)} of {K} after {TIMEOUT} s'


def assert_same_reaction(got: Reaction, expected: Reaction) -> None:
    """The worker's reaction is the in-process one: the same plan (or none) and choice."""
    assert (got.plan is None) == (expected.plan is None)
    if got.plan is not None and expected.plan is not None:
        for name in ('q', 'v', 'a', 'tau'):
            np.testing.assert_allclose(
                getattr(got.plan, name), getattr(expected.plan, name), rtol=0, atol=PLAN_TOL
            )
        np.testing.assert_array_equal(got.plan.unactuated, expected.plan.unactuated)
    assert (got.choice is None) == (expected.choice is None)
    if got.choice is not None and expected.choice is not None:
        assert got.choice.use_plan == expected.choice.use_plan
        assert got.choice.rms_plan == pytest.approx(expected.choice.rms_plan, rel=1e-9)
        assert got.choice.rms_qp == pytest.approx(expected.choice.rms_qp, rel=1e-9)


@pytest.fixture(scope='module')
def precomputed(config: ControllerConfig, x_hold: np.ndarray) -> Iterator[ReactionWorker]:
    """A worker that has precomputed every single failure at rest at q₀ (read only)."""
    w = ReactionWorker(config)
    try:
        precompute_at_rest(w, x_hold)
        yield w
    finally:
        w.close()


@pytest.fixture(scope='module')
def shy_in_process(
    config: ControllerConfig, x_hold: np.ndarray, precomputed: ReactionWorker
) -> Reaction:
    """The ShY reaction at rest at q₀, computed here at the stamp of the worker's (the
    rollouts sample the plan at t − t0, whose round-off depends on the stamp)."""
    stamp = precomputed.ready[SHY.tobytes()].stamp
    return ReactionPolicy(config).react(query(Q0, x_hold, stamp, SHY))


@pytest.fixture
def worker(config: ControllerConfig) -> Iterator[ReactionWorker]:
    """A fresh worker for one test."""
    w = ReactionWorker(config)
    yield w
    w.close()


def test_precomputes_every_single_failure_while_at_rest(
    precomputed: ReactionWorker, x_hold: np.ndarray, shy_in_process: Reaction
) -> None:
    """Healthy ticks at rest make the worker compute the reaction of each joint's failure
    from that state, each filed under its own failure; the ShY one equals the in-process
    policy's reaction from that state (plan to 1e-9, rollout errors to 1e-9 relative)."""
    assert set(precomputed.ready) == {u.tobytes() for u in precomputed.singles()}
    for key, r in precomputed.ready.items():
        np.testing.assert_array_equal(r.q, Q0)
        np.testing.assert_array_equal(r.x, x_hold)
        assert r.key == key and r.choice is not None
        if r.plan is not None:
            assert r.plan.unactuated.tobytes() == key
    shy = precomputed.ready[SHY.tobytes()]
    assert shy.plan is not None  # ShY: the plan is chosen (a test of both branches)
    assert_same_reaction(shy, shy_in_process)


def test_failure_at_the_precomputed_state_is_answered_at_once(
    precomputed: ReactionWorker, x_hold: np.ndarray, shy_in_process: Reaction
) -> None:
    """A failure within the tolerances of the precomputed state gets its reaction in the
    same call: the in-process plan (1e-9), re-timed to start at the failure, so that sampled
    at the failure it gives the start state and one plan step later the next knot."""
    q = Q0 + 0.5 * precomputed.q_tol
    got = precomputed.request(query(q, x_hold, 42.0, SHY))
    assert got is not None and got.plan is not None and precomputed.last_miss == ''
    assert got.plan.t0 == 42.0
    assert_same_reaction(got, shy_in_process)
    expected = shy_in_process.plan
    assert expected is not None
    ref = np.zeros((3, K))
    for i, t in ((0, 42.0), (1, 42.0 + expected.dt)):
        got.plan.sample(t, ref[0], ref[1], ref[2])
        np.testing.assert_allclose(ref[0], expected.q[i], rtol=0, atol=PLAN_TOL)


def test_failure_elsewhere_is_computed_on_demand(
    worker: ReactionWorker, config: ControllerConfig, x_hold: np.ndarray
) -> None:
    """From a state with nothing precomputed the answer comes later, and it is the reaction
    from that state: the in-process policy's from the same state (1e-9)."""
    q = Q0.copy()
    q[3] -= 0.1  # elbow
    assert worker.request(query(q, x_hold, 50.0, SHY)) is None
    assert worker.last_miss == 'none precomputed'
    got = wait_for(worker, lambda: worker.poll(query(q, x_hold, 50.0, SHY)))
    assert got.stamp == 50.0 and np.array_equal(got.q, q)
    assert_same_reaction(got, ReactionPolicy(config).react(query(q, x_hold, 50.0, SHY)))


def test_a_failing_reaction_is_answered_with_the_qp_alone(
    worker: ReactionWorker, config: ControllerConfig, x_hold: np.ndarray
) -> None:
    """A job whose reaction raises in the worker (a fault mask of the wrong length: the
    planner raises IndexError, which the policy does not catch) is answered with the QP
    alone (no plan, no choice) from that job's state, and the worker lives on and answers
    the next job with a plan. (Without the worker's handler the process would die and the
    second answer never come.)"""
    bad = np.zeros(K - 1, dtype=bool)
    bad[2] = True
    with pytest.raises(IndexError):
        ReactionPolicy(config).react(query(Q0, x_hold, 1.0, bad))
    assert worker.request(query(Q0, x_hold, 1.0, bad)) is None
    got = wait_for(worker, lambda: worker.poll(query(Q0, x_hold, 1.0, bad)))
    assert got.plan is None and got.choice is None
    assert got.stamp == 1.0 and got.key == bad.tobytes()
    assert worker.alive
    assert worker.request(query(Q0, x_hold, 2.0, SHY)) is None
    good = wait_for(worker, lambda: worker.poll(query(Q0, x_hold, 2.0, SHY)))
    assert good.stamp == 2.0 and good.plan is not None


def test_a_plan_arriving_late_is_asked_for_again(
    config: ControllerConfig, x_hold: np.ndarray
) -> None:
    """When a requested plan arrives after the arm has moved more than late_tol off it,
    it is not taken: the reaction is asked for again from the state at that moment, and
    what is taken is the plan from there (its stamp and start state are the moved ones,
    and it equals the in-process plan from that state). (Taking the late plan would give
    the reaction of the first state.)"""
    always_plan = dataclasses.replace(
        config, fault_plan=dataclasses.replace(config.fault_plan, select=False)
    )
    w = ReactionWorker(always_plan)
    try:
        assert w.request(query(Q0, x_hold, 10.0, SHY)) is None
        moved = Q0.copy()
        moved[3] -= 3.0 * w.late_tol  # the elbow, far off any plan from q₀ 50 ms later
        late = query(moved, x_hold, 10.05, SHY)
        got = wait_for(w, lambda: w.poll(late))
    finally:
        w.close()
    assert got.stamp == 10.05 and np.array_equal(got.q, moved)
    assert got.plan is not None
    np.testing.assert_allclose(got.plan.q[0], moved, rtol=0, atol=1e-12)
    assert_same_reaction(got, ReactionPolicy(always_plan).react(late))


def test_a_moving_arm_is_not_precomputed(worker: ReactionWorker, x_hold: np.ndarray) -> None:
    """Healthy ticks with the arm moving faster than v_tol send no precomputation (a plan
    from a moving state would be stale by the failure); the same ticks at rest send one
    batch of every single failure once the arm has rested ``REST_DWELL`` (a motion's
    turning point is no rest). (Without the skip the moving ticks would send it.)"""
    moving = 2.0 * worker.v_tol * np.ones(K)
    stamp = 0.0
    for _ in range(3 * OBSERVE_EVERY):
        stamp += 1e-3
        worker.observe(ReactionQuery(Q0, moving, x_hold, Q0, HEALTHY, stamp))
    assert worker.batches == 0 and not worker._pending
    assert worker.diagnostics()['fault_reaction_batches'] == '0'
    dwell = int(round(REST_DWELL / 1e-3))
    for _ in range(dwell):
        stamp += 1e-3
        worker.observe(query(Q0, x_hold, stamp))
    assert worker.batches == 0  # a turning point of a motion is no rest yet
    for _ in range(OBSERVE_EVERY):
        stamp += 1e-3
        worker.observe(query(Q0, x_hold, stamp))
    assert worker.batches == 1
    assert set(worker._pending) == {u.tobytes() for u in worker.singles()}


def test_worker_ends_with_close(config: ControllerConfig) -> None:
    """close() asks the worker to stop and it exits by itself (exit code 0, not killed)."""
    w = ReactionWorker(config)
    assert w.alive
    w.close(timeout=TIMEOUT)  # start-up included: the child reads the stop once it is up
    assert not w.alive and w._process.exitcode == 0


def test_close_terminates_a_worker_that_does_not_stop(config: ControllerConfig) -> None:
    """A worker that does not read the stop within the timeout (here stopped with SIGSTOP,
    as a hung native call would leave it) is terminated: once it runs again it dies of
    SIGTERM instead of exiting by itself. (Without the fallback it would exit 0 after
    SIGCONT, having read the stop.)"""
    w = ReactionWorker(config)
    pid = w._process.pid
    assert pid is not None
    os.kill(pid, signal.SIGSTOP)
    try:
        w.close(timeout=0.5)
    finally:
        os.kill(pid, signal.SIGCONT)
    w._process.join(TIMEOUT)
    assert w._process.exitcode == -signal.SIGTERM


def test_a_dead_worker_leaves_the_qp_alone(config: ControllerConfig, x_hold: np.ndarray) -> None:
    """Killed, the worker answers nothing and raises nothing: the core runs the QP alone,
    its torque that of a core without fault plans on the same states (its failed joint
    still gets exactly 0 N·m), and the reaction stays pending."""
    w = ReactionWorker(config)
    w._process.kill()  # what an OOM kill or a crash in a native library would do
    w._process.join(TIMEOUT)
    assert not w.alive
    assert w.request(query(Q0, x_hold, 1.0, SHY)) is None
    assert w.poll(query(Q0, x_hold, 1.1, SHY)) is None
    assert w.diagnostics()['fault_reaction_worker'] == 'dead'
    core = ControllerCore(config, reactions=w)
    alone = ControllerCore(
        dataclasses.replace(
            config, fault_plan=dataclasses.replace(config.fault_plan, enabled=False)
        )
    )
    target = TaskTarget(x_hold)
    for c in (core, alone):
        c.set_fault_mask(SHY.astype(float))
    for i in range(3):
        out = core.step(Q0, ZERO, target, stamp=1.0 + 1e-3 * i)
        ref = alone.step(Q0, ZERO, target, stamp=1.0 + 1e-3 * i)
        assert out.tau[2] == 0.0 and not out.plan_active
        np.testing.assert_array_equal(out.tau, ref.tau)
    assert core.reaction_status.pending and core.reaction_status.chosen == 'pending'
    w.close()


def test_a_reconfigured_worker_plans_with_the_new_gains(
    config: ControllerConfig, x_hold: np.ndarray
) -> None:
    """After ``reconfigure`` (what the node does on a gain change) the worker forgets what
    it had and answers a failure as an in-process policy built with the new gains does
    (the rollouts' predicted RMS of the QP alone, to 1e-9 m), which differs from the old
    gains' answer: the child really took the new configuration."""
    new = with_changes(config, {'osc.kp': 100.0, 'osc.kv': 20.0})
    w = ReactionWorker(config)
    try:
        w.ready[b'stale'] = None  # type: ignore[assignment]  # as if precomputed before
        w.reconfigure(new)
        assert w.ready == {} and w.reconfigured == 1
        assert w.request(query(Q0, x_hold, 7.0, SHY)) is None
        got = wait_for(w, lambda: w.poll(query(Q0, x_hold, 7.0, SHY)))
    finally:
        w.close()
    assert got.choice is not None
    expected = ReactionPolicy(new).react(query(Q0, x_hold, 7.0, SHY)).choice
    before = ReactionPolicy(config).react(query(Q0, x_hold, 7.0, SHY)).choice
    assert expected is not None and before is not None
    assert got.choice.rms_qp == pytest.approx(expected.rms_qp, abs=1e-9)
    assert abs(before.rms_qp - expected.rms_qp) > 1e-6
