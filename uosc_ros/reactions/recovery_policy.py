"""The recovery as a fault reaction: one session per set of failed joints, answered as Reactions.

:class:`RecoveryPolicy` is what the reaction sources (inline for the offline runner, the
worker process for the node) run when ``fault_plan.kind`` is ``recovery``: ``start`` chooses
the goal equilibrium and solves the first plan from a state (at rest ahead of a failure, or
at the failure), ``replan`` re-plans a started session from a measured state. The answer is
a :class:`~uosc_ros.core.reaction.Reaction` whose ``policy`` is the plan to track when the
session's law is ``PLAN``, and None for ``STOP`` (a goal on a stop) and when no plan exists
(the dynamics QP alone); its ``recovery`` note carries e* for the diagnostics.

With ``fault_plan.select`` a plan solved at rest (the worker's precomputation, a failure of
an arm at rest) is ranked against the QP alone by rollouts on the model
(:mod:`~uosc_ros.reactions.recovery_choice`); the QP alone predicted better is the answer
(``policy`` None, ``choice`` says why) and the session is not re-planned. A failure while
moving takes its plan unranked: the QP alone already runs while that plan is solved, and
ranking it would make the arm wait twice as long for it. Where the ranked reaction is
predicted to miss (to end beyond e* + 1 cm), up to two further candidate equilibria of the
search are planned and ranked, and the first predicted better is taken.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import replace

import numpy as np

from uosc_ros.config import ControllerConfig
from uosc_ros.core.reaction import Reaction, ReactionChoice, ReactionQuery, RecoveryNote
from uosc_ros.model import RobotModel
from uosc_ros.reactions.equilibrium_search import EquilibriumFinder
from uosc_ros.reactions.policy import TargetPreview
from uosc_ros.reactions.receding import (
    RecoveryGoal,
    RecoveryLaw,
    RecoverySession,
    RecoverySettings,
    recovery_law,
)
from uosc_ros.reactions.recovery_choice import RecoveryRanking
from uosc_ros.reactions.recovery_planner import RecoveryPlanner
from uosc_ros.reactions.recovery_settings import PlanResult, RecoveryPlanSettings
from uosc_ros.reactions.what_if import WHATIF_ITERATIONS
from uosc_ros.reactions.what_if import moving as is_moving
from uosc_ros.types import TaskTarget

MOVING_ITERATIONS = 20  # box-FDDP iterations of that first plan
MISS_TOLERANCE = 0.01  # [m] a ranked reaction predicted to end beyond e* + this is a miss
ALTERNATIVES = 2  # further candidate equilibria planned and ranked after a predicted miss


class RecoveryPolicy:
    """Recovery sessions of one arm (module docstring).

    :param config: the controller's configuration (``fault_plan``'s recovery fields).
    :param model: the arm's model (shared with the caller's core where there is one).
    """

    def __init__(self, config: ControllerConfig, model: RobotModel | None = None) -> None:
        fp = config.fault_plan
        self.config = config
        self.model = model or RobotModel(
            config.resolved_urdf(), config.ee_frame, list(config.joints)
        )
        plan = RecoveryPlanSettings(
            horizon=fp.recovery_horizon, replan_iterations=fp.replan_iterations
        )
        self.planner = RecoveryPlanner(self.model, plan)
        self.finder = EquilibriumFinder(self.model)
        # A plan to a goal on a stop (its model has no stop) is kept only where the rollouts,
        # which have the stops, predict it beats the QP alone (a failure at rest).
        self.settings = RecoverySettings(
            replan_period=fp.replan_period, unreachable_error=fp.unreachable_error,
            plan_stop_goals=fp.select,
        )  # fmt: skip
        self.sessions: dict[bytes, RecoverySession] = {}
        # Sessions started without a preview of the target (the worker's): their re-plans
        # aim at the target of the state they are given (a trajectory goes on meanwhile).
        self._held: set[bytes] = set()
        self.ranking = RecoveryRanking(config, self.model) if fp.select else None

    def start(self, query: ReactionQuery, preview: TargetPreview | None = None) -> Reaction:
        """A new session for ``query.unactuated`` from the state of ``query``.

        :param preview: the task target at future times; None holds the current target.
        """
        begin = time.perf_counter()
        q, v = np.array(query.q, dtype=float), np.array(query.v, dtype=float)
        una = np.array(query.unactuated, dtype=bool)
        key = una.tobytes()
        held = np.array(query.x, dtype=float)
        targets, task_targets = _aims(held, preview)
        moving = is_moving(v)  # a failure while moving: a short first plan, unranked
        previous = self.sessions.get(key)
        hint = None
        if moving and previous is not None and previous.status is not None:
            hint = previous.status.equilibrium
        ranked = self.ranking is not None and not moving
        # A plan to a goal on a stop only where it is ranked (its model has no stops).
        settings = replace(self.settings, plan_stop_goals=ranked and self.settings.plan_stop_goals)
        session = RecoverySession(self.planner, self.finder, settings)
        iterations = MOVING_ITERATIONS if moving else None
        result = session.start(q, v, query.stamp, una, targets, iterations, hint)
        choice = None
        law = recovery_law(session.status, result.plan, settings.plan_stop_goals)
        if self.ranking is not None and ranked and law is RecoveryLaw.PLAN:
            assert result.plan is not None  # the PLAN law has one
            choice = self.ranking.choose(result.plan, query, task_targets)
            found = self._alternative(session, choice, query, targets, task_targets)
            if found is not None:
                session, result, choice = found
        elif self.ranking is not None and ranked and law is RecoveryLaw.WAIT:
            # The best equilibrium's plan failed (its solve or its gains' sweep): the QP
            # alone, unless a plan to another candidate is ranked above it.
            found = self._alternative(session, None, query, targets, task_targets)
            if found is not None:
                session, result, choice = found
        self.sessions[key] = session
        self._hold(key, preview)
        return self._reaction(key, (q, v, held, query.stamp), session, result, begin, choice)

    def _hold(self, key: bytes, preview: TargetPreview | None) -> None:
        if preview is None:
            self._held.add(key)
        else:
            self._held.discard(key)

    def what_if(self, query: ReactionQuery, preview: TargetPreview | None = None) -> Reaction:
        """A what-if plan while the healthy arm moves: the failure of ``query.unactuated``
        assumed at ``query.stamp`` from its state. The session of that failure is re-timed to
        now and refreshed from this state (``WHATIF_ITERATIONS``, warm-started:
        :meth:`RecoverySession.refresh`); without a session, or with one that has no plan or
        whose refresh fails, a session is started from here (``MOVING_ITERATIONS``,
        unranked, as a failure while moving). Kept fresh along a motion, it is the plan a
        failure while moving takes at once (:mod:`uosc_ros.reactions.what_if`)."""
        begin = time.perf_counter()
        key = np.asarray(query.unactuated, dtype=bool).tobytes()
        session = self.sessions.get(key)
        if session is None or session.plan is None:
            return self.start(query, preview)
        held = np.array(query.x, dtype=float)
        targets = _aims(held, preview)[0]
        q, v = np.array(query.q, dtype=float), np.array(query.v, dtype=float)
        result = session.refresh(q, v, query.stamp, targets, WHATIF_ITERATIONS)
        if result.plan is None:
            return self.start(query, preview)
        self._hold(key, preview)
        return self._reaction(key, (q, v, held, query.stamp), session, result, begin)

    def _alternative(
        self,
        session: RecoverySession,
        choice: ReactionChoice | None,
        query: ReactionQuery,
        targets: Callable[[float], np.ndarray],
        task_targets: Callable[[float], TaskTarget],
    ) -> tuple[RecoverySession, PlanResult, ReactionChoice] | None:
        """Where the ranked reaction is predicted to end beyond e* + ``MISS_TOLERANCE`` (the
        best equilibrium's plan did not converge to a good one, or loses the hand), plan to
        up to ``ALTERNATIVES`` further candidate equilibria off the stops that reach within
        ``unreachable_error`` and rank each: the first plan predicted better than the
        reaction in hand is taken. e* stays the search's. ``choice`` None: the best
        equilibrium's plan failed, and the first alternative ranked above the QP alone is
        taken."""
        status, search = session.status, session.search
        if status is None or search is None:
            return None
        assert self.ranking is not None
        kept = np.inf
        if choice is not None:
            final = choice.final_plan if choice.use_plan else choice.final_qp
            if not final > status.e_star + MISS_TOLERANCE:
                return None
            kept = choice.rms_plan if choice.use_plan else choice.rms_qp
        tried = [status.equilibrium.q]
        for candidate in search.candidates:
            if len(tried) > ALTERNATIVES:
                break
            if (
                np.any(candidate.stops != 0)
                or candidate.hand_error > self.settings.unreachable_error
                or any(np.max(np.abs(candidate.q - q)) < 1e-2 for q in tried)
            ):
                continue
            tried.append(candidate.q)
            other = RecoverySession(self.planner, self.finder, session.settings)
            una = np.asarray(query.unactuated, dtype=bool)
            result = other.start(query.q, query.v, query.stamp, una, targets, None, candidate)
            if other.status is None or result.plan is None:
                continue
            ranked = self.ranking.choose(result.plan, query, task_targets)
            if ranked.use_plan and ranked.rms_plan < kept:
                other.status = replace(other.status, e_star=status.e_star)
                return other, result, ranked
        return None

    def replan(
        self, key: bytes, state: tuple[np.ndarray, np.ndarray, np.ndarray, float], plan_t0: float
    ) -> Reaction | None:
        """A re-plan of the session of ``key`` from the measured state (q, q̇, the hand
        target x, t); the plan
        in force started at ``plan_t0`` (it may have been re-timed to the failure). None:
        no session, or the re-plan failed (the plan in force stays)."""
        begin = time.perf_counter()
        session = self.sessions.get(key)
        if session is None or session.plan is None:
            return None
        if session.plan.t0 != plan_t0:
            session.retime(plan_t0)
        q, v, x, stamp = state
        if key in self._held:  # no preview: the target the controller holds now
            held = np.array(x, dtype=float)
            session.retarget(lambda t: held)
        result = session.replan(np.asarray(q, dtype=float), np.asarray(v, dtype=float), stamp)
        if result.plan is None:
            return None
        return self._reaction(key, (q, v, x, stamp), session, result, begin)

    def _reaction(
        self,
        key: bytes,
        state: tuple[np.ndarray, np.ndarray, np.ndarray, float],
        session: RecoverySession,
        result: PlanResult,
        begin: float,
        choice: ReactionChoice | None = None,
    ) -> Reaction:
        q, v, x, stamp = state
        status = session.status
        law = recovery_law(status, result.plan, session.settings.plan_stop_goals)
        recovery_plan = result.plan if law is RecoveryLaw.PLAN else None
        ranked = ''
        if choice is not None:
            ranked = (
                f', ranked {"plan" if choice.use_plan else "QP alone"} (predicted RMS plan '
                f'{100 * choice.rms_plan:.2f} / QP {100 * choice.rms_qp:.2f} cm)'
            )
            if not choice.use_plan:
                recovery_plan = None
        if status is None:
            note = RecoveryNote(float('inf'), True, f'no recovery: {result.detail}')
        else:
            degraded = status.goal is RecoveryGoal.NEAREST
            kind = status.equilibrium.kind.value
            note = RecoveryNote(
                status.e_star,
                degraded,
                f'recoverable: e* = {100 * status.e_star:.2f} cm, goal {status.goal.value} '
                f'({kind}), law {law.value}, plan {result.status.value}{ranked}',
            )
        return Reaction(key, np.array(q), np.array(v), np.array(x), stamp, None, choice,
                        time.perf_counter() - begin, recovery_plan=recovery_plan,
                        recovery=note)  # fmt: skip


def _aims(
    held: np.ndarray, preview: TargetPreview | None
) -> tuple[Callable[[float], np.ndarray], Callable[[float], TaskTarget]]:
    """The hand target at time t as a point and as a ``TaskTarget``: the preview's, or
    ``held`` at every time without one."""

    def targets(t: float) -> np.ndarray:
        return held if preview is None else preview(t).x

    def task_targets(t: float) -> TaskTarget:
        return TaskTarget(held) if preview is None else preview(t)

    return targets, task_targets
