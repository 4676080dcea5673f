"""Fault reactions computed in a separate process, so the 1 kHz loop never waits for them.

Choosing the reaction to a failure (:class:`~uosc_ros.reactions.policy.ReactionPolicy`:
the fault plan and the rollouts that decide whether to track it) takes seconds of CPU and
holds the GIL. The offline runner simply waits for it (:class:`InlineReactions`); a live
controller cannot. :class:`ReactionWorker` runs the same policy in a child process
(``multiprocessing`` spawn, niced) and works ahead:

- while the arm is healthy and at rest, it computes the reaction to the failure of each
  single joint from the current state, target and posture (refreshed when they move);
- on a failure, a precomputed reaction whose start state is within ``q_tol``,
  ``v_tol_fault`` and ``x_tol`` of the state at the failure is used at once, its plan
  re-timed to start at the failure (the velocity tolerance is wide because the failed
  joint has been swinging for the few milliseconds it took the mask to arrive); a
  recovery plan the arm is no longer at the start of, but on — the failed joint swinging
  as the plan says it does τ after the failure, τ ≤ ``anchor_window`` — is re-timed to
  have started τ ago; one the arm is near, within ``off_plan_basin`` tolerances (the
  healthy joints held while the announcement travelled), is taken the same way and
  re-planned from the measured state at once (:mod:`uosc_ros.reactions.late_failure`);
- while the healthy arm moves (``fault_plan.kind: recovery``), it keeps one what-if plan
  per single joint fresh along the motion, one joint at a time
  (:mod:`uosc_ros.reactions.what_if`); a failure while moving takes its joint's newest one
  re-timed to the failure and re-plans it from the measured state at once;
- otherwise (a failure while moving without a what-if plan, two joints at once) it is
  computed on demand from the state
  at the failure, while the QP runs alone; a plan that arrives late is taken only if the
  arm is still within ``late_tol`` of where the plan says it should be by then, and asked
  for again from the new state otherwise.

With ``fault_plan.kind: recovery`` the child runs
:class:`~uosc_ros.reactions.recovery_policy.RecoveryPolicy` instead: the same precomputation
at rest gives, per joint, a recovery session started from the rest state (its equilibrium
and first plan); after the failure :meth:`ReactionWorker.refresh` asks for a re-plan from
the measured state every ``fault_plan.replan_period`` (one request in flight) and hands the
newest plan to the core, which tracks the plan in force and never waits.

Nothing here depends on ROS.
"""

from __future__ import annotations

import dataclasses
import multiprocessing as mp
from collections import deque

import numpy as np

from uosc_ros.config import ControllerConfig, FaultPlanKind
from uosc_ros.core.reaction import Reaction, ReactionQuery
from uosc_ros.reactions.late_failure import (
    ANCHOR_WINDOW,
    OFF_PLAN_BASIN,
    Q_TOL,
    V_TOL_FAULT,
    X_TOL,
    locate_late,
    qp_alone_stands,
    retimed_to,
    starts_here,
)
from uosc_ros.reactions.what_if import (
    REST_DWELL,
    WhatIfRotation,
    moving,
    ranked_qp_alone,
    single_failures,
    take_what_if,
)
from uosc_ros.reactions.worker_child import serve, sigint_ignored
from uosc_ros.reactions.worker_messages import (
    Batch,
    FromChild,
    Job,
    NewConfig,
    Replanned,
    ReplanRequest,
    ToChild,
    WhatIf,
    WhatIfPlanned,
)

OBSERVE_EVERY = 50  # healthy ticks between two looks at the worker's pipe
REFRESH_EVERY = 5  # ticks of a recovery between two looks at the pipe for a re-plan


class ReactionWorker:
    """The parent side: non-blocking requests and answers (see the module docstring)."""

    def __init__(
        self,
        config: ControllerConfig,
        refresh_period: float = 2.0,
        q_tol: float = Q_TOL,
        v_tol: float = 0.05,
        v_tol_fault: float = V_TOL_FAULT,
        x_tol: float = X_TOL,
        late_tol: float = 0.1,
        nice: int = 10,
    ) -> None:
        self.q_tol, self.v_tol, self.x_tol, self.late_tol = q_tol, v_tol, x_tol, late_tol
        self.v_tol_fault = v_tol_fault
        # [s] how late a failure may be known for a precomputed recovery plan to be
        # re-timed to it (the mask's trip: ~20 ms live; the detector: ~25 ms)
        self.anchor_window = ANCHOR_WINDOW
        self.anchored = 0  # reactions re-timed to a failure known late
        # A recovery plan the arm is off by at most this many tolerances (q_tol, v_tol_fault)
        # is still taken, re-timed, and re-planned at once (OFF_PLAN_BASIN).
        self.off_plan_basin = OFF_PLAN_BASIN
        self.off_plan = 0  # reactions taken that way
        self.refresh_period = refresh_period
        ctx = mp.get_context('spawn')
        self._conn, child = ctx.Pipe()
        self._process = ctx.Process(
            target=serve, args=(child, config, nice), name='uosc-fault-reactions', daemon=True
        )
        with sigint_ignored():
            self._process.start()
        child.close()
        self.k = len(config.joints)
        self._singles = single_failures(config)
        # The last healthy state ``observe`` saw (q, q̇, hand target), for ``ready_count``.
        self._healthy: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self.ready: dict[bytes, Reaction] = {}
        self._pending: dict[bytes, float] = {}  # key → stamp of the outstanding request
        self._batch_stamp = -np.inf
        self._ticks = 0
        self._seen = -np.inf  # [s] the stamp of the last look
        self.batches = 0  # precompute batches sent
        self.last_miss = ''  # why the last failure found no usable precomputed reaction
        self.reconfigured = 0  # configurations sent since start
        self.recovery = config.fault_plan.kind is FaultPlanKind.RECOVERY
        self.replan_period = config.fault_plan.replan_period
        self._taken: dict[bytes, Reaction] = {}  # the reaction in force per failure
        self._replanned: dict[bytes, Reaction] = {}  # re-plans arrived, not yet taken
        self._replan_out: float | None = None  # stamp of the re-plan in flight
        self._next_replan = -np.inf
        self._refresh_ticks = 0
        self.replans_sent = 0
        self.replans_taken = 0
        self.replan_latency: deque[float] = deque(maxlen=200)  # [s] request → arrival (sim)
        self.rotation = WhatIfRotation(self._singles if self.recovery else [])
        self.moving = False  # the arm moved at the last healthy look (every OBSERVE_EVERY)
        self._rest_since: float | None = -np.inf  # stamp since which the arm rests

    # -- the pipe --------------------------------------------------------------------------

    def _drain(self) -> None:
        try:
            while self._conn.poll():
                msg: FromChild = self._conn.recv()
                if isinstance(msg, WhatIfPlanned):
                    self.rotation.answered(msg.stamp)
                    if msg.reaction is not None:
                        self._keep(msg.reaction)
                    continue
                if isinstance(msg, Replanned):
                    if self._replan_out == msg.stamp:
                        self._replan_out = None
                    if msg.reaction is not None:
                        self._replanned[msg.key] = msg.reaction
                    continue
                r = msg
                self._keep(r)
                if self._pending.get(r.key, np.inf) <= r.stamp:
                    del self._pending[r.key]
        except (EOFError, OSError):
            pass  # the worker died: no more plans, the QP alone runs

    def _keep(self, r: Reaction) -> None:
        """Keep ``r`` unless a reaction from a later state is already kept: a rest job
        under way when the arm began to move answers after the what-ifs that followed it."""
        kept = self.ready.get(r.key)
        if kept is None or kept.stamp <= r.stamp:
            self.ready[r.key] = r

    def _send(self, msg: ToChild) -> None:
        try:
            self._conn.send(msg)
        except (OSError, BrokenPipeError):
            pass

    @property
    def alive(self) -> bool:
        return self._process.is_alive()

    # -- what the controller calls ---------------------------------------------------------

    def _valid(
        self, r: Reaction, q: np.ndarray, v: np.ndarray, x: np.ndarray, v_tol: float
    ) -> bool:
        return starts_here(r, (q, v, x), (self.q_tol, v_tol), self.x_tol)

    def singles(self) -> list[np.ndarray]:
        """The single-joint failures precomputed while healthy (``fault_plan.precompute``)."""
        return self._singles

    def observe(self, query: ReactionQuery) -> None:
        """A healthy tick: now and then, precompute the reactions of the current state."""
        self._ticks += 1
        if self._ticks % OBSERVE_EVERY:
            return
        self._drain()
        if query.stamp < self._seen:
            self._new_timeline()
        self._seen = query.stamp
        self.moving = moving(query.v)  # the what-if module's rule, as the inline source's
        if self._healthy is None:
            self._healthy = (query.q.copy(), query.v.copy(), query.x.copy())
        else:
            for kept, now in zip(self._healthy, (query.q, query.v, query.x), strict=True):
                np.copyto(kept, now)
        if self.moving:  # what-if plans along the motion
            self._rest_since = None
            if self._pending:  # the precomputation at rest is stale: drop what is queued
                self._send(Batch(()))
                self._pending.clear()
            qp_alone = {k for k, r in self.ready.items() if ranked_qp_alone(r)}
            unactuated = self.rotation.due(query.stamp, qp_alone)
            if unactuated is not None:
                self._send(WhatIf(Job.of(unactuated, query, False)))
            return
        if self._rest_since is None:
            self._rest_since = query.stamp
        if query.stamp - self._rest_since < REST_DWELL:
            return  # a turning point of a motion is no rest
        if self._pending or query.stamp - self._batch_stamp < self.refresh_period:
            return
        stale = [u for u in self.singles() if not self._fresh(u.tobytes(), query)]
        if not stale:
            return
        self._batch_stamp = query.stamp
        self.batches += 1
        jobs = tuple(Job.of(u, query, False) for u in stale)
        for job in jobs:
            self._pending[job.key] = query.stamp
        self._send(Batch(jobs))

    def _new_timeline(self) -> None:
        """The clock went back (an arm restarted on a new time base): what was planned
        and when belongs to the old one."""
        self.ready.clear()
        self._pending.clear()
        self._rest_since = None
        self._batch_stamp = -np.inf
        self.rotation.restart()

    def ready_count(self) -> int:
        """The failures ready now: their kept reaction holds for the last healthy state (the
        precompute tolerances of ``_fresh``) and no precomputation of them is under way. A
        what-if plan made during the start-up's sag is kept too; counted as ready while the
        rest plan was still being computed, a failure took that unranked plan and its
        re-plans queued behind the rest job (live, 2026-12-24: 0 of 1 answered in 3 s)."""
        if self._healthy is None:
            return 0
        q, v, x = self._healthy
        count = 0
        for single in self._singles:
            key = single.tobytes()
            r = self.ready.get(key)
            if r is not None and key not in self._pending and self._valid(r, q, v, x, self.v_tol):
                count += 1
        return count

    def _fresh(self, key: bytes, query: ReactionQuery) -> bool:
        r = self.ready.get(key)
        return r is not None and self._valid(r, query.q, query.v, query.x, self.v_tol)

    def request(self, query: ReactionQuery) -> Reaction | None:
        """At a failure: a precomputed reaction re-timed to the failure, or None (computing)."""
        self._drain()
        q, v, x = query.q, query.v, query.x
        key = query.unactuated.tobytes()
        r = self.ready.get(key)
        if r is not None and self._valid(r, q, v, x, self.v_tol_fault):
            self.last_miss = ''
            return self._in_force(retimed_to(r, query.stamp), query)
        if qp_alone_stands(r, query, self.x_tol) or (self.moving and ranked_qp_alone(r)):
            assert r is not None  # checked by qp_alone_stands, ranked_qp_alone
            self.last_miss = ''
            return self._in_force(dataclasses.replace(r, stamp=query.stamp), query)
        tolerance = (self.q_tol, self.v_tol_fault)
        late = locate_late(r, query, tolerance, self.x_tol, self.anchor_window)
        if late is not None and late.usable(self.off_plan_basin):
            # Known late: the recovery plan re-timed to where the arm is on it, re-planned
            # from the measured state at once (uosc_ros.reactions.late_failure).
            if late.on_plan:
                self.anchored += 1
                self.last_miss = ''
            else:
                self.off_plan += 1
                self.last_miss = (
                    f'known {1e3 * late.late:.0f} ms late, {late.distance:.2g} tolerances off '
                    'the precomputed plan: tracked, re-planned at once'
                )
            return self._in_force(late.reaction, query)
        what_if = take_what_if(r, query, self.moving)
        if what_if is not None:  # kept fresh along the motion
            assert r is not None  # take_what_if checked it
            self.rotation.taken += 1
            made = 'what-if plan' if moving(r.v) else 'plan precomputed at rest'
            self.last_miss = (
                f'a failure while moving: the {made} {1e3 * (query.stamp - r.stamp):.0f} ms '
                'old taken, re-planned at once'
            )
            return self._in_force(what_if, query)
        self.last_miss = (
            'none precomputed'
            if r is None
            else f'moved since: |dq| {np.max(np.abs(r.q - q)):.3g} rad, '
            f'|dv| {np.max(np.abs(r.v - v)):.3g} rad/s, |dx| {np.linalg.norm(r.x - x):.3g} m'
            + ('' if late is None else f', {late.distance:.2g} tolerances off the plan')
        )
        self._ask(query)
        return None

    def _ask(self, query: ReactionQuery) -> None:
        """An urgent reaction from this state (ahead of any precomputation)."""
        self._pending[query.unactuated.tobytes()] = query.stamp
        self._send(Job.of(query.unactuated, query, True))

    def poll(self, query: ReactionQuery) -> Reaction | None:
        """While a requested reaction is outstanding: it, once it came and still fits."""
        key = query.unactuated.tobytes()
        asked = self._pending.get(key)
        if asked is not None:
            self._drain()
            if key in self._pending:
                return None
        r = self.ready.get(key)
        if r is None or (asked is not None and r.stamp < asked):
            return None
        if r.plan is None:
            return self._in_force(r, query)
        ref = np.zeros((3, self.k))
        r.plan.sample(query.stamp, ref[0], ref[1], ref[2])
        if np.max(np.abs(ref[0] - query.q)) <= self.late_tol:
            return r
        # Too late for this plan: the arm has moved off it. Ask again from here.
        self._ask(query)
        return None

    def _in_force(self, reaction: Reaction, query: ReactionQuery) -> Reaction:
        """Keep the reaction the core takes now (a recovery re-plans it at once)."""
        self._taken[reaction.key] = reaction
        self._replanned.pop(reaction.key, None)
        self._next_replan = query.stamp
        return reaction

    def refresh(self, query: ReactionQuery) -> Reaction | None:
        """A recovery in force: every ``replan_period`` ask for a re-plan from the measured
        state (one in flight), and hand over the newest one when it has come."""
        if not self.recovery:
            return None
        self._refresh_ticks += 1
        if self._refresh_ticks % REFRESH_EVERY:
            return None
        self._drain()
        key = query.unactuated.tobytes()
        taken = self._taken.get(key)
        if taken is None:
            return None
        newer = self._replanned.pop(key, None)
        if newer is not None and newer.stamp > taken.stamp:
            self._taken[key] = taken = newer
            self.replans_taken += 1
            self.replan_latency.append(query.stamp - newer.stamp)
        else:
            newer = None
        if (
            self._replan_out is None
            and taken.recovery_plan is not None
            and query.stamp >= self._next_replan
        ):
            q, v, x = query.q.copy(), query.v.copy(), query.x.copy()
            self._send(ReplanRequest(key, q, v, x, query.stamp, taken.recovery_plan.t0))
            self._replan_out = query.stamp
            self._next_replan = query.stamp + self.replan_period
            self.replans_sent += 1
        return newer

    def reconfigure(self, config: ControllerConfig) -> None:
        """Plan with ``config`` from now on (the controller's gains or weights changed):
        the child rebuilds its policy before its next job, and the reactions computed
        before are forgotten (the next healthy ticks precompute them again). A job the
        child is working on at that moment still arrives, made with the previous settings."""
        self._drain()
        self._send(NewConfig(config))
        self.ready.clear()
        self._batch_stamp = -np.inf
        self.reconfigured += 1

    def diagnostics(self) -> dict[str, str]:
        """Precomputed reactions (``fault_reactions_ready``: :meth:`ready_count`), the worker's
        health, the last miss."""
        self._drain()
        ready = self.ready_count()
        values = {
            'fault_reactions_ready': f'{ready}/{len(self._singles)}',
            'fault_reaction_worker': 'alive' if self.alive else 'dead',
            'fault_reaction_batches': str(self.batches),
        }
        if self.last_miss:
            values['fault_reaction_miss'] = self.last_miss
        if self.recovery:
            values['fault_reactions_retimed'] = str(self.anchored)
            values['fault_reactions_off_plan'] = str(self.off_plan)
            values['recovery_replans'] = f'{self.replans_taken}/{self.replans_sent}'
            values['fault_reactions_what_if'] = f'{self.rotation.taken}/{self.rotation.sent}'
            if self.replan_latency:
                late = np.array(self.replan_latency)
                values['recovery_replan_latency_p50_ms'] = f'{1e3 * np.median(late):.0f}'
                values['recovery_replan_latency_p99_ms'] = f'{1e3 * np.percentile(late, 99):.0f}'
        return values

    def close(self, timeout: float = 2.0) -> None:
        self._send(None)
        self._process.join(timeout)
        if self._process.is_alive():
            self._process.terminate()
            self._process.join(timeout)
        self._conn.close()
