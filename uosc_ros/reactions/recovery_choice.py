"""Rank a recovery plan against the QP alone by rollouts on the model, and keep the better.

The recovery's plan reaches the goal equilibrium in the plan's model (Crocoddyl's RK4 at
10 ms, its own costs); the dynamics QP alone sometimes holds the hand better (a failed joint
whose link hangs where it is: the shoulder yaw at q₀, a wrist yaw). Both are rolled out on
the controller's own model (:func:`~uosc_ros.reactions.rollout.rollout`: Pinocchio's ABA
under the core's torque at 1 kHz, stops as inelastic impacts) from the state the plan was
solved for, for ``RANK_HORIZON``: the plan through the core's plan tracker (its Riccati
feedback, then its stationary hold; no re-plans, so the plan's prediction is its worst), the
QP alone through the same core without a plan. The plan is kept where its predicted RMS
hand error is below ``fault_plan.gain`` × the QP's, or within 0.5 cm of it and ending 1 cm
nearer (:func:`prefer_qp`): a law predicted to lose the hand is not chosen over one
predicted to hold it, so the outcome is predicted no worse than the QP alone's by more than
0.5 cm RMS.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable

from uosc_ros.config import ControllerConfig, FaultPlanKind, Mode
from uosc_ros.core.reaction import ReactionChoice, ReactionQuery
from uosc_ros.core.recovery_plan import RecoveryPlan
from uosc_ros.model import RobotModel
from uosc_ros.reactions.rollout import RolloutBench, RolloutError
from uosc_ros.types import TaskTarget

RANK_HORIZON = 3.0  # [s] rolled out: the plan's 2 s and a second of its hold
RMS_ALLOWANCE = 0.005  # [m] RMS a plan may cost over the QP alone's for a better end
FINAL_GAIN = 0.01  # [m] ... where it ends at least this much nearer the target


def prefer_qp(plan: RolloutError, qp: RolloutError, gain: float = 0.8) -> bool:
    """The QP alone is predicted better: the plan's RMS is not below ``gain`` × the QP's
    (``fault_plan.gain``, as for today's plan: where both swing tens of centimetres the
    rollouts' difference is within what the re-plans and pybullet's contacts change), unless
    it is within ``RMS_ALLOWANCE`` of it and the plan ends ``FINAL_GAIN`` nearer the target."""
    if plan.rms < gain * qp.rms:
        return False
    return not (plan.rms <= qp.rms + RMS_ALLOWANCE and plan.final + FINAL_GAIN < qp.final)


class RecoveryRanking:
    """Rollouts of a recovery plan and of the QP alone (module docstring), for one arm.

    :param config: the controller's configuration (its dynamics QP and plan tracking).
    :param model: the arm's model (the caller's).
    """

    def __init__(self, config: ControllerConfig, model: RobotModel) -> None:
        fault_plan = dataclasses.replace(
            config.fault_plan, enabled=True, kind=FaultPlanKind.RECOVERY
        )
        self.config = dataclasses.replace(config, mode=Mode.DYNAMICS_QP, fault_plan=fault_plan)
        self.model = model
        self._bench = RolloutBench(self.config, model)

    def choose(
        self,
        plan: RecoveryPlan,
        query: ReactionQuery,
        targets: Callable[[float], TaskTarget],
        horizon: float = RANK_HORIZON,
    ) -> ReactionChoice:
        """Roll out ``plan`` and the QP alone from the state of ``query``; keep the better."""
        start = time.perf_counter()
        candidates = ((None, plan), (None, None))
        with_plan, alone = self._bench.errors(query, targets, horizon, candidates)
        return ReactionChoice(
            not prefer_qp(with_plan, alone, self.config.fault_plan.gain), with_plan.rms, alone.rms,
            time.perf_counter() - start, with_plan.final, alone.final,
        )  # fmt: skip
