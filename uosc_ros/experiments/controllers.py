"""The package's core as a :class:`~uosc_ros.types.Controller` of the experiment loop.

The core (through :class:`CoreController`, or :class:`DetectingController` with the
failure detector of the node's supervisor), the naive NumPy OSC
(:class:`uosc_ros.peers.naive_osc.NaiveOsc`) and TSID
(:class:`uosc_ros.peers.tsid_client.TsidPeer`) all implement it, so
:func:`uosc_ros.experiments.simulate.simulate` runs any of them.
"""

from __future__ import annotations

import numpy as np

from uosc_ros.core.controller import ControllerCore
from uosc_ros.detection import DetectedFailure
from uosc_ros.supervision.faults import FaultSources
from uosc_ros.types import ControllerStep, TaskTarget


class CoreController:
    """The package's core as a :class:`Controller`: the fault mask is applied on change."""

    def __init__(self, core: ControllerCore) -> None:
        self.core = core
        self._mask: np.ndarray | None = None  # the mask object of the last call

    def step(
        self,
        q: np.ndarray,
        v: np.ndarray,
        target: TaskTarget,
        mask: np.ndarray,
        t: float,
        effort: np.ndarray | None = None,
    ) -> ControllerStep:
        if mask is not self._mask:  # (the loop passes the same object until it changes)
            self._mask = mask
            if not np.array_equal(mask, self.core.actuation.as_mask()):
                self.core.set_fault_mask(mask)
        out = self.core.step(q, v, target, stamp=t)
        return ControllerStep(out.tau, out.tau_raw, out.compute_time, out.status_text, out)


class DetectingController(CoreController):
    """The core with the failure detector as the supervisor runs it
    (:class:`~uosc_ros.supervision.faults.FaultSources`, ``fault_source`` of the core's
    configuration): after each step the detector sees the core's state and the torque in
    force over the step before it — the drives' reported ``effort`` when the loop passes
    one (and ``detection.use_reported_effort``), else the torque sent at the previous tick
    — and a latched joint goes to the core for the next tick.

    :param announce: the loop's fault mask is what the drives announce (``True``), or the
        drives do not report (``False``: the failure is silent, only the detector finds it).
    """

    def __init__(self, core: ControllerCore, announce: bool = True) -> None:
        super().__init__(core)
        self.faults = FaultSources(core.config, core.model.limits)
        self.announce = announce
        self.latches: list[DetectedFailure] = []  # in order of detection
        self._tau_sent = np.zeros(core.model.nv)

    def step(
        self,
        q: np.ndarray,
        v: np.ndarray,
        target: TaskTarget,
        mask: np.ndarray,
        t: float,
        effort: np.ndarray | None = None,
    ) -> ControllerStep:
        core, faults = self.core, self.faults
        if self.announce and mask is not self._mask:
            self._mask = mask
            faults.set_announced(mask)
            core.set_fault_mask(faults.combined())
        out = core.step(q, v, target, stamp=t)
        failure = faults.observe(core.state, faults.in_force(effort, self._tau_sent), t)
        if failure is not None:
            self.latches.append(failure)
            core.set_fault_mask(faults.combined())
        self._tau_sent[:] = out.tau
        return ControllerStep(out.tau, out.tau_raw, out.compute_time, out.status_text, out)
