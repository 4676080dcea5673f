"""Receding-horizon recovery: choose the goal equilibrium, plan to it, re-plan from measurements.

``RecoverySession`` is the worker's side of a recovery, synchronous and ROS-free:

- :meth:`RecoverySession.start` (at rest, ahead of a failure, or at the failure): the
  equilibrium search for the failed joints and the hand target at the end of the horizon,
  then a cold plan to the chosen equilibrium. When even the best equilibrium misses the
  target by more than ``unreachable_error`` (e* too large), the goal becomes the *nearest*
  equilibrium to the current configuration and the plan drops its hand cost: the arm is
  brought to rest there instead of chasing a target it cannot hold (``RecoveryGoal.NEAREST``);
- :meth:`RecoverySession.replan` (every ``replan_period`` from the measured state): the same
  problem warm-started from the previous plan rolled out under its own feedback law, a few
  iterations; when the target at the horizon's end has moved (a trajectory), the goal
  equilibrium is first re-solved locally from the previous one. A re-plan whose cost jumps
  past ``REPLAN_COST_JUMP`` × max(the plan in force's, ``REPLAN_COST_FLOOR``) is refused and
  the plan in force stays: with the hand 1 m off for the whole horizon the hand cost is
  w_x · 1 m² · 2 s = 2·10³, so such a cost is the barriers' (limits crossed) — a solve that
  diverged, typically from the shifted guess after the plan's own closed-loop rollout left
  the velocity bounds (docs/recovery.md § 13);
- :meth:`RecoverySession.refresh` (while the healthy arm moves, ahead of a failure): the
  plan re-timed to a failure now, re-planned the same way from the current state.

Who runs it decides the timing: the tracker applies the newest plan as soon as it arrives
and never waits for one.
"""

from __future__ import annotations

import enum
import time
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from uosc_ros.core.recovery_plan import RecoveryPlan
from uosc_ros.errors import ConfigError
from uosc_ros.reactions.equilibrium import (
    Equilibrium,
    EquilibriumKind,
    EquilibriumQuery,
    EquilibriumResult,
)
from uosc_ros.reactions.equilibrium_search import EquilibriumFinder
from uosc_ros.reactions.recovery_planner import RecoveryPlanner
from uosc_ros.reactions.recovery_settings import PlanRequest, PlanResult, PlanStatus

TargetFunction = Callable[[float], np.ndarray]  # t [s] → hand target [m] (3,)
REPLAN_COST_JUMP = 100.0  # a re-plan this many times costlier than the plan in force ...
REPLAN_COST_FLOOR = 10.0  # ... or than this, whichever is larger, diverged (module docstring)


class RecoveryLaw(enum.Enum):
    """Which 1 kHz law a recovery calls for (``uosc_ros.reactions.tracking``)."""

    PLAN = 'plan'  # track the newest plan's feedback law (PlanTracker.track)
    STOP = 'stop'  # the goal rests a failed joint on its stop: the dynamics QP alone (the
    # core's law with its stop contacts), no plan: a plan without stops was worse
    WAIT = 'wait'  # no plan yet: the dynamics QP alone, as before the recovery


def recovery_law(
    status: RecoveryStatus | None, plan: RecoveryPlan | None, plan_stop_goals: bool = False
) -> RecoveryLaw:
    """The law for a session's status and its newest plan (None: none ready); a goal on a
    stop is ``STOP`` unless ``plan_stop_goals`` (then its plan, where there is one)."""
    on_stop = status is not None and bool(np.any(status.equilibrium.stops != 0))
    if on_stop and (plan is None or not plan_stop_goals):
        return RecoveryLaw.STOP
    return RecoveryLaw.WAIT if plan is None else RecoveryLaw.PLAN


class RecoveryGoal(enum.Enum):
    """What a recovery aims at."""

    TARGET = 'target'  # the equilibrium that reaches the hand target best (e* small)
    NEAREST = 'nearest'  # the nearest equilibrium, the hand target out of reach (degraded)


@dataclass(frozen=True)
class RecoverySettings:
    """Goal choice and re-planning of :class:`RecoverySession`."""

    replan_period: float = 0.1  # [s] between two re-plan requests
    unreachable_error: float = 0.05  # [m] e* above which the goal is the nearest equilibrium
    target_moved: float = 1e-3  # [m] re-solve the goal when the target at the end moved more
    plan_stop_goals: bool = False  # plan to a goal on a stop too (a model without stops:
    # measured worse than the dynamics QP alone, docs/recovery.md)

    def validate(self) -> RecoverySettings:
        if min(self.replan_period, self.unreachable_error, self.target_moved) <= 0.0:
            raise ConfigError('recovery: periods and tolerances must be positive')
        return self


@dataclass(frozen=True)
class RecoveryStatus:
    """The state of a session, for diagnostics (``recoverable: e* = … cm``)."""

    goal: RecoveryGoal
    e_star: float  # [m] best reachable hand error of the target
    equilibrium: Equilibrium  # the goal
    search_time: float  # [s] of the last full equilibrium search


class RecoverySession:
    """One failure's recovery: goal, first plan, re-plans (module docstring)."""

    def __init__(
        self,
        planner: RecoveryPlanner,
        finder: EquilibriumFinder,
        settings: RecoverySettings | None = None,
    ) -> None:
        self.planner = planner
        self.finder = finder
        self.settings = (settings or RecoverySettings()).validate()
        self.plan: RecoveryPlan | None = None
        self.status: RecoveryStatus | None = None
        self.search: EquilibriumResult | None = None
        self._targets: TargetFunction | None = None
        self._unactuated = np.zeros(planner.model.nv, dtype=bool)
        self._goal_target = np.zeros(3)

    @property
    def horizon(self) -> float:
        return self.planner.settings.horizon

    def _knot_targets(self, t0: float) -> np.ndarray:
        assert self._targets is not None
        dt, n = self.planner.settings.dt, self.planner.settings.knots
        return np.array([self._targets(t0 + i * dt) for i in range(n + 1)], dtype=float)

    def start(
        self,
        q: np.ndarray,
        v: np.ndarray,
        t: float,
        unactuated: np.ndarray,
        targets: TargetFunction,
        iterations: int | None = None,
        hint: Equilibrium | None = None,
    ) -> PlanResult:
        """Choose the goal for the failed joints and solve the first plan from (q, q̇) at t.

        :param hint: an equilibrium found earlier for the same failure (e.g. at rest, before
            the arm started moving): refined locally for the current target instead of a
            full search, when that reaches the target within ``unreachable_error``.
        :returns: the plan; STOP_GOAL (no plan) for a goal on a stop (``RecoveryLaw.STOP``,
            unless ``plan_stop_goals``); NO_EQUILIBRIUM or SOLVER_FAILED (no plan).
        """
        self._targets = targets
        self._unactuated = np.asarray(unactuated, dtype=bool).copy()
        target = np.asarray(targets(t + self.horizon), dtype=float)
        query = EquilibriumQuery(self._unactuated, q, target)
        search = None
        if hint is not None and not np.any(hint.stops != 0):
            start = time.perf_counter()
            refined = self.finder.refine(query, hint.q)
            if refined is not None and refined.hand_error <= self.settings.unreachable_error:
                search = EquilibriumResult(refined, (refined,), time.perf_counter() - start, 1)
        if search is None:
            search = self.finder.find(query)
        self.plan = None
        if search.best is None:
            self.status = None
            return PlanResult(PlanStatus.NO_EQUILIBRIUM, None, 'no static equilibrium found')
        goal, best = RecoveryGoal.TARGET, search.best
        if search.e_star > self.settings.unreachable_error:
            nearest = self.finder.find(EquilibriumQuery(self._unactuated, q, None))
            if nearest.best is not None:
                goal, best = RecoveryGoal.NEAREST, nearest.best
        self.search = search
        self.status = RecoveryStatus(goal, search.e_star, best, search.solve_time)
        self._goal_target = target
        if np.any(best.stops != 0) and not self.settings.plan_stop_goals:
            return PlanResult(
                PlanStatus.STOP_GOAL, None, 'the goal rests a failed joint on a stop'
            )
        result = self.planner.plan(
            PlanRequest(
                q=q, v=v, t0=t, unactuated=self._unactuated, equilibrium=best.q,
                targets=self._knot_targets(t), max_iterations=iterations,
                hand_task=goal is RecoveryGoal.TARGET, stops=best.stops,
                free_angles=self._free_angles(best),
            )
        )  # fmt: skip
        self.plan = result.plan
        return result

    def _free_angles(self, goal: Equilibrium) -> np.ndarray | None:
        """The failed joints of a NEUTRAL goal: any angle of theirs is as good an equilibrium
        (their centre of mass on their axis), so the plan must not steer it through the
        coupling (with unmodelled friction that drove the arm to its torque limits)."""
        return self._unactuated if goal.kind is EquilibriumKind.NEUTRAL else None

    def retarget(self, targets: TargetFunction) -> None:
        """The hand target of the re-plans from now on (a caller without a preview of the
        trajectory gives the target it holds now)."""
        self._targets = targets

    def retime(self, t0: float) -> RecoveryPlan | None:
        """The current plan re-timed to start at t0 (a plan precomputed at rest, used at the
        failure: the arm has not moved since); None without a plan."""
        if self.plan is not None:
            self.plan = replace(self.plan, t0=float(t0))
        return self.plan

    def refresh(
        self,
        q: np.ndarray,
        v: np.ndarray,
        t: float,
        targets: TargetFunction,
        iterations: int | None = None,
    ) -> PlanResult:
        """A what-if re-plan while the arm is healthy and moving: the failure assumed at t
        from (q, q̇), toward ``targets``, warm-started from this session's plan re-timed to
        start at t (the same few iterations as a re-plan). A failed refresh leaves the
        previous plan, still timed to its own start."""
        if self.plan is None:
            return PlanResult(PlanStatus.NOT_STARTED, None, 'refresh before a started plan')
        previous_targets, previous_plan = self._targets, self.plan
        self._targets = targets
        self.retime(t)
        result = self.replan(q, v, t, iterations)
        if result.plan is None:
            self._targets, self.plan = previous_targets, previous_plan
        return result

    def replan(
        self, q: np.ndarray, v: np.ndarray, t: float, iterations: int | None = None
    ) -> PlanResult:
        """A warm re-plan from the measured (q, q̇) at t; the session keeps it when it has a
        plan (a failed re-plan leaves the previous one in force)."""
        if self.plan is None or self.status is None:
            return PlanResult(PlanStatus.NOT_STARTED, None, 'replan before a started plan')
        start = time.perf_counter()
        status, goal_target = self.status, self._goal_target  # (kept if refused, below)
        on_stop = bool(np.any(status.equilibrium.stops != 0))
        if status.goal is RecoveryGoal.TARGET and self._targets is not None and not on_stop:
            target = np.asarray(self._targets(t + self.horizon), dtype=float)
            if np.linalg.norm(target - self._goal_target) > self.settings.target_moved:
                query = EquilibriumQuery(self._unactuated, q, target)
                moved = self.finder.refine(query, status.equilibrium.q)
                if moved is not None:
                    self.status = replace(status, equilibrium=moved, e_star=moved.hand_error)
                    self._goal_target = target
        result = self.planner.plan(
            PlanRequest(
                q=q, v=v, t0=t, unactuated=self._unactuated,
                equilibrium=self.status.equilibrium.q, targets=self._knot_targets(t),
                warm=self.plan, max_iterations=iterations,
                hand_task=self.status.goal is RecoveryGoal.TARGET,
                stops=self.status.equilibrium.stops,
                free_angles=self._free_angles(self.status.equilibrium),
            )
        )  # fmt: skip
        if result.plan is None:
            return result
        ceiling = REPLAN_COST_JUMP * max(self.plan.cost, REPLAN_COST_FLOOR)
        if not result.plan.cost <= ceiling:
            detail = f're-plan cost {result.plan.cost:.3g} > {ceiling:.3g}: diverged, refused'
            self.status, self._goal_target = status, goal_target
            return PlanResult(PlanStatus.DIVERGED, None, detail)
        self.plan = replace(result.plan, solve_time=time.perf_counter() - start)
        return replace(result, plan=self.plan)
