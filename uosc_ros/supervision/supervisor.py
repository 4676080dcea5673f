"""The safety layer around the controller core: staleness, latching safe mode, torque ramps.

The controller node hands raw message data to :class:`ControllerSupervisor` and publishes
what it returns, so every safety rule below is testable without ROS:

- A joint state is checked and mapped by
  :class:`~uosc_ros.supervision.joint_state.JointStateParser`; a rejected one produces no
  command and the last good state is kept.
- Staleness is counted in expected ticks (``tick_period``): after ``stale_ticks`` without a
  good joint state the supervisor enters safe mode; it leaves it by itself at the next good
  message. Safe mode is gravity compensation of the actuated joints plus joint damping
  (:func:`uosc_ros.safe.safe_torque`); while the state is stale the damping is left out,
  because a stale velocity would be a constant push.
- Faults not caused by the input — an exception inside the core, a non-finite torque from
  the control law, a QP fallback persisting ``qp_fail_ticks`` ticks — latch safe mode until
  :meth:`ControllerSupervisor.reset`.
- Every transition (start-up from zero torque, control ↔ safe mode, mode switch, the core
  dropping the task) starts a ramp: the command moves towards its target by at most
  ``torque_rate_limit · tick_period`` per tick until it has caught up. Between transitions
  the control law passes through unchanged, so the published prediction of eq. 25 stays
  exact. A joint that has just become un-actuated gets 0 N·m at once, not after a ramp.
- Failed joints come from the announced ``fault_mask``, the momentum-residual detector, or
  both (``fault_source``, :class:`~uosc_ros.supervision.faults.FaultSources`): the
  detector runs after the core's step on the state the core filled and the torque last
  sent, and a joint it latches is given to the core for the next tick, as an announced
  failure would be; detected failures latch until :meth:`ControllerSupervisor.reset`.
- The returned torque is always finite, inside the torque limits and zero on un-actuated
  joints (a final guard after everything else); any exception is answered with the safe
  command.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from uosc_ros import jit
from uosc_ros.config import ControllerConfig, SupervisorConfig
from uosc_ros.core.controller import ControllerCore
from uosc_ros.errors import MalformedInputError
from uosc_ros.model import all_finite
from uosc_ros.references import ReferenceGenerator
from uosc_ros.supervision.diagnostics import (
    DetectionDiagnostics,
    LoopStatistics,
    LoopWindow,
    SupervisorDiagnostics,
)
from uosc_ros.supervision.faults import FaultSources
from uosc_ros.supervision.joint_state import JointStateParser
from uosc_ros.supervision.ramp import ramp_torque
from uosc_ros.types import ControlOutput, TickStatus


@dataclass
class Command:
    """One torque command and where it came from."""

    tau: np.ndarray  # [N·m] (k,) finite, within limits, zero on un-actuated joints
    stamp: float  # [s] stamp of the joint state it was computed from
    safe_reason: str  # '' while the control law runs, else why safe mode is active
    output: ControlOutput | None  # the core's tick (None in safe mode)
    x_dd_predicted: np.ndarray | None  # [m/s²] J A⁻¹(Γ − b − g) + J̇q̇ for ``tau``
    ramping: bool  # a transition ramp limited this command

    @property
    def safe(self) -> bool:
        return bool(self.safe_reason)

    @property
    def status(self) -> str:
        """'safe', or the core's tick status ('ok', 'task_dropped', 'qp_fallback:…')."""
        return 'safe' if self.output is None else self.output.status_text


class ControllerSupervisor:
    """The safety layer around :class:`ControllerCore`; see the module docstring.

    :param core: the controller core.
    :param settings: supervision settings (default: the core's ``config.supervisor``).
    :param reference: the task reference (default: hold the hand where it starts).
    :param clock: monotonic wall clock [s] used for staleness polling and the rate.
    """

    def __init__(
        self,
        core: ControllerCore,
        settings: SupervisorConfig | None = None,
        reference: ReferenceGenerator | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.core = core
        self.settings = settings or core.config.supervisor
        self.reference = reference or ReferenceGenerator(
            core.config.reference, core.model.ee_position
        )
        self.clock = clock
        self.joints: list[str] = list(core.model.joint_names)
        self.k = len(self.joints)
        self._input = JointStateParser(self.joints)
        self.faults = FaultSources(core.config, core.model.limits)
        self._limits = (core.torque_lower, core.torque_upper)
        self._target_tau = np.zeros(self.k)
        self._last_tau = np.zeros(self.k)  # the arm starts without command: ramp from 0
        # The detector's tick can wait until the command is out (``defer_detection``, set by
        # the node): its result is used from the next tick on either way.
        self.defer_detection = False
        self._detect_tau = np.zeros(self.k)  # the torque the pending tick's state followed
        self._detect_stamp: float | None = None  # stamp of the pending detector tick
        self._changed = False  # the last _finish changed its target
        self._window = LoopWindow(self.settings.stats_window)
        self._have_state = False
        self._last_good_time = 0.0
        self._missed = 0
        self._bad_reason = ''
        self._latched = ''
        self._qp_fail = 0
        self._ramping = True
        self._source = 'start'
        self._status = 'waiting'
        self.last_output: ControlOutput | None = None  # the core's last tick (the live view)
        self.rejected: dict[str, int] = {}
        self.last_rejection = ''

    def warm_up(self) -> jit.WarmUpReport:
        """Compile every kernel imported so far (the core's and this layer's) and ready the
        core's solvers (:meth:`ControllerCore.warm_up`); call once before the first state."""
        return self.core.warm_up()

    # -- inputs -------------------------------------------------------------------------

    def on_joint_state(
        self,
        names: Sequence[str],
        position: Sequence[float] | np.ndarray,
        velocity: Sequence[float] | np.ndarray,
        stamp: float,
    ) -> Command | None:
        """Answer one joint-state message with a command, or ``None`` if it is rejected."""
        stale = self._missed >= self.settings.stale_ticks and self._bad_reason in (
            '',
            'stamp_backwards',
        )
        try:
            reason = self._input.parse(names, position, velocity, stamp, stale)
        except Exception:  # malformed input of any kind is a rejection
            reason = 'malformed'
        if reason:
            self._reject(reason)
            return None
        self._missed = 0
        self._bad_reason = ''
        self._input.last_stamp = float(stamp)
        now = self.clock()
        self._last_good_time = now
        t0 = time.perf_counter()
        try:
            with np.errstate(all='ignore'):  # overflow shows as non-finite and is handled
                command = self._control(float(stamp))
        except Exception as exc:  # anything from the core latches safe mode
            self._latch(f'exception:{type(exc).__name__}: {exc}')
            command = self._safe_fallback(float(stamp))
        # Staleness counts from the answer, not the arrival: a slow tick (the first one
        # warms up caches) must not look like missing input and ramp by the elapsed ticks.
        self._last_good_time = self.clock()
        self._window.add(time.perf_counter() - t0, now)
        return command

    def on_fault_mask(self, values: Sequence[float] | np.ndarray) -> bool:
        """Apply a fault mask (1.0 = un-actuated); False (and the mask kept) if invalid.

        A change reconfigures S (eq. 2) for the very next joint state.
        """
        try:
            arr = np.asarray(values, dtype=float)
        except (TypeError, ValueError):
            self._reject('fault_mask_values')
            return False
        if arr.shape != (self.k,):
            self._reject('fault_mask_length')
            return False
        try:
            self.faults.set_announced(arr)
        except MalformedInputError:
            self._reject('fault_mask_values')
            return False
        self.core.set_fault_mask(self.faults.combined())
        return True

    def tick_missed(self, count: int = 1) -> Command | None:
        """Count ``count`` expected ticks without a good joint state.

        :returns: the safe command to publish once stale (and on every later call while
            still stale), else ``None``. ``None`` as well before the first good state,
            since there is nothing to compute gravity from.
        """
        try:
            if count <= 0:
                return None
            self._missed += int(count)
            if not self._have_state or self._missed < self.settings.stale_ticks:
                return None
            reason = self.safe_reason
            self.faults.resync()  # a command no measurement will pair with
            tau = self._finish(self._stale_torque(), int(count), 'safe:' + reason)
            self._status = 'safe'
            stamp = self._input.last_stamp
            return Command(tau, stamp, reason, None, None, self._ramping)
        except Exception as exc:
            self._latch(f'exception:{type(exc).__name__}: {exc}')
            return self._safe_fallback(self._input.last_stamp)

    def poll(self, now: float | None = None) -> Command | None:
        """Staleness check from a timer: count the ticks elapsed since the last good state.

        A clock reading that is not a finite number counts as stale (the safe command)."""
        now = self.clock() if now is None else now
        if not self._have_state:
            return None
        ticks = (now - self._last_good_time) / self.settings.tick_period
        if not np.isfinite(ticks):
            return self.tick_missed(max(self.settings.stale_ticks - self._missed, 1))
        return self.tick_missed(int(ticks) - self._missed)

    # -- commands from the operator -------------------------------------------------------

    def reset(self) -> bool:
        """Clear a latched fault and the detected failures; return True if either was
        latched. The torque ramps back; a joint still failing is detected again."""
        was = bool(self._latched)
        self._latched = ''
        self._qp_fail = 0
        if self.faults.reset():
            self.core.set_fault_mask(self.faults.combined())
            was = True
        return was

    def set_mode(self, mode: str) -> None:
        """Switch the control law (ramped).

        :raises ConfigError: unknown mode.
        """
        self.core.set_mode(mode)
        self._qp_fail = 0
        self._ramping = True

    def reconfigure(self, config: ControllerConfig) -> list[str]:
        """Give the core a configuration changed in its run-time fields (gains, weights,
        limits, mode; :meth:`ControllerCore.reconfigure`), ramped like a mode switch.
        Returns the changed names.

        :raises ConfigError: a read-only field changed or a limit does not fit; nothing is
            changed then.
        """
        changed = self.core.reconfigure(config)
        if changed:
            self._qp_fail = 0
            self._ramping = True
        return changed

    # -- read-outs ----------------------------------------------------------------------

    @property
    def safe_reason(self) -> str:
        """'' while the control law runs; else 'latched:…', 'bad_input:…' or 'stale'."""
        if self._latched:
            return 'latched:' + self._latched
        if not self._have_state or self._missed >= self.settings.stale_ticks:
            if self._bad_reason:
                return 'bad_input:' + self._bad_reason
            return 'stale' if self._have_state else 'no_state'
        return ''

    @property
    def status(self) -> str:
        """Status of the last command ('waiting' before the first)."""
        return self._status

    @property
    def mode(self) -> str:
        return self.core.mode

    @property
    def fault_mask(self) -> np.ndarray:
        return self.core.actuation.as_mask()

    @property
    def last_tau(self) -> np.ndarray:
        return self._last_tau.copy()

    def statistics(self) -> LoopStatistics:
        """Compute-time percentiles and loop rate over the window (allocates: call at ~Hz)."""
        return self._window.statistics(dict(self.rejected))

    def diagnostics(self) -> SupervisorDiagnostics:
        """Everything ``/diagnostics`` reports of the controller, as data (allocates)."""
        core = self.core
        mask = self.fault_mask
        return SupervisorDiagnostics(
            mode=core.mode,
            status=self._status,
            safe_reason=self.safe_reason,
            fault_mask=tuple(float(m) for m in mask),
            failed_joints=tuple(j for j, m in zip(self.joints, mask, strict=True) if m),
            loop=self.statistics(),
            reaction=core.reaction_status if core.config.fault_plan.enabled else None,
            reaction_source=core.reactions.diagnostics(),
            detection=self._detection_diagnostics(),
        )

    def _detection_diagnostics(self) -> DetectionDiagnostics | None:
        faults = self.faults
        if faults.detector is None:
            return None
        latest = faults.failures[-1] if faults.failures else None
        return DetectionDiagnostics(
            source=faults.source,
            detected_joints=tuple(self.joints[f.joint] for f in faults.failures),
            joint='' if latest is None else self.joints[latest.joint],
            time=float('nan') if latest is None else latest.time,
            onset=float('nan') if latest is None else latest.onset,
            fraction=float('nan') if latest is None else latest.fraction,
            pattern=faults.detector.result.pattern.value,
        )

    # -- internals ----------------------------------------------------------------------

    def reject(self, reason: str) -> None:
        """Count an input rejected before it reached the supervisor (a buffer the node
        could not decode, ``reason`` 'malformed'), as its own rejections are counted."""
        self._reject(reason)

    def _reject(self, reason: str) -> None:
        self.rejected[reason] = self.rejected.get(reason, 0) + 1
        self.last_rejection = reason
        if not reason.startswith(('fault_mask', 'target')):
            self._bad_reason = reason

    def _latch(self, reason: str) -> None:
        if not self._latched:
            self._latched = reason

    def _control(self, stamp: float) -> Command:
        """One good joint state: the control law, or the safe torque when latched."""
        self._have_state = True
        core, q, v = self.core, self._input.q, self._input.v
        if self._latched:
            core.update_state(q, v, stamp)
            self._detect(stamp)
            return self._latched_command(stamp)
        output = self.last_output = core.step(q, v, self.reference.target(stamp, q), stamp)
        self._detect(stamp)
        if output.status is TickStatus.SOLVER_FALLBACK:
            self._qp_fail += 1
            if self._qp_fail >= self.settings.qp_fail_ticks:
                self._latch(f'qp_failure ({self._qp_fail} ticks): {output.status_text}')
        else:
            self._qp_fail = 0
        if output.status is TickStatus.NON_FINITE_TORQUE:
            self._latch('non_finite_torque')
        if self._latched:
            return self._latched_command(stamp)
        dropped = output.status is TickStatus.TASK_DROPPED
        tau = self._finish(output.tau, 1, 'control:dropped' if dropped else 'control:' + core.mode)
        state = core.state
        pred = output.decomposition.x_dd_predicted
        if self._changed:  # tau != output.tau
            # The ramp changed the torque: correct the prediction by J A⁻¹ ΔΓ.
            pred = pred + state.J @ np.linalg.solve(state.A, tau - output.tau)
        if not all_finite(pred, pred):
            pred = np.zeros(3)
        self._status = output.status_text
        return Command(tau, stamp, '', output, pred, self._ramping)

    def _detect(self, stamp: float) -> None:
        """The detector's tick on the core's fresh state and the torque last sent; a new
        detected failure goes to the core for the next tick. With ``defer_detection`` the
        tick is kept for :meth:`detect_pending` (same inputs, same result)."""
        if self.faults.detector is None:
            return
        if self.defer_detection:
            np.copyto(self._detect_tau, self._last_tau)
            self._detect_stamp = stamp
            return
        self._observe(self._last_tau, stamp)

    def detect_pending(self) -> None:
        """Run the detector tick that ``defer_detection`` kept (call it after the command of
        that tick was sent, before the next state). An exception latches safe mode, as
        one inside the tick would."""
        stamp, self._detect_stamp = self._detect_stamp, None
        if stamp is None:
            return
        try:
            with np.errstate(all='ignore'):
                self._observe(self._detect_tau, stamp)
        except Exception as exc:
            self._latch(f'exception:{type(exc).__name__}: {exc}')

    def _observe(self, tau_sent: np.ndarray, stamp: float) -> None:
        if self.faults.observe(self.core.state, tau_sent, stamp) is not None:
            self.core.set_fault_mask(self.faults.combined())

    def _latched_command(self, stamp: float) -> Command:
        tau = self._finish(self.core.safe_torque(), 1, 'safe:latched')
        self._status = 'safe'
        return Command(tau, stamp, self.safe_reason, None, self._predict(tau), self._ramping)

    def _predict(self, tau: np.ndarray) -> np.ndarray:
        """ẍ = J A⁻¹(Γ − b − g) + J̇q̇ for the current (fresh) state."""
        state = self.core.state
        pred = state.J @ np.linalg.solve(state.A, tau - state.h) + state.jdot_qdot
        return pred if np.all(np.isfinite(pred)) else np.zeros(3)

    def _stale_torque(self) -> np.ndarray:
        """Gravity of the last good configuration on actuated joints (no damping)."""
        tau = self.core.state.g.copy()
        tau[self.core.actuation.unactuated] = 0.0
        return tau

    def _finish(self, target: np.ndarray, ticks: int, source: str) -> np.ndarray:
        """Ramp towards ``target`` after a transition, then the final guard (compiled in
        :func:`~uosc_ros.supervision.ramp.ramp_torque`); ``self._changed`` tells whether the
        result differs from ``target`` (the ramp or the guard changed it)."""
        if source != self._source:
            self._source = source
            self._ramping = True
        step = self.settings.torque_rate_limit * self.settings.tick_period * ticks
        buf = self._target_tau
        self._ramping, self._changed = ramp_torque(
            np.asarray(target, dtype=np.float64),
            self._last_tau,
            self._limits,
            self.core.actuation.unactuated,
            (self._ramping, float(step)),
            buf,
        )
        return buf.copy()

    def _safe_fallback(self, stamp: float) -> Command:
        """The answer to an exception: the safe torque if computable, else zero (ramped)."""
        reason = self.safe_reason or 'exception'
        try:
            target = self.core.safe_torque() if self._have_state else np.zeros(self.k)
        except Exception:
            target = np.zeros(self.k)
        try:
            tau = self._finish(target, 1, 'safe:fallback')
        except Exception:
            tau = np.zeros(self.k)
            self._last_tau[:] = 0.0
        self._status = 'safe'
        return Command(tau, stamp, reason, None, None, self._ramping)
