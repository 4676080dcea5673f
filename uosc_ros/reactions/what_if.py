"""What-if recovery plans kept fresh while the healthy arm moves, and their use at a failure.

A plan precomputed at rest is no use to a failure in the middle of a motion (the triangle of
Fig. 5): the arm has left its start state, and a first plan from scratch leaves the arm to
the QP alone for its solve time (offline, the elbow failing mid-triangle: 0.57 s of QP
alone, 45 cm RMS). So while the arm moves, the reaction sources refresh one single-joint
failure's plan at a time from the current state (:class:`WhatIfRotation`: every
``WHATIF_PERIOD``, the joints in turn, one request in flight;
:meth:`~uosc_ros.reactions.recovery_policy.RecoveryPolicy.what_if`, warm-started from that
joint's previous plan). At a failure while moving, the newest what-if plan of the failed
joint, at most ``WHATIF_AGE`` old and started within ``WHATIF_BASIN`` of the posture, is
taken at once re-timed to the failure (:func:`take_what_if`) and re-planned from the
measured state at once; its feedback holds the arm meanwhile. A plan is at most one
rotation plus its solve time old (offline ≈ 0.7 s; live, both nodes on two cores, the
niced worker's refreshes take ≈ 0.3 s: ≈ 1.1 s); offline, a plan that old still recovers the
elbow mid-triangle (docs/recovery.md § 10). The rest is precomputed again only after
``REST_DWELL`` at rest, so a motion's turning points do not start a batch of ranked plans.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from uosc_ros.config import ControllerConfig
from uosc_ros.core.reaction import Reaction, ReactionQuery

MOVING_SPEED = 0.05  # [rad/s] the arm moves: at rest plans are ranked, moving ones are what-ifs
WHATIF_PERIOD = 0.1  # [s] between two what-if requests (one joint each, in turn)
WHATIF_ITERATIONS = 3  # box-FDDP iterations of a refresh (warm-started)
WHATIF_AGE = 1.5  # [s] the oldest what-if plan a failure takes
# [s] at rest this long before the rest is precomputed again: a motion's turning points
# (the triangle's corners) are no rest, and a batch of ranked plans started there would
# keep the worker from the what-if plans for seconds
REST_DWELL = 0.5
WHATIF_BASIN = 0.5  # [rad] its start posture's largest joint difference to the failure's


def moving(v: np.ndarray) -> bool:
    """The arm moves (``MOVING_SPEED``)."""
    return float(np.max(np.abs(v), initial=0.0)) > MOVING_SPEED


def single_failures(config: ControllerConfig) -> list[np.ndarray]:
    """The single-joint failures planned ahead (``fault_plan.precompute``, default every
    joint), as unactuated masks."""
    planned = config.fault_plan.precompute or config.joints
    return [np.asarray([j == name for j in config.joints]) for name in planned]


class WhatIfRotation:
    """Which single-joint failure's what-if plan to refresh next, and when.

    :param singles: the failures kept fresh (``fault_plan.precompute``), unactuated masks.
    """

    def __init__(self, singles: list[np.ndarray]) -> None:
        self.singles = singles
        self._next = 0  # index of the next failure in turn
        self._last = -np.inf  # [s] stamp of the last request
        self.in_flight: float | None = None  # stamp of the request not answered yet
        self.sent = 0
        self.taken = 0  # what-if plans taken at a failure

    def due(
        self, stamp: float, skip: set[bytes] | frozenset[bytes] = frozenset()
    ) -> np.ndarray | None:
        """The failure to refresh now (its turn, none in flight, ``WHATIF_PERIOD`` since the
        last request), marked in flight; None: not now. Failures in ``skip`` (those whose
        ranked reaction at rest is the QP alone) have no turn."""
        if not self.singles or self.in_flight is not None or stamp - self._last < WHATIF_PERIOD:
            return None
        for _ in range(len(self.singles)):
            unactuated = self.singles[self._next % len(self.singles)]
            self._next += 1
            if unactuated.tobytes() not in skip:
                self._last = self.in_flight = stamp
                self.sent += 1
                return unactuated
        return None

    def restart(self) -> None:
        """A new time base: the next request may go now, none is awaited."""
        self._last = -np.inf
        self.in_flight = None

    def answered(self, stamp: float) -> None:
        """The request of ``stamp`` was answered (the next may go)."""
        if self.in_flight is not None and stamp >= self.in_flight:
            self.in_flight = None


def ranked_qp_alone(r: Reaction | None) -> bool:
    """The ranking at rest chose the QP alone for this failure: no what-if plans for it,
    and a failure of it while moving keeps the QP alone (offline, the shoulder pitch failing
    mid-triangle: 8.0 / 8.6 cm RMS / final with the QP alone, 34.8 / 11.8 from a plan)."""
    return r is not None and r.choice is not None and not r.choice.use_plan


def take_what_if(r: Reaction | None, query: ReactionQuery, moving_before: bool) -> Reaction | None:
    """``r`` re-timed to start at the failure of ``query`` if its recovery plan is the
    nearest one has to a failure while moving (``moving_before``: the arm moved at the last
    healthy look, ≤ 50 ms before): a what-if plan (made while moving) at most
    ``WHATIF_AGE`` old, or, while no what-if has replaced it, the plan precomputed at rest
    (the motion has just begun); either started within ``WHATIF_BASIN`` of the posture at
    the failure. None otherwise (a failure at rest is the precomputation's, known late or
    not: :mod:`uosc_ros.reactions.late_failure`). The caller re-plans it from the measured
    state at once."""
    if r is None or r.recovery_plan is None or not moving_before:
        return None
    if moving(r.v) and not 0.0 <= query.stamp - r.stamp <= WHATIF_AGE:
        return None
    if float(np.max(np.abs(r.q - query.q))) > WHATIF_BASIN:
        return None
    plan = dataclasses.replace(r.recovery_plan, t0=query.stamp)
    return dataclasses.replace(r, recovery_plan=plan)
