"""The per-tick failure detector: momentum residual → decision signal → isolation → latch.

One call per control tick, beside the controller, on the ``RobotState`` the controller has
just filled (``RobotModel.update``) and the torque it commanded at the previous tick::

    state = core.update_state(q, v, stamp)         # or core.step(...), which fills it
    result = detector.step(core.state, tau_prev, stamp)
    if result.new_failure is not None:
        core.set_fault_mask(result.mask)

The result is the detector's own object, updated in place every tick (copy what you keep).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from uosc_ros.config.detection import DetectionConfig
from uosc_ros.detection.fraction import estimate_fraction
from uosc_ros.detection.hand_load import HandLoad
from uosc_ros.detection.isolation import FaultIsolator, ResidualPattern, noise_gain
from uosc_ros.detection.momentum_observer import MomentumObserver
from uosc_ros.types import Actuation, JointLimits, RobotState

MAX_GAP = 20  # [steps] a longer gap between measurements restarts the residual


@dataclass(frozen=True)
class DetectedFailure:
    """A latched failure of one joint.

    :param joint: joint index (joint order of the model).
    :param time: stamp of the tick at which it latched [s].
    :param onset: estimated time at which the joint started to lose torque [s].
    :param fraction: estimated delivered-torque fraction α (applied = α × commanded), [0, 1].
    :param missing_torque: the isolation's estimate of the missing torque at latch [N·m]
        (through the filters: lags the true one).
    :param onset_in_window: whether the onset was found in the history window (else it is
        older than ``fraction_window`` and ``onset`` is the window's start).
    """

    joint: int
    time: float
    onset: float
    fraction: float
    missing_torque: float
    onset_in_window: bool


@dataclass
class DetectionResult:
    """The detector's output for one tick.

    ``mask`` uses the ``Actuation`` convention (1.0 = detected un-actuated); ``force`` is the
    hand force [N] of this tick's pattern with the steady load (zero unless the pattern has
    a force); ``hand_load`` the steady load F̄ [N] alone (``hand_load``); ``failures`` are the
    latched failures in order of detection, ``new_failure`` the one that latched this tick.
    """

    mask: np.ndarray
    pattern: ResidualPattern = ResidualPattern.QUIET
    force: np.ndarray = field(default_factory=lambda: np.zeros(3))
    hand_load: np.ndarray = field(default_factory=lambda: np.zeros(3))
    failures: tuple[DetectedFailure, ...] = ()
    new_failure: DetectedFailure | None = None

    @property
    def latest(self) -> DetectedFailure | None:
        """The most recent latched failure, if any."""
        return self.failures[-1] if self.failures else None


class FaultDetector:
    """Momentum observer, smoothing stage, isolation and latches of one arm.

    :param nv: number of joints k.
    :param limits: joint position limits (``RobotModel.limits``).
    :param config: settings; ``DetectionConfig()`` by default.
    :param dt: control period = physics step [s] (``supervisor.tick_period``).
    :raises ConfigError: a gain with K dt > 1, or a floor of neither 1 nor nv values.
    """

    def __init__(
        self,
        nv: int,
        limits: JointLimits,
        config: DetectionConfig | None = None,
        dt: float = 1e-3,
    ) -> None:
        self.config = cfg = config or DetectionConfig()
        cfg.check_period(dt)
        self.dt = float(dt)
        self.observer = MomentumObserver(nv, cfg.observer_gain, dt)
        self.isolator = FaultIsolator(nv, cfg, limits, noise_gain(cfg, dt), dt)
        self.nv = nv
        self._a = cfg.smoothing_gain * dt
        self.hand_load = HandLoad(cfg, dt)  # the steady hand force F̄, out of z
        self.smoothed = np.zeros(nv)  # the residual through the second stage [N·m]
        self.z = np.zeros(nv)  # decision signal: smoothed − Jᵀ F̄ [N·m]
        self.command_smoothed = np.zeros(nv)  # c through the same two stages [N·m]
        self.inertial_smoothed = np.zeros(nv)  # A q̈ through the same two stages [N·m]
        self._tmp = np.zeros(nv)
        window = cfg.fraction_window
        self._d_hist = np.zeros((window, nv))  # ring buffers of d_k and τ_k
        self._tau_hist = np.zeros((window, nv))
        self._filled = 0
        self._head = 0
        self._last_stamp = 0.0
        self.skipped = 0  # states after dropped ones, taken without a sample
        self.result = DetectionResult(mask=np.zeros(nv))

    def reset(self) -> None:
        """Clear the latched failures (the ``~/reset`` of the node); the observer runs on.
        A released joint is not evidence until its residual, which still carries the time
        it was held at 0 N·m, is back under its threshold."""
        released = self.isolator.latched.copy()
        self.isolator.reset()
        self.isolator.blocked |= released
        self.result.mask[:] = 0.0
        self.result.failures = ()
        self.result.new_failure = None

    def set_announced(self, mask: np.ndarray) -> None:
        """Joints the drives report as failed (1.0 = un-actuated, ``Actuation`` convention):
        not evidence for the isolation, never latched by the detector.

        A joint the drives report restored is not evidence until its residual is back under
        its threshold (the restore's transient, like a stop's, is not a failure).

        :raises MalformedInputError: wrong length or values other than 0 and 1.
        """
        announced = Actuation.from_mask(mask, self.nv).unactuated
        isolator = self.isolator
        isolator.blocked |= isolator.announced & ~announced
        isolator.announced[:] = announced

    def restart(self) -> None:
        """Forget the latches, the residual history and the hand load."""
        self.reset()
        self.resync()
        self.hand_load.reset()

    def resync(self) -> None:
        """Forget the residual history, keep the latches: after a gap in the measurements or
        a command the observer did not see, the next step only stores its state."""
        self.observer.reset()
        self.smoothed[:] = 0.0
        self.z[:] = 0.0
        self.command_smoothed[:] = 0.0
        self.inertial_smoothed[:] = 0.0
        self._filled = self._head = 0
        self.isolator.blocked[:] = False

    def step(self, state: RobotState, tau_prev: np.ndarray, stamp: float) -> DetectionResult:
        """Advance one tick with the new measurement's state and the torque in force over
        the step before it (the drives' reported effort, or the previous command).

        The steps since the previous measurement are round((stamp − previous stamp) / dt):
        0 (the same state again) changes nothing; 1 is a sample of eq. (1)–(2); 2 to
        ``MAX_GAP`` (states dropped on the way) give no sample — the residual holds and the
        state is the base of the next one — since ``tau_prev`` covers one step only; more
        than ``MAX_GAP`` steps, or a stamp going back, restart the residual
        (:meth:`resync`).

        :raises MalformedInputError: ``tau_prev`` of the wrong shape or not finite.
        """
        result = self.result
        result.new_failure = None
        steps = int(round((stamp - self._last_stamp) / self.dt))
        if self.observer.primed and steps == 0:
            return result  # the same measurement again (a re-published state): nothing new
        if self.observer.primed and (steps > MAX_GAP or steps < 0):
            self.resync()
        steps = max(steps, 1)
        self._last_stamp = stamp
        if not self.observer.primed or steps > 1:
            # A state after dropped ones spans steps whose torques the reported effort (one
            # step's) does not cover, with an O(n dt) error of eq. (1) besides: no sample
            # is taken from it, the residual holds, the next increment starts here.
            self.observer.skip(state)
            self.isolator.screen(self.z, self.command_smoothed, state)
            self.skipped += steps > 1
            return result
        r = self.observer.update(state, tau_prev)
        a, tmp = self._a, self._tmp
        np.subtract(r, self.smoothed, out=tmp)
        tmp *= a
        self.smoothed += tmp
        self.hand_load.remove(self.smoothed, state.J, self.z)
        np.subtract(self.observer.command_filtered, self.command_smoothed, out=tmp)
        tmp *= a
        self.command_smoothed += tmp
        np.subtract(self.observer.inertial_filtered, self.inertial_smoothed, out=tmp)
        tmp *= a
        self.inertial_smoothed += tmp
        # The model's error scales with the dynamics in each row: |A q̈| and |b| too, not
        # only the command (a fall the controller does not hold moves rows it commands
        # little).
        dynamics = self.isolator.dynamics
        np.abs(self.inertial_smoothed, out=dynamics)
        np.abs(state.b, out=tmp)
        dynamics += tmp
        head = self._head
        # One sample per single-step measurement (the fraction fit's sums are over steps),
        # the hand load taken out as from z.
        self.hand_load.remove(self.observer.disturbance, state.J, self._d_hist[head])
        np.copyto(self._tau_hist[head], tau_prev)
        self._head = (head + 1) % self._d_hist.shape[0]
        self._filled = min(self._filled + 1, self._d_hist.shape[0])
        isolator = self.isolator
        decision = isolator.classify(self.z, self.command_smoothed, state)
        self.hand_load.learn(
            decision.pattern, self.z, isolator.threshold, state.J, isolator.evidence
        )
        result.pattern = decision.pattern
        result.force[:] = decision.force
        if decision.pattern in (ResidualPattern.EXTERNAL_FORCE, ResidualPattern.FAILURE_AND_FORCE):
            result.force += self.hand_load.force
        result.hand_load[:] = self.hand_load.force
        joint = self.isolator.persist(decision)
        if joint >= 0:
            failure = self._confirm(joint, decision.missing, stamp)
            if failure is not None:
                self.isolator.latch(joint)
                result.mask[joint] = 1.0
                result.failures = (*result.failures, failure)
                result.new_failure = failure
        return result

    def _confirm(self, joint: int, missing: float, stamp: float) -> DetectedFailure | None:
        """The failure of ``joint`` if the history since its onset shows lost torque.

        The change-point fit (``fraction``) sees the unfiltered disturbance: a joint that
        delivered more than ``max_fraction`` of its command (α = 1: nothing lost, α > 1: it
        got more) or lost more than ``overload`` beyond it (α < −overload) did not lose
        actuation, whatever the filtered residual looked like in its transient.
        """
        n, head = self._filled, self._head
        order = (np.arange(head - n, head)) % self._d_hist.shape[0]  # oldest first
        estimate = estimate_fraction(self._d_hist[order, joint], self._tau_hist[order, joint])
        if not -self.config.overload <= estimate.raw <= self.config.max_fraction:
            return None
        return DetectedFailure(
            joint=joint,
            time=stamp,
            onset=stamp - (estimate.onset_ago + 1) * self.dt,  # start of its step
            fraction=estimate.fraction,
            missing_torque=missing,
            onset_in_window=estimate.onset_in_window,
        )
