"""A failure known late: where the arm is on the recovery plan precomputed for it.

A recovery plan precomputed at rest starts at the failure. When the failure is known τ
later (the mask's trip through the emulator's topic, a detector's delay) the failed joint
has been swinging for τ while the healthy joints held instead of following the plan. τ is
read from the failed joints' swing: the τ ≤ ``ANCHOR_WINDOW`` at which the plan has them
nearest to where they are (or, where the whole arm is within the tolerances of the plan
somewhere, as a few milliseconds late, the τ nearest over all joints). If they are within
``OFF_PLAN_BASIN`` tolerances of it there, the plan is taken re-timed to have started τ ago:
its Riccati feedback takes the healthy joints back onto it while a re-plan from the
measured state is computed. A first plan from scratch instead leaves the arm to the QP
alone for its solve time, and arrives for a state the arm has long left (docs/recovery.md
§ 6). The worker process and the inline source of the offline runner both decide with
:func:`locate_late`, and both first take a reaction whose start state holds
(:func:`starts_here`) as it stands.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from uosc_ros.core.reaction import Reaction, ReactionQuery

ANCHOR_WINDOW = 0.2  # [s] how late a failure may be known for a precomputed plan to be taken
# Tolerances (× q_tol, q̇_tol: 0.3 rad, 7.5 rad/s by default) within which the failed joints'
# swing identifies the plan as this failure's (offline, the elbow's is 13 tolerances off 60 ms
# late, the plan taken still ends 3.5 cm away; from scratch 92 cm).
OFF_PLAN_BASIN = 15.0
Q_TOL = 0.02  # [rad] a precomputed reaction's start state: position tolerance
V_TOL_FAULT = 0.5  # [rad/s] velocity tolerance at a failure (the failed joint swings)
X_TOL = 0.002  # [m] the hand target it holds


@dataclass(frozen=True)
class LateStart:
    """A precomputed recovery re-timed to a failure known ``late`` seconds ago."""

    reaction: Reaction  # its policy re-timed: t0 = stamp of the query − late
    late: float  # [s] τ, where on the plan the failed joints' swing is nearest
    distance: float  # max(|Δq| / q_tol, |Δq̇| / q̇_tol) there, over all joints
    swing: float  # the same over the failed joints only
    window: float  # [s] the τ searched: [0, window]

    @property
    def on_plan(self) -> bool:
        """Within the tolerances: a re-timing, not a correction."""
        return self.distance <= 1.0

    def usable(self, basin: float = OFF_PLAN_BASIN) -> bool:
        """The failed joints swing as the plan has them (within ``basin`` tolerances): the
        plan is this failure's. The healthy joints, off it by what they did meanwhile, are
        actuated: the plan's feedback takes them back. The nearest τ at the end of the
        window is no match: the failure is older than the window (offline, the elbow 100 ms
        late looked nearest at 200 ms, and collapsed on that plan)."""
        return self.swing <= basin and self.late < self.window - 0.5e-3


def starts_here(
    r: Reaction,
    state: tuple[np.ndarray, np.ndarray, np.ndarray],
    tolerance: tuple[float, float],
    x_tol: float,
) -> bool:
    """``state`` = (q, q̇, hand target) is ``r``'s start state within ``tolerance`` =
    (q_tol [rad], q̇_tol [rad/s]) on every joint and ``x_tol`` [m]: at a failure, ``r`` is
    taken as it stands, re-timed to start now (:func:`retimed_to`)."""
    q, v, x = state
    return bool(
        np.max(np.abs(r.q - q)) <= tolerance[0]
        and np.max(np.abs(r.v - v)) <= tolerance[1]
        and np.linalg.norm(r.x - x) <= x_tol
    )


def retimed_to(r: Reaction, stamp: float) -> Reaction:
    """``r`` with its plans (today's fault plan, the recovery plan) starting at ``stamp``."""
    plan = None if r.plan is None else dataclasses.replace(r.plan, t0=stamp)
    recovery_plan = r.recovery_plan
    if recovery_plan is not None:
        recovery_plan = dataclasses.replace(recovery_plan, t0=stamp)
    return dataclasses.replace(r, plan=plan, recovery_plan=recovery_plan)


def qp_alone_stands(r: Reaction | None, query: ReactionQuery, x_tol: float) -> bool:
    """``r`` is the QP alone chosen by rollouts for this failure
    (:mod:`~uosc_ros.reactions.recovery_choice`), for the hand target of ``query`` (within
    ``x_tol`` [m]) and a posture within ``OFF_PLAN_BASIN`` × ``Q_TOL`` of it: it stands
    however late the failure is known, since the QP alone is what ran meanwhile on the
    healthy joints' side (no plan to re-time, nothing to solve from scratch)."""
    if r is None or r.choice is None or r.choice.use_plan:
        return False
    near = float(np.max(np.abs(r.q - query.q))) <= OFF_PLAN_BASIN * Q_TOL
    return near and float(np.linalg.norm(r.x - query.x)) <= x_tol


def locate_late(
    r: Reaction | None,
    query: ReactionQuery,
    tolerance: tuple[float, float],
    x_tol: float,
    window: float = ANCHOR_WINDOW,
) -> LateStart | None:
    """Where the arm of ``query`` is on the recovery plan of ``r`` (τ ∈ [0, ``window``],
    1 ms grid, :meth:`~uosc_ros.core.recovery_plan.RecoveryPlan.nearest`), ``r`` re-timed
    to it; None if ``r`` has no recovery plan or holds another hand target (beyond
    ``x_tol`` [m]). ``tolerance`` = (q_tol [rad], q̇_tol [rad/s]). τ is the one nearest
    over all joints where that is within the tolerances, else the one nearest over the
    failed joints."""
    if r is None or r.recovery_plan is None or np.linalg.norm(r.x - query.x) > x_tol:
        return None
    plan = r.recovery_plan
    # The whole arm on the plan within its tolerances somewhere (a mask a few ms late): that
    # τ. The failed joints' swing alone would put it later, where the plan's swing, slowed
    # by its actuated joints from the first tick, catches up with the free one under the
    # held torques, and the healthy joints are then far off it (docs/recovery.md § 12).
    tau, distance = plan.nearest(query.q, query.v, tolerance, window)
    if distance <= 1.0:
        swing = plan.distance(plan.t0 + tau, query.q, query.v, tolerance, plan.unactuated)
    else:  # the healthy joints held meanwhile: the failed joints' swing tells τ
        tau, swing = plan.nearest(query.q, query.v, tolerance, window, plan.unactuated)
        distance = plan.distance(plan.t0 + tau, query.q, query.v, tolerance)
    retimed = dataclasses.replace(plan, t0=query.stamp - tau)
    return LateStart(dataclasses.replace(r, recovery_plan=retimed), tau, distance, swing, window)
