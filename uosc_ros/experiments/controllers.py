"""The package's core as a :class:`~uosc_ros.types.Controller` of the experiment loop.

The core (through :class:`CoreController`), the naive NumPy OSC
(:class:`uosc_ros.peers.naive_osc.NaiveOsc`) and TSID
(:class:`uosc_ros.peers.tsid_client.TsidPeer`) all implement it, so
:func:`uosc_ros.experiments.simulate.simulate` runs any of them.
"""

from __future__ import annotations

import numpy as np

from uosc_ros.core.controller import ControllerCore
from uosc_ros.types import ControllerStep, TaskTarget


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
