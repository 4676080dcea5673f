"""What the experiment loop drives: a :class:`Controller`, one step per tick.

The package's core (through :class:`CoreController`), the naive NumPy OSC
(:class:`uosc_ros.peers.naive_osc.NaiveOsc`) and TSID
(:class:`uosc_ros.peers.tsid_client.TsidPeer`) all implement it, so
:func:`uosc_ros.experiments.simulate.simulate` runs any of them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from uosc_ros.core.controller import ControllerCore
from uosc_ros.types import ControlOutput, TaskTarget


@dataclass
class ControllerStep:
    """One tick of a controller."""

    tau: np.ndarray  # [N·m] (k,) sent to the arm: within limits, 0 on failed joints
    tau_raw: np.ndarray  # [N·m] (k,) the controller's command before any clipping
    compute_time: float  # [s] the controller's own time for the tick
    status: str  # how the tick went, for logs ('ok', 'qp_fallback:…', TSID's 'relaxed'…)
    output: ControlOutput | None = None  # the core's whole tick (core rows only)


class Controller(Protocol):
    """A controller for the experiment loop."""

    def step(
        self, q: np.ndarray, v: np.ndarray, target: TaskTarget, mask: np.ndarray, t: float
    ) -> ControllerStep:
        """The command for measured (q, q̇) [rad, rad/s], a target and the fault mask
        (1.0 = un-actuated) at time t [s]."""
        ...


class CoreController:
    """The package's core as a :class:`Controller`: the fault mask is applied on change."""

    def __init__(self, core: ControllerCore) -> None:
        self.core = core
        self._mask: np.ndarray | None = None  # the mask object of the last call

    def step(
        self, q: np.ndarray, v: np.ndarray, target: TaskTarget, mask: np.ndarray, t: float
    ) -> ControllerStep:
        if mask is not self._mask:  # (the loop passes the same object until it changes)
            self._mask = mask
            if not np.array_equal(mask, self.core.actuation.as_mask()):
                self.core.set_fault_mask(mask)
        out = self.core.step(q, v, target, stamp=t)
        return ControllerStep(out.tau, out.tau_raw, out.compute_time, out.status_text, out)
