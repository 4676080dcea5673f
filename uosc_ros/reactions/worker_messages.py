"""The messages between the fault-reaction worker and its child process
(:mod:`uosc_ros.reactions.worker`, :mod:`uosc_ros.reactions.worker_child`).

Each is a small frozen dataclass, pickled through the ``multiprocessing`` pipe; the child
tells them apart by type. To the child: :class:`Batch` (precomputation at rest), a
:class:`Job` alone (urgent: asked at a failure), :class:`WhatIf` (a what-if plan while
moving), :class:`NewConfig`, :class:`ReplanRequest`, and ``None`` (stop). From the child: a
:class:`~uosc_ros.core.reaction.Reaction` per job, a :class:`Replanned` per re-plan request,
a :class:`WhatIfPlanned` per what-if.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from uosc_ros.config import ControllerConfig
from uosc_ros.core.reaction import Reaction, ReactionQuery


@dataclass(frozen=True, eq=False)
class Job:
    """One reaction to compute: the failure of ``unactuated`` from this state (copies)."""

    key: bytes  # unactuated.tobytes(): the failure's key
    unactuated: np.ndarray  # bool (k,)
    q: np.ndarray  # [rad] (k,)
    v: np.ndarray  # [rad/s] (k,)
    x: np.ndarray  # [m] the hand target
    posture: np.ndarray | None  # [rad] the null-space posture
    stamp: float  # [s]
    urgent: bool  # asked at a failure: ahead of, and kept over, any precomputation

    @classmethod
    def of(cls, unactuated: np.ndarray, query: ReactionQuery, urgent: bool) -> Job:
        """The job of a failure of ``unactuated`` from the state of ``query`` (copied)."""
        q = query.copy(unactuated)
        return cls(q.unactuated.tobytes(), q.unactuated, q.q, q.v, q.x, q.posture, q.stamp,
                   urgent)  # fmt: skip

    def query(self) -> ReactionQuery:
        return ReactionQuery(self.q, self.v, self.x, self.posture, self.unactuated, self.stamp)


@dataclass(frozen=True, eq=False)
class Batch:
    """Precomputation at rest: replaces the queued jobs that are not urgent."""

    jobs: tuple[Job, ...]


@dataclass(frozen=True, eq=False)
class NewConfig:
    """The controller's gains or weights changed: plan with this from the next job on."""

    config: ControllerConfig


@dataclass(frozen=True, eq=False)
class ReplanRequest:
    """A recovery's re-plan from the measured state, at once, ahead of any job."""

    key: bytes  # the failure's key
    q: np.ndarray  # [rad] (k,)
    v: np.ndarray  # [rad/s] (k,)
    x: np.ndarray  # [m] the hand target
    stamp: float  # [s] of the measured state
    plan_t0: float  # [s] start of the plan in force (it may have been re-timed)

    @property
    def state(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        """(q, q̇, x, t), as the recovery policy takes it."""
        return self.q, self.v, self.x, self.stamp


@dataclass(frozen=True, eq=False)
class Replanned:
    """The answer to a :class:`ReplanRequest` (``reaction`` None: the re-plan failed)."""

    key: bytes
    stamp: float  # [s] of the request's state
    reaction: Reaction | None


@dataclass(frozen=True, eq=False)
class WhatIf:
    """A what-if plan while the healthy arm moves (:mod:`uosc_ros.reactions.what_if`): the
    failure of ``job.unactuated`` assumed from the job's state, at once, ahead of any job."""

    job: Job


@dataclass(frozen=True, eq=False)
class WhatIfPlanned:
    """The answer to a :class:`WhatIf` (``reaction`` None: it failed)."""

    key: bytes
    stamp: float  # [s] of the request's state
    reaction: Reaction | None


ToChild = Batch | Job | NewConfig | ReplanRequest | WhatIf | None
FromChild = Reaction | Replanned | WhatIfPlanned
