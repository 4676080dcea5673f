"""Supervision of the controller core: input checks, staleness, safe mode and torque ramps.

The controller node hands raw message data to :class:`ControllerSupervisor` and publishes
what it returns, so every safety rule below is testable without ROS:

- A joint state is mapped by joint name (order and extra joints do not matter). It is
  rejected, with a reason, when it names none of the controlled joints, misses some, repeats
  a name, has arrays whose lengths disagree with the names, has a NaN/Inf value on a
  controlled joint, or a stamp that is not finite or goes backwards. The last good state
  is kept; a rejected message produces no command.
- Staleness is counted in expected ticks (``tick_period``): after ``stale_ticks`` without a
  good joint state the supervisor enters safe mode; it leaves it by itself at the next good
  message. Safe mode is gravity compensation of the actuated joints plus joint damping
  (:func:`uosc_ros.controller.safe_torque`); while the state is stale the damping is left
  out, because a stale velocity would be a constant push.
- Faults not caused by the input — an exception inside the core, a non-finite torque from
  the control law, a QP fallback persisting ``qp_fail_ticks`` ticks — latch safe mode until
  :meth:`ControllerSupervisor.reset`.
- Every transition (start-up from zero torque, control ↔ safe mode, mode switch, the core
  dropping the task) starts a ramp: the command moves towards its target by at most
  ``torque_rate_limit · tick_period`` per tick until it has caught up. Between transitions
  the control law (eq. 16, or the QP) passes through unchanged, so the published
  prediction of eq. 25 stays exact. A joint that has just become un-actuated gets 0 N·m
  at once, not after a ramp.
- The returned torque is always finite, inside the torque limits and zero on un-actuated
  joints (a final guard after everything else); any exception is answered with the safe
  command.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from uosc_ros._kernels import all_finite, ramp_torque
from uosc_ros.config import ControllerConfig
from uosc_ros.controller import ControllerCore, ControlOutput, TaskTarget
from uosc_ros.errors import MalformedInputError
from uosc_ros.trajectory import HoldPosition, Trajectory, TriangleTrajectory


@dataclass(frozen=True)
class SupervisorConfig:
    """Settings of the supervision layer (node parameters of the same names)."""

    stale_ticks: int = 20  # expected ticks without a good joint state before safe mode
    tick_period: float = 1e-3  # [s] expected period of the joint states (1 kHz)
    torque_rate_limit: float = 1000.0  # [N·m/s] slope of every transition ramp
    qp_fail_ticks: int = 20  # consecutive QP fallbacks that latch safe mode
    stats_window: int = 2000  # ticks kept for the compute-time percentiles and the rate


@dataclass
class Command:
    """One torque command and where it came from."""

    tau: np.ndarray  # [N·m] (k,) finite, within limits, zero on un-actuated joints
    stamp: float  # [s] stamp of the joint state it was computed from
    status: str  # the core's status ('ok', 'task_dropped', 'qp_fallback:...') or 'safe'
    safe_reason: str  # '' while the control law runs, else why safe mode is active
    output: ControlOutput | None  # the core's tick (None in safe mode)
    x_dd_predicted: np.ndarray | None  # [m/s²] J A⁻¹(Γ − b − g) + J̇q̇ for ``tau``
    ramping: bool  # a transition ramp limited this command

    @property
    def safe(self) -> bool:
        return bool(self.safe_reason)


@dataclass
class LoopStatistics:
    """Loop figures over the last ``stats_window`` good ticks."""

    ticks: int  # good joint states answered since start
    compute_p50: float  # [s]
    compute_p99: float  # [s]
    compute_max: float  # [s]
    rate: float  # [Hz] good joint states per second of wall-clock time
    rejected: dict[str, int] = field(default_factory=dict)


class ControllerSupervisor:
    """The safety layer around :class:`ControllerCore`; see the module docstring.

    :param config: controller configuration (gains, mode, limits).
    :param supervisor: supervision settings.
    :param core: an existing core (a test may pass one); built from ``config`` otherwise.
    :param clock: monotonic wall clock [s] used for staleness polling and the rate.
    """

    def __init__(
        self,
        config: ControllerConfig,
        supervisor: SupervisorConfig | None = None,
        core: ControllerCore | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.core = core or ControllerCore(config)
        self.settings = supervisor or SupervisorConfig()
        self.clock = clock
        self.joints: list[str] = list(self.core.model.joint_names)
        self.k = len(self.joints)
        self._index_of = {name: i for i, name in enumerate(self.joints)}
        self._names_seen: list[str] | None = None  # names of the last in-order message
        self._lower = self.core.torque_lower
        self._upper = self.core.torque_upper
        # Preallocated per-tick buffers.
        self._q = np.zeros(self.k)
        self._v = np.zeros(self.k)
        self._target_tau = np.zeros(self.k)
        self._last_tau = np.zeros(self.k)  # the arm starts without command: ramp from 0
        self._changed = False  # the last _finish changed its target
        window = max(int(self.settings.stats_window), 2)
        self._compute = np.zeros(window)
        self._rx_times = np.zeros(window)
        self._n_ticks = 0
        # Supervision state.
        self._have_state = False
        self._last_stamp = -math.inf
        self._rebase_candidate: float | None = None  # first stamp of a possible new time base
        self._last_good_time = 0.0
        self._missed = 0
        self._bad_reason = ''
        self._latched = ''
        self._qp_fail = 0
        self._ramping = True
        self._source = 'start'
        self._status = 'waiting'
        self.rejected: dict[str, int] = {}
        self.last_rejection = ''
        self._hold: np.ndarray | None = None
        self._trajectory: Trajectory | None = None

    # -- inputs -------------------------------------------------------------------------

    def on_joint_state(
        self,
        names: Sequence[str],
        position: Sequence[float] | np.ndarray,
        velocity: Sequence[float] | np.ndarray,
        stamp: float,
    ) -> Command | None:
        """Answer one joint-state message with a command, or ``None`` if it is rejected."""
        try:
            reason = self._parse(names, position, velocity, stamp)
        except Exception:  # malformed input of any kind is a rejection
            reason = 'malformed'
        if reason:
            self._reject(reason)
            return None
        self._missed = 0
        self._bad_reason = ''
        self._last_stamp = float(stamp)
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
        i = self._n_ticks % self._compute.shape[0]
        self._compute[i] = time.perf_counter() - t0
        self._rx_times[i] = now
        self._n_ticks += 1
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
            self.core.set_fault_mask(arr)
        except MalformedInputError:
            self._reject('fault_mask_values')
            return False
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
            tau = self._finish(self._stale_torque(), int(count), 'safe:' + reason)
            self._status = 'safe'
            return Command(tau, self._last_stamp, 'safe', reason, None, None, self._ramping)
        except Exception as exc:
            self._latch(f'exception:{type(exc).__name__}: {exc}')
            return self._safe_fallback(self._last_stamp)

    def poll(self, now: float | None = None) -> Command | None:
        """Staleness check from a timer: count the ticks elapsed since the last good state."""
        now = self.clock() if now is None else now
        if not self._have_state:
            return None
        elapsed = int((now - self._last_good_time) / self.settings.tick_period)
        return self.tick_missed(elapsed - self._missed)

    def warm_up(self) -> float:
        """Load the supervisor's own compiled kernels so that the first real tick is fast.

        The first call of a compiled kernel loads it (about 0.4 s); a restarted controller
        would otherwise answer its first joint state that late. The core warmed its kernels
        up when it was built (``ControllerCore.warm_up``). No state changes. Returns the
        time taken [s].
        """
        t0 = time.perf_counter()
        scratch = np.zeros(self.k)  # the supervisor's own kernels, on scratch arrays
        ramp_torque(scratch, scratch.copy(), self._lower, self._upper,
                    self.core.actuation.unactuated, True, 1.0, scratch.copy())  # fmt: skip
        all_finite(scratch, scratch)
        return time.perf_counter() - t0

    # -- commands from the operator -------------------------------------------------------

    def reset(self) -> bool:
        """Clear a latched fault; return True if one was latched. The torque ramps back."""
        was = bool(self._latched)
        self._latched = ''
        self._qp_fail = 0
        return was

    def set_mode(self, mode: str) -> None:
        """Switch the control law (ramped); a QP solver is built now, so errors show here.

        :raises ConfigError: unknown mode. Solver construction errors propagate too.
        """
        if mode in ('qp', 'dynamics_qp'):
            self.core.solver(mode)
        self.core.set_mode(mode)
        self._qp_fail = 0
        self._ramping = True

    def set_target(self, x: Sequence[float] | np.ndarray) -> bool:
        """Regulate to point ``x`` [m] (eq. 11 with ẋ_d = ẍ_d = 0); False if invalid."""
        try:
            arr = np.asarray(x, dtype=float)
            valid = arr.shape == (3,) and bool(np.all(np.isfinite(arr)))
        except (TypeError, ValueError):
            valid = False
        if not valid:
            self._reject('target_invalid')
            return False
        self._hold = arr.copy()
        self._trajectory = HoldPosition(arr)
        return True

    def start_triangle(self, t_now: float, side: float = 0.1, duration: float = 3.0) -> bool:
        """Draw the Fig. 5 triangle from the current hold point, starting at ``t_now`` [s]."""
        if self._hold is None or not math.isfinite(t_now):
            return False
        self._trajectory = TriangleTrajectory(self._hold, side, duration, t_start=t_now)
        return True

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

    @property
    def hold_point(self) -> np.ndarray | None:
        return None if self._hold is None else self._hold.copy()

    def statistics(self) -> LoopStatistics:
        """Compute-time percentiles and loop rate over the window (allocates: call at ~Hz)."""
        n = min(self._n_ticks, self._compute.shape[0])
        if n == 0:
            return LoopStatistics(0, 0.0, 0.0, 0.0, 0.0, dict(self.rejected))
        times = self._compute[:n]
        p50, p99 = np.percentile(times, [50.0, 99.0])
        rate = 0.0
        if n >= 2:
            rx = self._rx_times[:n]
            span = float(rx.max() - rx.min())
            rate = (n - 1) / span if span > 0.0 else 0.0
        return LoopStatistics(
            self._n_ticks, float(p50), float(p99), float(times.max()), rate, dict(self.rejected)
        )

    # -- internals ----------------------------------------------------------------------

    def _parse(
        self,
        names: Sequence[str],
        position: Sequence[float] | np.ndarray,
        velocity: Sequence[float] | np.ndarray,
        stamp: float,
    ) -> str:
        """Fill ``_q``, ``_v`` from a message; return '' or the rejection reason."""
        # Fast path: the names of the last accepted message again (every message of a
        # driver), compared by value (a list of str) instead of being re-validated.
        same = type(names) is list and names == self._names_seen
        if not same:
            names = list(names)
            if not all(isinstance(n, str) for n in names):
                return 'malformed_names'
        pos = np.asarray(position, dtype=np.float64)
        vel = np.asarray(velocity, dtype=np.float64)
        n_names = len(names)
        if pos.ndim != 1 or pos.shape[0] != n_names:
            return 'position_length'
        if vel.ndim != 1 or vel.shape[0] != n_names:
            return 'velocity_length'
        if same or names == self.joints:
            np.copyto(self._q, pos)
            np.copyto(self._v, vel)
            self._names_seen = self.joints
        else:
            if len(set(names)) != len(names):
                return 'duplicate_names'
            lookup = {n: i for i, n in enumerate(names)}
            idx = [lookup[j] for j in self.joints if j in lookup]
            if not idx:
                return 'unknown_joints'
            if len(idx) != self.k:
                return 'missing_joints'
            self._q[:] = pos[idx]
            self._v[:] = vel[idx]
        if not all_finite(self._q, self._v):
            return 'non_finite'
        stamp = float(stamp)
        if not math.isfinite(stamp):
            return 'bad_stamp'
        if stamp < self._last_stamp:
            if self._missed >= self.settings.stale_ticks and self._bad_reason in (
                '',
                'stamp_backwards',
            ):
                # No good state for longer than the staleness limit, and the source speaks
                # again with an earlier clock that moves forward (two increasing stamps): a
                # restarted driver (a lockstep emulator restarts at t = 0), i.e. a new time
                # base. A repeated old stamp never qualifies.
                candidate = self._rebase_candidate
                self._rebase_candidate = stamp
                if candidate is not None and stamp > candidate:
                    self._last_stamp = -math.inf
                    self._rebase_candidate = None
                    return ''
            return 'stamp_backwards'
        return ''

    def _reject(self, reason: str) -> None:
        self.rejected[reason] = self.rejected.get(reason, 0) + 1
        self.last_rejection = reason
        if not reason.startswith(('fault_mask', 'target')):
            self._bad_reason = reason

    def _latch(self, reason: str) -> None:
        if not self._latched:
            self._latched = reason

    def _target(self, stamp: float) -> TaskTarget:
        if self._trajectory is None:
            self._hold = self.core.model.ee_position(self._q)
            self._trajectory = HoldPosition(self._hold)
        return self._trajectory.sample(stamp)

    def _control(self, stamp: float) -> Command:
        """One good joint state: the control law, or the safe torque when latched."""
        self._have_state = True
        core = self.core
        if self._latched:
            core.update_state(self._q, self._v, stamp)
            reason = self.safe_reason
            tau = self._finish(core.safe_torque(), 1, 'safe:latched')
            self._status = 'safe'
            pred = self._predict(tau)
            return Command(tau, stamp, 'safe', reason, None, pred, self._ramping)
        output = core.step(self._q, self._v, self._target(stamp), stamp)
        status = output.status
        if status.startswith('qp_fallback'):
            self._qp_fail += 1
            if self._qp_fail >= self.settings.qp_fail_ticks:
                self._latch(f'qp_failure ({self._qp_fail} ticks): {status}')
        else:
            self._qp_fail = 0
        if status == 'non_finite_torque':
            self._latch('non_finite_torque')
        if self._latched:
            reason = self.safe_reason
            tau = self._finish(core.safe_torque(), 1, 'safe:latched')
            self._status = 'safe'
            return Command(tau, stamp, 'safe', reason, None, self._predict(tau), self._ramping)
        source = 'control:dropped' if status == 'task_dropped' else 'control:' + core.mode
        tau = self._finish(output.tau, 1, source)
        state = core.state
        pred = output.decomposition.x_dd_predicted
        if self._changed:  # tau != output.tau
            # The ramp changed the torque: correct the prediction by J A⁻¹ ΔΓ.
            pred = pred + state.J @ np.linalg.solve(state.A, tau - output.tau)
        if not all_finite(pred, pred):
            pred = np.zeros(3)
        self._status = status
        return Command(tau, stamp, status, '', output, pred, self._ramping)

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
        """Ramp towards ``target`` after a transition, then the final guard.

        The arithmetic is the compiled ``_kernels.ramp_torque``; ``self._changed`` tells
        whether the result differs from ``target`` (the ramp or the guard changed it).
        """
        if source != self._source:
            self._source = source
            self._ramping = True
        step = self.settings.torque_rate_limit * self.settings.tick_period * ticks
        buf = self._target_tau
        self._ramping, self._changed = ramp_torque(
            np.asarray(target, dtype=np.float64),
            self._last_tau,
            self._lower,
            self._upper,
            self.core.actuation.unactuated,
            self._ramping,
            step,
            buf,
        )
        return buf.copy()

    def _safe_fallback(self, stamp: float) -> Command:
        """The answer to an exception: the safe torque if computable, else zero (ramped)."""
        reason = self.safe_reason or 'exception'
        try:
            target: Any = self.core.safe_torque() if self._have_state else np.zeros(self.k)
        except Exception:
            target = np.zeros(self.k)
        try:
            tau = self._finish(target, 1, 'safe:fallback')
        except Exception:
            tau = np.zeros(self.k)
            self._last_tau[:] = 0.0
        self._status = 'safe'
        return Command(tau, stamp, 'safe', reason, None, None, self._ramping)
