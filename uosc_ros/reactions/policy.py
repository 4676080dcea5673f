"""How a failure's reaction is chosen: plan it, roll both reactions out, keep the better.

The plan (:class:`~uosc_ros.reactions.planner.FaultPlanner`) is solved from the state at
the failure; with ``fault_plan.select`` both reactions — the dynamics QP tracking the plan,
and the QP alone — are rolled out on the controller's own model for the plan's horizon
(:func:`~uosc_ros.reactions.rollout.rollout`), and the plan is kept only if its
predicted RMS hand error is below ``fault_plan.gain`` times the QP's: the QP alone is the
default, and the plan, from a coarser model of the dynamics, has to earn its place.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable

import numpy as np

from uosc_ros.config import ControllerConfig, Mode
from uosc_ros.core.reaction import (
    JointPlan,
    Reaction,
    ReactionChoice,
    ReactionQuery,
)
from uosc_ros.model import RobotModel
from uosc_ros.reactions.planner import FaultPlanner
from uosc_ros.reactions.rollout import RolloutBench
from uosc_ros.types import TaskTarget

TargetPreview = Callable[[float], TaskTarget]  # the task target at a future time [s]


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
        self._bench = RolloutBench(self.config, self.model)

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
            choice = self._choose(plan, query, targets)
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
        self, plan: JointPlan, query: ReactionQuery, targets: TargetPreview
    ) -> ReactionChoice:
        """Roll out the plan and the QP alone on the model (module docstring)."""
        start = time.perf_counter()
        horizon = self.config.fault_plan.horizon
        candidates = ((plan, None), (None, None))
        with_plan, alone = self._bench.errors(query, targets, horizon, candidates)
        gain = self.config.fault_plan.gain
        return ReactionChoice(with_plan.rms < gain * alone.rms, with_plan.rms, alone.rms,
                              time.perf_counter() - start)  # fmt: skip
