"""When a plan computed offline reaches the 1 kHz loop: the planners' work and its clocks.

A live worker delivers a plan its solve time after the request. The offline runner computes
the plan inside the tick, so it has to say when the plan would have arrived. Three clocks:

- :class:`WallClock`: after the measured solve time (honest, but the machine's load, and so
  the number of tasks sharing a core, shows in the results);
- :class:`FixedLatency`: a fixed delay (the ``--latency`` of earlier rounds);
- :class:`ModelledLatency` (the grids' default): a linear model of the work the call did,
  ``c₀ + c_ddp·n_ddp + c_eval·n_eval + c_roll·n_roll`` with box-FDDP iterations × knots,
  equilibrium-search evaluations and rollout ticks counted by :data:`METER`, its
  coefficients measured once on the machine
  (:mod:`uosc_ros.experiments.timing_calibration`). The same work gives the same delay
  however loaded the machine is.

:data:`METER` is a per-process counter: the planners add to it; the offline sources read it
before and after a call. Counting costs a few integer additions per solve; the 1 kHz path
does not touch it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol


@dataclass(frozen=True)
class Work:
    """Work of the planners (counts)."""

    ddp: int = 0  # box-FDDP iterations × knots of the horizon
    evaluations: int = 0  # equilibrium-search objective evaluations
    rollout: int = 0  # rollout ticks (the ranking of candidate reactions)

    def __sub__(self, other: Work) -> Work:
        return Work(self.ddp - other.ddp, self.evaluations - other.evaluations,
                    self.rollout - other.rollout)  # fmt: skip


class WorkMeter:
    """Running totals of :class:`Work` in this process."""

    def __init__(self) -> None:
        self.ddp = 0
        self.evaluations = 0
        self.rollout = 0

    def read(self) -> Work:
        return Work(self.ddp, self.evaluations, self.rollout)


METER = WorkMeter()


class PlanClock(Protocol):
    """The delay [s] after which a plan computed with ``work`` in ``took`` seconds of wall
    time reaches the loop."""

    @property
    def name(self) -> str: ...

    def delay(self, took: float, work: Work) -> float: ...


@dataclass(frozen=True)
class WallClock:
    """The measured wall time (the load of the machine shows in the results)."""

    name: str = 'wall'

    def delay(self, took: float, work: Work) -> float:
        return took


@dataclass(frozen=True)
class FixedLatency:
    """Every delayed plan arrives ``seconds`` after its request."""

    seconds: float
    name: str = 'fixed'

    def delay(self, took: float, work: Work) -> float:
        return self.seconds


@dataclass(frozen=True)
class ModelledLatency:
    """The delay of a linear cost model of the work (coefficients in seconds per count)."""

    base: float  # [s] per call
    per_ddp: float  # [s] per box-FDDP iteration × knot
    per_evaluation: float  # [s] per equilibrium-search evaluation
    per_rollout: float  # [s] per rollout tick
    name: str = 'modelled'

    def delay(self, took: float, work: Work) -> float:
        return (self.base + self.per_ddp * work.ddp + self.per_evaluation * work.evaluations
                + self.per_rollout * work.rollout)  # fmt: skip
