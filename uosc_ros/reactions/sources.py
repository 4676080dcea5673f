"""Reaction sources that answer in the tick: inline (the offline runner) and logged (replays).

:class:`InlineRecovery` is the inline source of ``fault_plan.kind: recovery``: it emulates
the worker's timing in simulated time (module :mod:`uosc_ros.reactions.worker`): the first
plan of a single-joint failure from rest is used at once (the worker precomputes those at
rest); a first plan while moving or of several joints failing at once, and every re-plan,
become available only after the delay the source's plan clock gives
(:mod:`uosc_ros.reactions.plan_clock`: the measured solve time by default, a fixed latency,
or the modelled cost of the work done), one request at a time, every ``replan_period``. A
single-joint failure while moving (known late: the arm swung since) first starts, untimed,
the session the worker would have precomputed at the last rest state it saw; if the arm
is near that plan (:func:`~uosc_ros.reactions.late_failure.locate_late`) it is taken at
once, re-timed, and re-planned, as the worker does; otherwise its equilibrium seeds the
timed first plan. While the healthy arm moves, the source keeps what-if plans fresh as the
worker does (:mod:`uosc_ros.reactions.what_if`: one joint at a time, each arriving after the
clock's delay), and a single-joint failure while moving takes its joint's newest one first.
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np

from uosc_ros.core.reaction import Reaction, ReactionQuery, ReactionSource
from uosc_ros.reactions.late_failure import (
    Q_TOL,
    V_TOL_FAULT,
    X_TOL,
    LateStart,
    locate_late,
    qp_alone_stands,
    retimed_to,
    starts_here,
)
from uosc_ros.reactions.plan_clock import METER, PlanClock, WallClock, Work
from uosc_ros.reactions.policy import ReactionPolicy, TargetPreview
from uosc_ros.reactions.recovery_policy import RecoveryPolicy
from uosc_ros.reactions.what_if import (
    REST_DWELL,
    WhatIfRotation,
    moving,
    ranked_qp_alone,
    single_failures,
    take_what_if,
)
from uosc_ros.reactions.worker import OBSERVE_EVERY

TICK = 1e-3  # [s] a plan's arrival is rounded up to the next tick


class InlineReactions(ReactionSource):
    """Computes each failure's reaction in the tick that sees it (seconds: offline only).

    :param policy: the reaction policy.
    :param preview: the task target at future times, when the caller knows it.
    """

    def __init__(self, policy: ReactionPolicy, preview: TargetPreview | None = None) -> None:
        self.policy = policy
        self.preview = preview
        self.last: Reaction | None = None

    def request(self, query: ReactionQuery) -> Reaction:
        self.last = self.policy.react(query, self.preview)
        return self.last

    def poll(self, query: ReactionQuery) -> Reaction | None:
        return self.last


class LoggedReactions(ReactionSource):
    """Answers a failure with the reaction a run logged (its plan starts at the logged
    failure, which the replay repeats): a replay times ticks, and the plan and rollouts
    are not a tick's work."""

    def __init__(self, reaction: Reaction) -> None:
        self.reaction = reaction

    def request(self, query: ReactionQuery) -> Reaction:
        return self.reaction

    def poll(self, query: ReactionQuery) -> Reaction:
        return self.reaction


class InlineRecovery(ReactionSource):
    """Recovery computed in the tick, timed as the worker would deliver it (module docstring).

    :param policy: the recovery sessions.
    :param preview: the task target at future times, when the caller knows it.
    :param clock: when a delayed plan arrives; None: after its measured solve time (the
        machine's load then shows in the results).
    """

    def __init__(
        self,
        policy: RecoveryPolicy,
        preview: TargetPreview | None = None,
        clock: PlanClock | None = None,
    ) -> None:
        self.policy = policy
        self.preview = preview
        self.clock: PlanClock = WallClock() if clock is None else clock
        self.period = policy.config.fault_plan.replan_period
        self.last: Reaction | None = None  # the reaction in force
        self._pending: tuple[float, Reaction] | None = None  # (arrival, reaction)
        self._next = np.inf  # [s] time of the next re-plan request
        self.solve_times: list[float] = []  # [s] every re-plan's wall time
        self.first_time = 0.0  # [s] the first plan's wall time (search included)
        self.replans = 0  # re-plans delivered
        self._rest: ReactionQuery | None = None  # the last state at rest (copies)
        self.late: LateStart | None = None  # a precomputed plan taken for a failure known late
        self._ticks = 0
        self.rotation = WhatIfRotation(single_failures(policy.config))
        self._what_if: tuple[float, Reaction] | None = None  # (arrival, the one in flight)
        self.what_ifs: dict[bytes, Reaction] = {}  # the newest arrived, per failure
        self._at_rest: dict[bytes, Reaction] = {}  # the worker's precomputation at rest
        self.moving = False  # the arm moved at the last healthy look (every OBSERVE_EVERY)
        self._rest_since: float | None = -np.inf  # stamp since which the arm rests

    @property
    def waiting(self) -> bool:
        """A plan was asked for and has not arrived (the first plan from scratch, a re-plan)."""
        return self._pending is not None

    def _arrival(self, stamp: float, took: float, work: Work) -> float:
        delay = self.clock.delay(took, work)
        return stamp + float(np.ceil(delay / TICK - 1e-9) * TICK)

    def observe(self, query: ReactionQuery) -> None:
        self._ticks += 1
        if self._what_if is not None and query.stamp >= self._what_if[0] - 1e-9:
            arrived = self._what_if[1]
            self.what_ifs[arrived.key], self._what_if = arrived, None
            self.rotation.answered(arrived.stamp)
        at_rest = not moving(query.v)
        if at_rest and self._rest is None:  # the first state at rest (the worker's first batch)
            self._rest = query.copy()
        if self._ticks % OBSERVE_EVERY:
            return
        self.moving = not at_rest  # the worker's last healthy look
        if at_rest:
            if self._rest_since is None:
                self._rest_since = query.stamp
            if query.stamp - self._rest_since >= REST_DWELL:  # as the worker precomputes
                self._rest = query.copy()
            return
        self._rest_since = None
        skip = {k for k, r in self._at_rest.items() if ranked_qp_alone(r)}
        unactuated = self.rotation.due(query.stamp, skip)
        if unactuated is None:
            return
        key = unactuated.tobytes()
        rest = self._rest_reaction(key, unactuated) if key not in self.what_ifs else None
        if ranked_qp_alone(rest):
            self.rotation.answered(query.stamp)  # the worker skips it: the QP alone stands
            return
        before = METER.read()  # the worker's what-if request of this tick
        asked = query.copy(unactuated)
        reaction = self.policy.what_if(asked, self.preview)
        work = METER.read() - before
        self._what_if = (self._arrival(query.stamp, reaction.compute_time, work), reaction)

    def _rest_reaction(self, key: bytes, unactuated: np.ndarray) -> Reaction | None:
        """The reaction the worker precomputed at the last rest state (untimed: at rest)."""
        rest = self._rest
        if rest is None:
            return None
        r = self._at_rest.get(key)
        if (
            r is None
            or np.max(np.abs(r.q - rest.q)) > Q_TOL
            or np.linalg.norm(r.x - rest.x) > X_TOL
        ):
            r = self.policy.start(replace(rest, unactuated=unactuated.copy()), self.preview)
            self._at_rest[key] = r
            self.what_ifs.pop(key, None)  # the precomputation replaced the session
        return r

    def _ready(self, key: bytes, unactuated: np.ndarray) -> Reaction | None:
        """The worker's newest reaction for ``key``: a what-if plan, or the rest one."""
        rest = self._rest_reaction(key, unactuated)
        what_if = self.what_ifs.get(key)
        if what_if is not None and (rest is None or what_if.stamp > rest.stamp):
            return what_if
        return rest

    def request(self, query: ReactionQuery) -> Reaction | None:
        is_moving = moving(query.v)
        single = int(np.count_nonzero(query.unactuated)) == 1  # the worker precomputes these
        if is_moving and single:  # what the worker holds for it: the rest plan, a what-if
            r = self._ready(query.unactuated.tobytes(), query.unactuated)
            state = (query.q, query.v, query.x)
            if r is not None and starts_here(r, state, (Q_TOL, V_TOL_FAULT), X_TOL):
                self.first_time = 0.0  # the worker's: taken as it stands, re-timed to now
                self.last, self._pending = retimed_to(r, query.stamp), None
                self._next = query.stamp  # re-planned from the measured state at once
                return self.last
            if qp_alone_stands(r, query, X_TOL) or (self.moving and ranked_qp_alone(r)):
                assert r is not None  # checked by qp_alone_stands, ranked_qp_alone
                self.first_time = 0.0
                self.last, self._pending = r, None
                return r
            late = locate_late(r, query, (Q_TOL, V_TOL_FAULT), X_TOL)
            taken = late.reaction if late is not None and late.usable() else None
            self.late = late if taken is not None else None
            if taken is None:
                taken = take_what_if(r, query, self.moving)
                self.rotation.taken += taken is not None
            if taken is not None:  # as the worker takes it
                self.first_time = 0.0
                self.last, self._pending = taken, None
                self._next = query.stamp  # re-planned from the measured state at once
                return taken
        before = METER.read()
        reaction = self.policy.start(query, self.preview)
        work = METER.read() - before
        self.first_time = reaction.compute_time
        self._next = query.stamp  # re-planned from the measured state at once
        if not is_moving and single:
            self.last, self._pending = reaction, None  # precomputed at rest by the worker
            return reaction
        self.last = None
        self._pending = (self._arrival(query.stamp, reaction.compute_time, work), reaction)
        return None

    def poll(self, query: ReactionQuery) -> Reaction | None:
        if self._pending is not None and query.stamp >= self._pending[0] - 1e-9:
            self.last, self._pending = self._pending[1], None
            self._next = query.stamp
        return self.last

    def refresh(self, query: ReactionQuery) -> Reaction | None:
        newer = None
        if self._pending is not None and query.stamp >= self._pending[0] - 1e-9:
            newer, self._pending = self._pending[1], None
            self.last = newer
            self.replans += 1
        current = self.last
        if (
            self._pending is None
            and current is not None
            and current.recovery_plan is not None
            and query.stamp >= self._next - 1e-9
        ):
            before, start = METER.read(), time.perf_counter()
            state = (query.q.copy(), query.v.copy(), query.x.copy(), query.stamp)
            replanned = self.policy.replan(current.key, state, current.recovery_plan.t0)
            took = time.perf_counter() - start
            self.solve_times.append(took)
            if replanned is not None:
                work = METER.read() - before
                self._pending = (self._arrival(query.stamp, took, work), replanned)
            self._next = query.stamp + self.period
        return newer
