"""How a failure's reaction is chosen: plan it, roll both reactions out, keep the better.

The plan (:class:`~uosc_ros.reactions.planner.FaultPlanner`) is solved from the state at
the failure; with ``fault_plan.select`` both reactions — the dynamics QP tracking the plan,
and the QP alone — are rolled out on the controller's own model for the plan's horizon
(:func:`~uosc_ros.reactions.rollout.rollout_error`), and the plan is kept only if its
predicted RMS hand error is below ``fault_plan.gain`` times the QP's: the QP alone is the
default, and the plan, from a coarser model of the dynamics, has to earn its place.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable

import numpy as np

from uosc_ros.config import ControllerConfig, Mode
from uosc_ros.core.controller import ControllerCore
from uosc_ros.core.reaction import (
    JointPlan,
    Reaction,
    ReactionChoice,
    ReactionQuery,
    ReactionSource,
)
from uosc_ros.core.recovery_plan import RecoveryPlan
from uosc_ros.model import RobotModel
from uosc_ros.reactions.planner import FaultPlanner
from uosc_ros.reactions.rollout import rollout_error
from uosc_ros.types import TaskTarget

TargetPreview = Callable[[float], TaskTarget]  # the task target at a future time [s]


class FixedReaction(ReactionSource):
    """A reaction source that answers every failure with one given plan (or the QP alone):
    what a rollout core tracks."""

    def __init__(self) -> None:
        self.plan: JointPlan | None = None
        self.policy: RecoveryPlan | None = None  # a recovery plan's feedback policy

    def request(self, query: ReactionQuery) -> Reaction:
        return Reaction(query.unactuated.tobytes(), query.q, query.v, query.x, query.stamp,
                        self.plan, None, 0.0, policy=self.policy)  # fmt: skip

    def poll(self, query: ReactionQuery) -> Reaction:
        return self.request(query)


class ReactionPolicy:
    """Chooses the reaction to a failure (module docstring), for one arm.

    :param config: the controller's configuration (``fault_plan`` and the QP's).
    :param model: the arm's model (shared with the caller's core where there is one).
    """

    def __init__(self, config: ControllerConfig, model: RobotModel | None = None) -> None:
        self.config = dataclasses.replace(config, mode=Mode.DYNAMICS_QP)
        self.model = model or RobotModel(
            config.resolved_urdf(), config.ee_frame, list(config.joints)
        )
        self._planner: FaultPlanner | None = None
        self._rollout: ControllerCore | None = None
        self._fixed = FixedReaction()

    @property
    def planner(self) -> FaultPlanner:
        if self._planner is None:
            self._planner = FaultPlanner(self.model, self.config.fault_plan)
        return self._planner

    def react(self, query: ReactionQuery, preview: TargetPreview | None = None) -> Reaction:
        """The reaction to the failure of ``query.unactuated`` from the state of ``query``.

        :param preview: the task target at future times (the runner knows its trajectory);
            None holds the current target.
        """
        start = time.perf_counter()
        q, v = np.array(query.q, dtype=float), np.array(query.v, dtype=float)
        unactuated = np.array(query.unactuated, dtype=bool)
        held = TaskTarget(query.x)
        targets = preview or (lambda t: held)
        plan, choice = self._plan(q, v, unactuated, query.stamp, targets)
        if plan is not None and self.config.fault_plan.select:
            choice = self._choose(plan, q, v, unactuated, query, targets)
            plan = plan if choice.use_plan else None
        return Reaction(unactuated.tobytes(), q, v, held.x.copy(), query.stamp, plan, choice,
                        time.perf_counter() - start)  # fmt: skip

    def _plan(
        self,
        q: np.ndarray,
        v: np.ndarray,
        unactuated: np.ndarray,
        stamp: float,
        targets: TargetPreview,
    ) -> tuple[JointPlan | None, ReactionChoice | None]:
        planner = self.planner
        times = stamp + planner.settings.dt * np.arange(planner.n_knots + 1)
        knots = np.array([targets(float(t)).x for t in times])
        try:
            return planner.plan(q, v, knots, unactuated, t0=stamp), None
        except (ValueError, RuntimeError):
            return None, None

    def _choose(
        self,
        plan: JointPlan,
        q: np.ndarray,
        v: np.ndarray,
        unactuated: np.ndarray,
        query: ReactionQuery,
        targets: TargetPreview,
    ) -> ReactionChoice:
        """Roll out the plan and the QP alone on the model (module docstring)."""
        start = time.perf_counter()
        if self._rollout is None:
            self._rollout = ControllerCore(self.config, self.model, self._fixed)
            self._rollout.warm_up()
        rollout = self._rollout
        rollout.set_fault_mask(unactuated.astype(float))
        rollout.posture = None if query.posture is None else np.array(query.posture)
        errors = []
        for candidate in (plan, None):
            self._fixed.plan = candidate
            rollout.tracker.forget()  # the first rollout tick asks the fixed source again
            horizon = self.config.fault_plan.horizon
            errors.append(rollout_error(rollout, q, v, targets, query.stamp, horizon))
        gain = self.config.fault_plan.gain
        return ReactionChoice(errors[0] < gain * errors[1], errors[0], errors[1],
                              time.perf_counter() - start)  # fmt: skip
