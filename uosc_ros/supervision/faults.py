"""Where the controller's failed joints come from: the drives' announcement, the detector, or both.

``fault_source`` (``ControllerConfig``):

- ``topic``: the mask announced on ``fault_mask`` (what the drives report), as before the
  detector existed; no detector runs.
- ``observer``: only the joints the momentum-residual detector (``uosc_ros.detection``)
  has latched; the announced mask is ignored.
- ``both`` (default): the union, so that an announced failure is used at once and a
  silent one is caught. Announced joints are not evidence for the detector.

The mask the core gets (``combined``) uses the ``Actuation`` convention, 1.0 = un-actuated.
Detected failures stay latched until :meth:`FaultSources.reset` (the node's ``~/reset``):
a latch is a claim that can be wrong, but a latched joint is commanded 0 N·m, so nothing it
does afterwards can show that it still delivers torque; the operator releases it (it is then
evidence again once its residual is back under its threshold). How a latch is confirmed is
``uosc_ros.detection.isolation``'s business (persistence after any impact transient, enough
evidence rows, the delivered fraction). While the drives announce a failure, a detected
joint they show healthy is a ``disagreement`` (``/diagnostics``: ``detection.disagreement``).
The detector pairs each state with the torque in force (:meth:`FaultSources.in_force`).
"""

from __future__ import annotations

import numpy as np

from uosc_ros.config import ControllerConfig, FaultSource
from uosc_ros.detection import DetectedFailure, FaultDetector
from uosc_ros.supervision.diagnostics import DetectionDiagnostics
from uosc_ros.types import Actuation, JointLimits, RobotState


class FaultSources:
    """The announced and detected masks and their combination by ``fault_source``.

    :param config: the controller's configuration (``fault_source``, ``detection``,
        ``supervisor.tick_period``: the detector's period).
    :param limits: the arm's joint limits (``RobotModel.limits``).
    """

    def __init__(self, config: ControllerConfig, limits: JointLimits) -> None:
        self.source = config.fault_source
        self.k = k = len(config.joints)
        self.announced = np.zeros(k)  # the last valid fault_mask message
        self.detector: FaultDetector | None = None
        if self.source is not FaultSource.TOPIC:
            self.detector = FaultDetector(
                k, limits, config.detection, config.supervisor.tick_period
            )
        self._use_effort = config.detection.use_reported_effort
        self._none = np.zeros(k)
        self._combined = np.zeros(k)

    @property
    def detected(self) -> np.ndarray:
        """The latched detected mask (zeros without a detector); the detector's own array."""
        return self._none if self.detector is None else self.detector.result.mask

    @property
    def failures(self) -> tuple[DetectedFailure, ...]:
        """The latched detected failures, in order of detection."""
        return () if self.detector is None else self.detector.result.failures

    @property
    def residual(self) -> np.ndarray | None:
        """The momentum residual r [N·m] of the last tick (None without a detector)."""
        return None if self.detector is None else self.detector.observer.residual

    def set_announced(self, mask: np.ndarray) -> None:
        """Record the announced mask (and tell the detector, in ``both``).

        :raises MalformedInputError: wrong length or values other than 0 and 1 (nothing
            changes then).
        """
        actuation = Actuation.from_mask(mask, self.k)
        self.announced[:] = actuation.as_mask()
        if self.detector is not None and self.source is FaultSource.BOTH:
            self.detector.set_announced(self.announced)

    def combined(self) -> np.ndarray:
        """The mask for the core under ``fault_source`` (the object's own array)."""
        out = self._combined
        if self.source is FaultSource.TOPIC:
            out[:] = self.announced
        elif self.source is FaultSource.OBSERVER:
            out[:] = self.detected
        else:
            np.maximum(self.announced, self.detected, out=out)
        return out

    def disagreement(self) -> list[int]:
        """Detected joints that the announced mask shows healthy while it announces a
        failure: the drives report and contradict the detector (``/diagnostics``)."""
        if not self.announced.any():
            return []
        return [f.joint for f in self.failures if self.announced[f.joint] == 0.0]

    def in_force(self, effort: np.ndarray | None, command: np.ndarray) -> np.ndarray:
        """The torque that acted over the step before the current state: the state's
        reported ``effort`` when it has one (and ``detection.use_reported_effort``), else
        the last ``command`` sent (which a late, lost or clipped command makes wrong)."""
        return effort if effort is not None and self._use_effort else command

    def observe(
        self, state: RobotState, tau_sent: np.ndarray, stamp: float
    ) -> DetectedFailure | None:
        """One detector tick on the state the core has just filled and the torque last sent
        to the arm; the failure that latched now, if any (None without a detector)."""
        if self.detector is None:
            return None
        return self.detector.step(state, tau_sent, stamp).new_failure

    def diagnostics(self, joints: tuple[str, ...] | list[str]) -> DetectionDiagnostics | None:
        """What the detector reports on ``/diagnostics`` (None without a detector), with the
        joints named ``joints`` (the model's order)."""
        if self.detector is None:
            return None
        failures, result = self.failures, self.detector.result
        latest = failures[-1] if failures else None
        return DetectionDiagnostics(
            source=self.source,
            detected_joints=tuple(joints[f.joint] for f in failures),
            joint='' if latest is None else joints[latest.joint],
            time=float('nan') if latest is None else latest.time,
            onset=float('nan') if latest is None else latest.onset,
            fraction=float('nan') if latest is None else latest.fraction,
            pattern=result.pattern.value,
            disagreement=tuple(joints[j] for j in self.disagreement()),
            hand_load=tuple(result.hand_load.tolist()),
        )

    def resync(self) -> None:
        """Restart the residual (a command was sent that no measurement pairs with)."""
        if self.detector is not None:
            self.detector.resync()

    def reset(self) -> bool:
        """Clear the detected failures; whether there were any."""
        if self.detector is None or not self.detector.result.failures:
            return False
        self.detector.reset()
        return True
