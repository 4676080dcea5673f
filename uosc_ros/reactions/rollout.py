"""Rollouts: a controller closing the loop on its own model, to predict a reaction's error."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from uosc_ros.config import ControllerConfig
from uosc_ros.core.controller import ControllerCore
from uosc_ros.core.reaction import JointPlan, Reaction, ReactionQuery, ReactionSource
from uosc_ros.core.recovery_plan import RecoveryPlan
from uosc_ros.model import RobotModel
from uosc_ros.reactions.plan_clock import METER
from uosc_ros.types import TaskTarget

ROLLOUT_DT = 1e-3  # [s] control tick of the rollouts that choose the reaction
IMPACT_TOL = 1e-12  # [rad/s] speed into a stop left after an impact, as round-off


@dataclass(frozen=True)
class RolloutError:
    """The hand error of a rollout [m]: RMS over it, and at its last tick."""

    rms: float
    final: float


class FixedReaction(ReactionSource):
    """A reaction source that answers every failure with one given plan, recovery plan, or
    neither (the QP alone): what a rollout core tracks."""

    def __init__(self) -> None:
        self.plan: JointPlan | None = None
        self.recovery_plan: RecoveryPlan | None = None  # a recovery plan (its feedback law)

    def request(self, query: ReactionQuery) -> Reaction:
        return Reaction(query.unactuated.tobytes(), query.q, query.v, query.x, query.stamp,
                        self.plan, None, 0.0, recovery_plan=self.recovery_plan)  # fmt: skip

    def poll(self, query: ReactionQuery) -> Reaction:
        return self.request(query)


Candidate = tuple[JointPlan | None, RecoveryPlan | None]  # what FixedReaction answers


class RolloutBench:
    """A core on the arm's own model (built and warmed up at its first use, then reused)
    whose reaction source answers with one candidate reaction after another: what the
    rollouts that choose a failure's reaction run.

    :param config: the rollout core's configuration (the chooser's, in ``dynamics_qp``).
    :param model: the arm's model (the caller's).
    """

    def __init__(self, config: ControllerConfig, model: RobotModel) -> None:
        self.config = config.position_task()  # a failed joint: the position rows
        self.model = model
        self.source = FixedReaction()
        self._core: ControllerCore | None = None

    def errors(
        self,
        query: ReactionQuery,
        targets: Callable[[float], TaskTarget],
        duration: float,
        candidates: Sequence[Candidate],
    ) -> list[RolloutError]:
        """Each candidate rolled out (:func:`rollout`) from the state of ``query`` with its
        fault mask and posture, for ``duration``."""
        if self._core is None:
            self._core = ControllerCore(self.config, self.model, self.source)
            self._core.warm_up()
        core = self._core
        core.set_fault_mask(np.asarray(query.unactuated, dtype=float))
        core.posture = None if query.posture is None else np.array(query.posture)
        out = []
        for plan, recovery_plan in candidates:
            self.source.plan, self.source.recovery_plan = plan, recovery_plan
            core.failure_reactions.forget()  # the first rollout tick asks the fixed source again
            if core.plan_tracker is not None:
                core.plan_tracker.reset()
            out.append(rollout(core, query.q, query.v, targets, query.stamp, duration))
        return out


def rollout(
    core: ControllerCore,
    q: np.ndarray,
    v: np.ndarray,
    targets: Callable[[float], TaskTarget],
    t0: float,
    duration: float,
    dt: float = ROLLOUT_DT,
) -> RolloutError:
    """The hand error of ``core`` closing the loop on its own model for ``duration``.

    The arm is Pinocchio's ABA under the core's torque, integrated with semi-implicit Euler
    at ``dt``. A joint that reaches a position limit is put on it and stopped by an
    inelastic impact (each step, before the positions move, while it rests there): a
    joint-space impulse e_i λ, so the whole arm's velocity changes by A⁻¹e_i λ (the stop's
    reaction through the inertia coupling), not the joint's alone; stops reached together
    act together (:func:`stop_impacts`).
    ``core`` must already hold its fault mask and its reaction source; its state and its
    solvers' warm starts are overwritten.
    """
    model = core.model
    lower, upper = model.limits.lower, model.limits.upper
    q, v = np.array(q, dtype=float), np.array(v, dtype=float)
    n = max(int(round(duration / dt)), 1)
    total = last = 0.0
    for i in range(n):
        t = t0 + i * dt
        target = targets(t)
        out = core.step(q, v, target, stamp=t)
        last = float(np.sum((out.x - target.x) ** 2))
        total += last
        v += dt * model.forward_dynamics(q, v, out.tau)
        stop_impacts(core.state.A, q, v, lower, upper)  # resting on a stop: before q moves
        q += dt * v
        if np.any(q < lower) or np.any(q > upper):  # arriving at a stop
            np.clip(q, lower, upper, out=q)
            stop_impacts(core.state.A, q, v, lower, upper)
    METER.rollout += n  # the modelled latency's work
    return RolloutError(float(np.sqrt(total / n)), float(np.sqrt(last)))


def stop_impacts(
    A: np.ndarray, q: np.ndarray, v: np.ndarray, lower: np.ndarray, upper: np.ndarray
) -> None:
    """Inelastic impact of the joints on a stop and moving into it, in place on v.

    The stops act together: the set C of joints they hold gets v⁺_C = 0 through the
    impulse E_Cᵀλ, λ = −(E_C A⁻¹ E_Cᵀ)⁻¹ E_C q̇, so v⁺ = q̇ + A⁻¹E_Cᵀλ, with every λ_i
    pushing its joint out of its stop and no joint outside C left moving into its stop
    (the linear complementarity problem of an inelastic impact). C starts as the joints
    moving in and changes one joint at a time (the most pulling out, the fastest entering
    in) until both conditions hold. One joint alone: λ = −q̇_i/(A⁻¹)_ii.
    """
    side = (q >= upper).astype(float) - (q <= lower).astype(float)  # +1 upper, −1 lower
    held = [int(j) for j in np.flatnonzero(side * v > 0.0)]
    if not held:
        return
    k = q.shape[0]
    eye = np.eye(k)
    after = v
    for _ in range(4 * k):  # a handful of joints: a few changes of C at most
        columns = np.linalg.solve(A, eye[:, held])  # A⁻¹ E_Cᵀ
        lam = np.linalg.solve(columns[held], -v[held])
        after = v + columns @ lam
        pull = side[held] * lam
        if pull.max() > 0.0:  # a stop would pull: let that joint go
            held.pop(int(np.argmax(pull)))
            if not held:
                return
            continue
        entering = side * after
        entering[held] = 0.0
        if entering.max() <= IMPACT_TOL:
            break
        held.append(int(np.argmax(entering)))
    v[:] = after
    v[held] = 0.0
