"""Tests of the fault-reaction worker process (uosc_ros.reactions.worker), for real.

The worker is a spawned process running Crocoddyl and the rollouts; the tests drive it
through its pipe as the controller node does, and compare its answers with the same
computation done here, in-process.
"""

from __future__ import annotations

import time
from collections.abc import Iterator

import numpy as np
import pytest

from uosc_ros.config import ControllerConfig, load_controller_config
from uosc_ros.core.controller import ControllerCore
from uosc_ros.core.reaction import Reaction, ReactionQuery
from uosc_ros.model import RobotModel
from uosc_ros.reactions.policy import ReactionPolicy
from uosc_ros.reactions.worker import OBSERVE_EVERY, ReactionWorker
from uosc_ros.types import TaskTarget

pytestmark = [pytest.mark.slow]

Q0 = np.array([0.56, -0.2, 0.0, -1.0, 0.0, 0.0, 0.0])  # [rad]
SHY = np.eye(7, dtype=bool)[2]
ZERO = np.zeros(7)
TIMEOUT = 180.0  # [s] seven reactions on a loaded 2-core machine, at nice 10


@pytest.fixture(scope='module')
def config() -> ControllerConfig:
    return load_controller_config(
        mode='dynamics_qp',
        fault_plan={'enabled': True},
        dynamics_qp={'task_weight': (100.0, 100.0, 100.0)},
    )


@pytest.fixture(scope='module')
def worker(config: ControllerConfig) -> Iterator[ReactionWorker]:
    w = ReactionWorker(config)
    yield w
    w.close()


def x0(config: ControllerConfig) -> np.ndarray:
    return RobotModel(config.resolved_urdf(), config.ee_frame, list(config.joints)).ee_position(Q0)


def query(
    q: np.ndarray, x: np.ndarray, stamp: float, unactuated: np.ndarray = ~SHY & SHY
) -> ReactionQuery:
    """What the core tells its reaction source at one tick (posture q₀, at rest)."""
    return ReactionQuery(q, ZERO, x, Q0, unactuated, stamp)


def precompute_at_rest(worker: ReactionWorker, x: np.ndarray) -> None:
    """Healthy ticks at rest at q₀ until the worker has all 7 reactions (or TIMEOUT)."""
    deadline = time.monotonic() + TIMEOUT
    stamp = 0.0
    while len(worker.ready) < 7 and time.monotonic() < deadline:
        for _ in range(OBSERVE_EVERY):
            stamp += 1e-3
            worker.observe(query(Q0, x, stamp))
        time.sleep(0.05)


def test_precomputes_every_single_failure_while_at_rest(
    worker: ReactionWorker, config: ControllerConfig
) -> None:
    """Healthy ticks at rest make the worker compute the reaction of each joint's failure
    from that state; the ShY one equals the in-process policy's reaction from that state."""
    x = x0(config)
    precompute_at_rest(worker, x)
    assert len(worker.ready) == 7, f'{len(worker.ready)} of 7 after {TIMEOUT} s'
    assert all(np.array_equal(r.q, Q0) for r in worker.ready.values())
    shy = worker.ready[SHY.tobytes()]
    reaction = ReactionPolicy(config).react(query(Q0, x, shy.stamp, SHY))
    plan = reaction.plan
    assert shy.plan is not None and plan is not None and shy.choice is not None
    assert shy.choice.use_plan and reaction.choice is not None and reaction.choice.use_plan
    np.testing.assert_allclose(shy.plan.q, plan.q, atol=1e-9)


def test_failure_at_the_precomputed_state_is_answered_at_once(
    worker: ReactionWorker, config: ControllerConfig
) -> None:
    """A failure within the tolerances of the precomputed state gets its reaction in the
    same call, its plan re-timed to start at the failure."""
    precompute_at_rest(worker, x0(config))  # at once if the previous test did it
    r = worker.ready.get(SHY.tobytes())
    assert r is not None
    q = Q0 + 0.5 * worker.q_tol
    got = worker.request(query(q, x0(config), 42.0, SHY))
    assert got is not None and got.plan is not None and r.plan is not None
    assert got.plan.t0 == 42.0
    np.testing.assert_array_equal(got.plan.q, r.plan.q)


def test_failure_elsewhere_is_computed_on_demand(
    worker: ReactionWorker, config: ControllerConfig
) -> None:
    """From a state outside the tolerances the answer comes later, from that state."""
    q = Q0.copy()
    q[3] -= 0.1  # elbow
    x = x0(config)
    assert worker.request(query(q, x, 50.0, SHY)) is None
    deadline = time.monotonic() + TIMEOUT
    got: Reaction | None = None
    while got is None and time.monotonic() < deadline:
        time.sleep(0.05)
        got = worker.poll(query(q, x, 50.0, SHY))  # the arm has not moved (late_tol)
    assert got is not None, 'no answer'
    assert got.stamp == 50.0 and np.array_equal(got.q, q)


def test_worker_ends_with_close(config: ControllerConfig) -> None:
    w = ReactionWorker(config)
    assert w.alive
    w.close()
    assert not w.alive


def test_a_dead_worker_leaves_the_qp_alone(config: ControllerConfig) -> None:
    """Killed, the worker answers nothing and raises nothing: the core runs the QP alone
    (its failed joint still gets exactly 0 N·m)."""
    w = ReactionWorker(config)
    w._process.kill()  # what an OOM kill or a crash in a native library would do
    w._process.join(10.0)
    assert not w.alive
    assert w.request(query(Q0, x0(config), 1.0, SHY)) is None
    assert w.poll(query(Q0, x0(config), 1.1, SHY)) is None
    assert w.diagnostics()['fault_reaction_worker'] == 'dead'
    core = ControllerCore(config, reactions=w)
    target = TaskTarget(core.model.ee_position(Q0))
    core.set_fault_mask(SHY.astype(float))
    for i in range(3):
        out = core.step(Q0, ZERO, target, stamp=1.0 + 1e-3 * i)
        assert out.tau[2] == 0.0 and np.all(np.isfinite(out.tau)) and not out.plan_active
    assert core.reaction_status.pending and core.reaction_status.chosen == 'pending'
    w.close()
