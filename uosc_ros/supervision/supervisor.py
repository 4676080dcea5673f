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
  ``torque_rate_limit · tick_period`` per tick until it has caught up, for at most 0.1 s,
  then a decaying offset blends the law in (``ramp.Transition``: a rate limit that never
  catches up a moving arm's law destabilises it); a joint restored or released is a
  transition too. Between transitions the control law passes through unchanged, so the
  published prediction of eq. 25 stays exact. A joint that has just become un-actuated
  gets 0 N·m at once, not after a ramp.
- Failed joints come from the announced ``fault_mask``, the momentum-residual detector, or
  both (``fault_source``, :class:`~uosc_ros.supervision.faults.FaultSources`): the
  detector runs after the core's step on the state the core filled and the torque in
  force (the state's effort, or the last command), and a joint it latches is given to the
  core for the next tick; detected failures latch until :meth:`ControllerSupervisor.reset`.
- The returned torque is always finite, inside the torque limits and zero on un-actuated
  joints (a final guard); any exception is answered with the safe command.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from uosc_ros import jit
from uosc_ros.config import ControllerConfig, Mode, SupervisorConfig
from uosc_ros.core.controller import ControllerCore
from uosc_ros.errors import MalformedInputError
from uosc_ros.model import all_finite
from uosc_ros.references import ReferenceGenerator, reference_for
from uosc_ros.supervision.diagnostics import (
    LoopStatistics,
    LoopWindow,
    SupervisorDiagnostics,
)
from uosc_ros.supervision.faults import FaultSources
from uosc_ros.supervision.joint_state import JointStateParser
from uosc_ros.supervision.ramp import Transition
from uosc_ros.supervision.states import (
    CommandSource,
    Drive,
    InputProblem,
    Latch,
    LatchCause,
    SafeKind,
    SafeReason,
)
from uosc_ros.types import ControlOutput, TickStatus

# The sources of commands, made once (the tick compares them, it does not build them).
CONTROL = {mode: CommandSource(Drive.CONTROL, mode) for mode in Mode}
DROPPED, LATCHED = CommandSource(Drive.DROPPED), CommandSource(Drive.LATCHED)
FALLBACK = CommandSource(Drive.FALLBACK)


@dataclass
class Command:
    """One torque command and where it came from."""

    tau: np.ndarray  # [N·m] (k,) finite, within limits, zero on un-actuated joints
    stamp: float  # [s] stamp of the joint state it was computed from
    safe_cause: SafeReason | None  # None while the control law runs, else why safe mode is
    output: ControlOutput | None  # the core's tick (None in safe mode)
    x_dd_predicted: np.ndarray | None  # [m/s²] J A⁻¹(Γ − b − g) + J̇q̇ for ``tau`` (3,)
    ramping: bool  # a transition ramp limited this command
    angular_predicted: np.ndarray | None = None  # [rad/s²] its orientation rows (pose ticks)

    @property
    def safe(self) -> bool:
        return self.safe_cause is not None

    @property
    def safe_reason(self) -> str:
        """``safe_cause`` as text for logs ('' while the control law runs)."""
        return '' if self.safe_cause is None else str(self.safe_cause)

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
        self.reference = reference or reference_for(core)
        self.clock = clock
        self.joints: list[str] = list(core.model.joint_names)
        self.k = len(self.joints)
        self._input = JointStateParser(self.joints)
        self.faults = FaultSources(core.config, core.model.limits)
        self._ramp = Transition(self.k, (core.torque_lower, core.torque_upper))
        # The detector's tick can wait until the command is out (``defer_detection``, set by
        # the node): its result is used from the next tick on either way.
        self.defer_detection = False
        self._detect_tau = np.zeros(self.k)  # the torque the pending tick's state followed
        self._detect_stamp: float | None = None  # stamp of the pending detector tick
        self._window = LoopWindow(self.settings.stats_window)
        self._have_state = False
        self._steps = 1  # ramp steps of this tick: 0 for the same state again
        self._last_good_time = 0.0
        self._missed = 0
        self._bad_input: InputProblem | None = None  # why the last joint state was rejected
        self._latched: Latch | None = None
        self._qp_fail = 0
        self._source = CommandSource(Drive.START)
        self._status = 'waiting'
        self._tick_status: TickStatus | None = None  # of the last command (None: safe)
        self.last_output: ControlOutput | None = None  # the core's last tick (the live view)
        self.rejected: dict[InputProblem, int] = {}
        self.last_rejection: InputProblem | None = None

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
        effort: Sequence[float] | np.ndarray = (),
    ) -> Command | None:
        """Answer one joint-state message with a command, or ``None`` if it is rejected.

        ``effort`` [N·m], when the message reports one per name, is the torque the drives
        applied over the step that led to this state; the detector pairs the state with it
        (``detection.use_reported_effort``), else with the last command sent.
        """
        # Stale for want of states, or of states going backwards: a restarted driver may
        # start a new time base (JointStateParser.parse); after bad messages it may not.
        bad = self._bad_input
        stale = self._missed >= self.settings.stale_ticks and (
            bad is None or bad is InputProblem.STAMP_BACKWARDS
        )
        try:
            problem = self._input.parse(names, position, velocity, stamp, stale, effort)
        except Exception:  # malformed input of any kind is a rejection
            problem = InputProblem.MALFORMED
        if problem is not None:
            self._reject(problem)
            return None
        self._missed = 0
        self._bad_input = None
        # The same state again (a lockstep driver re-publishing while a command was lost):
        # no time has passed on the arm, so no ramp step either (the detector's rule too).
        self._steps = 0 if self._have_state and float(stamp) == self._input.last_stamp else 1
        self._input.last_stamp = float(stamp)
        now = self.clock()
        self._last_good_time = now
        t0 = time.perf_counter()
        try:
            with np.errstate(all='ignore'):  # overflow shows as non-finite and is handled
                command = self._control(float(stamp))
        except Exception as exc:  # anything from the core latches safe mode
            self._latch(Latch.exception(exc))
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
            self._reject(InputProblem.FAULT_MASK_VALUES)
            return False
        if arr.shape != (self.k,):
            self._reject(InputProblem.FAULT_MASK_LENGTH)
            return False
        try:
            self.faults.set_announced(arr)
        except MalformedInputError:
            self._reject(InputProblem.FAULT_MASK_VALUES)
            return False
        self._apply_mask()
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
            reason = self.safe_cause
            self.faults.resync()  # a command no measurement will pair with
            source = CommandSource(Drive.STALE, reason=reason)
            tau = self._finish(self._stale_torque(), int(count), source)
            self._status, self._tick_status = 'safe', None
            stamp = self._input.last_stamp
            return Command(tau, stamp, reason, None, None, self._ramp.active)
        except Exception as exc:
            self._latch(Latch.exception(exc))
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
        was = self._latched is not None
        self._latched = None
        self._qp_fail = 0
        if self.faults.reset():
            self._apply_mask()
            was = True
        return was

    def set_mode(self, mode: Mode | str) -> None:
        """Switch the control law (ramped); a string (a caller's input) is parsed.

        :raises ConfigError: unknown mode.
        """
        self.core.set_mode(mode)
        self._qp_fail = 0
        self._ramp.start()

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
            self._ramp.start()
        return changed

    # -- read-outs ----------------------------------------------------------------------

    @property
    def safe_cause(self) -> SafeReason | None:
        """None while the control law runs; else latched, bad input, stale or no state."""
        if self._latched is not None:
            return SafeReason(SafeKind.LATCHED, latch=self._latched)
        if not self._have_state or self._missed >= self.settings.stale_ticks:
            if self._bad_input is not None:
                return SafeReason(SafeKind.BAD_INPUT, problem=self._bad_input)
            return SafeReason(SafeKind.STALE if self._have_state else SafeKind.NO_STATE)
        return None

    @property
    def safe_reason(self) -> str:
        """``safe_cause`` as text ('' while the control law runs; 'latched:…',
        'bad_input:…', 'stale'), for logs and diagnostics."""
        cause = self.safe_cause
        return '' if cause is None else str(cause)

    @property
    def latched(self) -> Latch | None:
        """The latched fault, until :meth:`reset`."""
        return self._latched

    @property
    def status(self) -> str:
        """Status of the last command ('waiting' before the first)."""
        return self._status

    @property
    def mode(self) -> Mode:
        return self.core.mode

    @property
    def fault_mask(self) -> np.ndarray:
        return self.core.actuation.as_mask()

    @property
    def last_tau(self) -> np.ndarray:
        return self._ramp.last.copy()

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
            tick_status=self._tick_status,
            safe=self.safe_cause,
            fault_mask=tuple(float(m) for m in mask),
            failed_joints=tuple(j for j, m in zip(self.joints, mask, strict=True) if m),
            loop=self.statistics(),
            reaction=core.reaction_status if core.config.fault_plan.enabled else None,
            reaction_source=core.reactions.diagnostics(),
            detection=self.faults.diagnostics(self.joints),
        )

    # -- internals ----------------------------------------------------------------------

    def reject(self, problem: InputProblem) -> None:
        """Count an input rejected before it reached the supervisor (a buffer the node
        could not decode: ``InputProblem.MALFORMED``), as its own rejections are counted."""
        self._reject(problem)

    def _reject(self, problem: InputProblem) -> None:
        self.rejected[problem] = self.rejected.get(problem, 0) + 1
        self.last_rejection = problem
        if problem.of_joint_state:
            self._bad_input = problem

    def _latch(self, latch: Latch) -> None:
        if self._latched is None:
            self._latched = latch

    def _control(self, stamp: float) -> Command:
        """One good joint state: the control law, or the safe torque when latched."""
        self._have_state = True
        core, q, v = self.core, self._input.q, self._input.v
        if self._latched is not None:
            core.update_state(q, v, stamp)
            self._detect(stamp)
            return self._latched_command(stamp)
        output = self.last_output = core.step(q, v, self.reference.target(stamp, q), stamp)
        self._detect(stamp)
        if output.status is TickStatus.SOLVER_FALLBACK:
            self._qp_fail += 1
            if self._qp_fail >= self.settings.qp_fail_ticks:
                self._latch(Latch(LatchCause.QP_FAILURE, output.status_text, self._qp_fail))
        else:
            self._qp_fail = 0
        if output.status is TickStatus.NON_FINITE_TORQUE:
            self._latch(Latch(LatchCause.NON_FINITE_TORQUE))
        if self._latched is not None:
            return self._latched_command(stamp)
        dropped = output.status is TickStatus.TASK_DROPPED
        tau = self._finish(output.tau, self._steps, DROPPED if dropped else CONTROL[core.mode])
        pred = output.decomposition.x_dd_predicted
        state = core.pose_state if pred.shape[0] == 6 else core.state  # the tick's task rows
        if self._ramp.changed:  # tau != output.tau
            # The ramp changed the torque: correct the prediction by J A⁻¹ ΔΓ.
            pred = pred + state.J @ np.linalg.solve(state.A, tau - output.tau)
        if not all_finite(pred, pred):
            pred = np.zeros(pred.shape[0])
        self._status, self._tick_status = output.status_text, output.status
        angular = pred[3:] if pred.shape[0] == 6 else None
        return Command(tau, stamp, None, output, pred[:3], self._ramp.active, angular)

    def _detect(self, stamp: float) -> None:
        """The detector's tick on the core's fresh state and the torque last sent; a new
        detected failure goes to the core for the next tick. With ``defer_detection`` the
        tick is kept for :meth:`detect_pending` (same inputs, same result)."""
        if self.faults.detector is None:
            return
        effort = self._input.effort if self._input.effort_reported else None
        tau = self.faults.in_force(effort, self._ramp.last)
        if self.defer_detection:
            np.copyto(self._detect_tau, tau)
            self._detect_stamp = stamp
            return
        self._observe(tau, stamp)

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
            self._latch(Latch.exception(exc))

    def _observe(self, tau_sent: np.ndarray, stamp: float) -> None:
        if self.faults.observe(self.core.state, tau_sent, stamp) is not None:
            self._apply_mask()

    def _apply_mask(self) -> None:
        """Give the core the combined mask; a joint actuated again is a transition (without
        its ramp, 11–15 N·m in one tick after a recovery)."""
        before = self.core.actuation.unactuated.copy()
        self.core.set_fault_mask(self.faults.combined())
        if np.any(before & ~self.core.actuation.unactuated):
            self._ramp.start()

    def _latched_command(self, stamp: float) -> Command:
        tau = self._finish(self.core.safe_torque(), self._steps, LATCHED)
        self._status, self._tick_status = 'safe', None
        return Command(tau, stamp, self.safe_cause, None, self._predict(tau), self._ramp.active)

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

    def _finish(self, target: np.ndarray, ticks: int, source: CommandSource) -> np.ndarray:
        """Ramp or blend towards ``target`` after a transition, then the final guard
        (:class:`~uosc_ros.supervision.ramp.Transition`); a new source is a transition."""
        if source is not self._source and source != self._source:  # identity: the tick's case
            self._source = source
            self._ramp.start()
        step = self.settings.torque_rate_limit * self.settings.tick_period * ticks
        return self._ramp.apply(target, float(step), self.core.actuation.unactuated).copy()

    def _safe_fallback(self, stamp: float) -> Command:
        """The answer to an exception: the safe torque if computable, else zero (ramped)."""
        reason = self.safe_cause or SafeReason(SafeKind.EXCEPTION)
        try:
            target = self.core.safe_torque() if self._have_state else np.zeros(self.k)
        except Exception:
            target = np.zeros(self.k)
        try:
            tau = self._finish(target, 1, FALLBACK)
        except Exception:
            tau = np.zeros(self.k)
            self._ramp.last[:] = 0.0
        self._status, self._tick_status = 'safe', None
        return Command(tau, stamp, reason, None, None, self._ramp.active)
