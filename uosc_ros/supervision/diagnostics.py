"""What the supervisor reports about the loop, as data (the node turns it into messages)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from uosc_ros.config import FaultSource, Mode, TextEnum
from uosc_ros.core.failure_reactions import ReactionStatus
from uosc_ros.supervision.states import InputProblem, SafeReason
from uosc_ros.types import TickStatus


class Level(TextEnum):
    """The level of the ``/diagnostics`` status."""

    OK = 'ok'
    WARN = 'warn'  # after a failure or a fallback
    ERROR = 'error'  # safe mode


@dataclass(frozen=True)
class LoopStatistics:
    """Loop figures over the last ``stats_window`` good ticks."""

    ticks: int  # good joint states answered since start
    compute_p50: float  # [s]
    compute_p99: float  # [s]
    compute_max: float  # [s]
    rate: float  # [Hz] good joint states per second of wall-clock time
    rejected: dict[InputProblem, int] = field(default_factory=dict)


class LoopWindow:
    """Compute times and arrival times of the last ``size`` good ticks (preallocated)."""

    def __init__(self, size: int) -> None:
        size = max(int(size), 2)
        self._compute = np.zeros(size)
        self._rx_times = np.zeros(size)
        self._n = 0

    def add(self, compute: float, arrival: float) -> None:
        """One tick's compute time [s] and arrival time [s] (wall clock)."""
        i = self._n % self._compute.shape[0]
        self._compute[i] = compute
        self._rx_times[i] = arrival
        self._n += 1

    def statistics(self, rejected: dict[InputProblem, int]) -> LoopStatistics:
        """Percentiles and rate over the window (allocates: call at ~Hz)."""
        n = min(self._n, self._compute.shape[0])
        if n == 0:
            return LoopStatistics(0, 0.0, 0.0, 0.0, 0.0, rejected)
        times = self._compute[:n]
        p50, p99 = np.percentile(times, [50.0, 99.0])
        rate = 0.0
        if n >= 2:
            rx = self._rx_times[:n]
            span = float(rx.max() - rx.min())
            rate = (n - 1) / span if span > 0.0 else 0.0
        return LoopStatistics(self._n, float(p50), float(p99), float(times.max()), rate, rejected)


@dataclass(frozen=True)
class DetectionDiagnostics:
    """What the failure detector reports (``uosc_ros.supervision.faults``)."""

    source: FaultSource  # observer or both
    detected_joints: tuple[str, ...]  # latched, in order of detection
    joint: str  # the latest detected joint ('' if none)
    time: float  # [s] stamp at which it latched (NaN if none)
    onset: float  # [s] estimated start of the loss (NaN if none)
    fraction: float  # estimated delivered-torque fraction α, [0, 1] (NaN if none)
    pattern: str  # the last tick's residual pattern ('quiet', 'external_force', ...)
    # detected joints that the announced mask, while it announces a failure, shows healthy
    disagreement: tuple[str, ...] = ()
    hand_load: tuple[float, ...] = (0.0, 0.0, 0.0)  # [N] the steady load F̄ at the hand, world

    def key_values(self) -> dict[str, str]:
        """The ``/diagnostics`` keys (``detection.*``)."""
        values = {
            'detection.fault_source': str(self.source),
            'detection.detected_joints': ','.join(self.detected_joints),
            'detection.disagreement': ','.join(self.disagreement),
            'detection.residual_pattern': self.pattern,
            'detection.hand_load_n': ' '.join(f'{x:.2f}' for x in self.hand_load),
        }
        if self.joint:
            values['detection.joint'] = self.joint
            values['detection.time_s'] = f'{self.time:.4f}'
            values['detection.onset_s'] = f'{self.onset:.4f}'
            values['detection.torque_fraction'] = f'{self.fraction:.3f}'
        return values


@dataclass(frozen=True)
class SupervisorDiagnostics:
    """The controller's state for ``/diagnostics``."""

    mode: Mode
    status: str  # the last command's, as text ('safe', 'ok', 'qp_fallback:…', 'waiting')
    tick_status: TickStatus | None  # the last command's tick (None: safe, or none yet)
    safe: SafeReason | None  # None while the control law runs
    fault_mask: tuple[float, ...]
    failed_joints: tuple[str, ...]
    loop: LoopStatistics
    reaction: ReactionStatus | None  # None when fault plans are off
    reaction_source: dict[str, str]  # the reaction source's own figures
    detection: DetectionDiagnostics | None = None  # None when fault_source is 'topic'

    @property
    def level(self) -> Level:
        """Error in safe mode, warn after a failure or a fallback (or before a command)."""
        if self.safe is not None:
            return Level.ERROR
        healthy = self.tick_status is TickStatus.OK and not self.failed_joints
        return Level.OK if healthy else Level.WARN

    @property
    def message(self) -> str:
        if self.safe is not None:
            return f'safe mode: {self.safe}'
        return self.status if self.level is Level.WARN else 'running'

    def key_values(self) -> dict[str, str]:
        """Every figure as text, the keys of the node's ``/diagnostics`` status."""
        loop = self.loop
        values = {
            'mode': str(self.mode),
            'status': self.status,
            'safe_mode_reason': '' if self.safe is None else str(self.safe),
            'fault_mask': str(list(self.fault_mask)),
            'failed_joints': ','.join(self.failed_joints),
            'actuated_joints': str(len(self.fault_mask) - len(self.failed_joints)),
            'rate_hz': f'{loop.rate:.1f}',
            'compute_p50_us': f'{loop.compute_p50 * 1e6:.1f}',
            'compute_p99_us': f'{loop.compute_p99 * 1e6:.1f}',
            'compute_max_us': f'{loop.compute_max * 1e6:.1f}',
            'ticks': str(loop.ticks),
        }
        values.update(self.reaction_source)
        if self.detection is not None:
            values.update(self.detection.key_values())
        reaction = self.reaction
        if reaction is not None and reaction.failed and self.mode is Mode.DYNAMICS_QP:
            values['fault_reaction'] = reaction.chosen
            values['fault_plan_tracked'] = str(reaction.tracking)
            choice = None if reaction.reaction is None else reaction.reaction.choice
            note = None if reaction.reaction is None else reaction.reaction.recovery
            if note is not None:
                values['recoverable'] = note.recoverable
                values['recovery_replans_taken'] = str(reaction.refreshed)
            if choice is not None:
                values['fault_reaction_rms_plan_mm'] = f'{1e3 * choice.rms_plan:.3f}'
                values['fault_reaction_rms_qp_mm'] = f'{1e3 * choice.rms_qp:.3f}'
        rejected = sorted((str(k), v) for k, v in loop.rejected.items())
        values.update({f'rejected.{k}': str(v) for k, v in rejected})
        return values
