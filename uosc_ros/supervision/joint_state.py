"""Joint states from a driver, checked and mapped to the controller's joint order."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from uosc_ros.model import all_finite
from uosc_ros.supervision.states import InputProblem


class JointStateParser:
    """Maps a message's (names, position, velocity, stamp) into preallocated q and q̇, and its
    effort, when it reports one, into ``effort``.

    Order and extra joints do not matter. A message is rejected, with a reason, when it names
    none of the controlled joints, misses some, repeats a name, has arrays whose lengths
    disagree with the names, has a NaN/Inf value on a controlled joint, or a stamp that is not
    finite or goes backwards (but see :meth:`parse` for a restarted driver). The effort is
    optional (a driver may leave it empty): ``effort_reported`` says whether this message's
    effort had one finite value per name; it never rejects a message.

    :param joints: the controlled joints, in the controller's order.
    """

    def __init__(self, joints: Sequence[str]) -> None:
        self.joints = list(joints)
        self.k = len(self.joints)
        self.q = np.zeros(self.k)  # [rad] of the last accepted message
        self.v = np.zeros(self.k)  # [rad/s]
        self.effort = np.zeros(self.k)  # [N·m] the drives' torque of the last step
        self.effort_reported = False  # whether the last accepted message had a usable effort
        self.last_stamp = -math.inf  # [s]
        self._names_seen: list[str] | None = None  # names of the last in-order message
        self._rebase_candidate: float | None = None  # first stamp of a possible new time base

    def parse(
        self,
        names: Sequence[str],
        position: Sequence[float] | np.ndarray,
        velocity: Sequence[float] | np.ndarray,
        stamp: float,
        stale: bool,
        effort: Sequence[float] | np.ndarray = (),
    ) -> InputProblem | None:
        """Fill ``q``, ``v`` from a message; return None, or why it is rejected.

        :param stale: no good state for longer than the staleness limit; then an earlier
            stamp that moves forward again (two increasing stamps) is a restarted driver (a
            lockstep emulator restarts at t = 0), i.e. a new time base, and is accepted. A
            repeated old stamp never qualifies.
        """
        # Fast path: the names of the last accepted message again (every message of a
        # driver), compared by value (a list of str) instead of being re-validated.
        same = type(names) is list and names == self._names_seen
        if not same:
            names = list(names)
            if not all(isinstance(n, str) for n in names):
                return InputProblem.MALFORMED_NAMES
        pos = np.asarray(position, dtype=np.float64)
        vel = np.asarray(velocity, dtype=np.float64)
        n_names = len(names)
        if pos.ndim != 1 or pos.shape[0] != n_names:
            return InputProblem.POSITION_LENGTH
        if vel.ndim != 1 or vel.shape[0] != n_names:
            return InputProblem.VELOCITY_LENGTH
        eff = np.asarray(effort, dtype=np.float64)
        has_effort = eff.ndim == 1 and eff.shape[0] == n_names and n_names > 0
        if same or names == self.joints:
            np.copyto(self.q, pos)
            np.copyto(self.v, vel)
            if has_effort:
                np.copyto(self.effort, eff)
            self._names_seen = self.joints
        else:
            if len(set(names)) != len(names):
                return InputProblem.DUPLICATE_NAMES
            lookup = {n: i for i, n in enumerate(names)}
            idx = [lookup[j] for j in self.joints if j in lookup]
            if not idx:
                return InputProblem.UNKNOWN_JOINTS
            if len(idx) != self.k:
                return InputProblem.MISSING_JOINTS
            self.q[:] = pos[idx]
            self.v[:] = vel[idx]
            if has_effort:
                self.effort[:] = eff[idx]
        if not all_finite(self.q, self.v):
            return InputProblem.NON_FINITE
        self.effort_reported = has_effort and bool(np.isfinite(self.effort).all())
        stamp = float(stamp)
        if not math.isfinite(stamp):
            return InputProblem.BAD_STAMP
        if stamp < self.last_stamp:
            if stale:
                candidate = self._rebase_candidate
                self._rebase_candidate = stamp
                if candidate is not None and stamp > candidate:
                    self.last_stamp = -math.inf
                    self._rebase_candidate = None
                    return None
            return InputProblem.STAMP_BACKWARDS
        return None
