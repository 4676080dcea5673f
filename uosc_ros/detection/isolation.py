"""Fault isolation: which pattern explains the momentum residual, with thresholds.

The decision signal z is the residual r of ``momentum_observer`` through one more
first-order stage, and c the commanded torque through the same two stages, so that a joint
delivering α times its command shows, once the filters settle, as z_i = (α − 1) c_i. With
per-joint thresholds θ_i (``DetectionConfig``: friction, model error, sensor noise) and the
normalised residual ζ = z / θ, each tick is one of (``ResidualPattern``), tried in order:

1. ``QUIET``: |ζ_j| ≤ 1 on every joint: friction, model error and noise are below the
   thresholds (small broadband residuals).
2. ``JOINT_FAILURE``: joint i alone is above its threshold, its residual has the signature
   of lost torque — opposed to the command and |z_i| ≤ (1 + overload) |c_i| + θ_i (a drive
   cannot lose more than it was asked for; a push on one joint need not oppose the command)
   — and a hand force does not explain z as well (next item).
3. ``EXTERNAL_FORCE``: z ≈ Jᵀ F, a force at the hand: F̂ is the weighted least-squares force
   (rows scaled by 1/θ) within the ball |F| ≤ ``max_hand_force`` (``kernels.bounded_force``:
   where the evidence rows barely see one direction of a force, the unconstrained fit
   swings far along it from tick to tick, past the bound, while a push inside it fits as
   well); it explains z when every |ζ_j − (Jᵀ F̂)_j / θ_j| ≤ 1. When both explain z, the
   failure of joint i is preferred only once its misfit (the largest |ζ_j|, j ≠ i) has
   been smaller than the force's by more than ``isolation_margin`` for long enough: its
   lead L_i ← max(0, L_i + misfit_F − misfit_i − ``isolation_margin``), summed over
   consecutive ticks naming it, exceeds ``isolation_lead`` (a sequential test of the two
   explanations, as the confirmation excess is of the residual's size). Where a joint's
   residual direction lies (almost) in the span of Jᵀ, a push and that joint's failure look
   the same and noise flips the difference from tick to tick; then only a force larger
   than any expected push tells them apart.
4. ``FAILURE_AND_FORCE``: z ≈ Jᵀ F + e_i m_i: joint i's row left out, F̂ fitted to the
   others, m_i = z_i − (Jᵀ F̂)_i has the signature of lost torque and |m_i| > θ_i; only for
   joints whose residual direction is at least ``min_separation`` from the span of Jᵀ, with
   more than ``min_evidence_rows`` evidence rows (F̂ is fitted on the others: as many rows
   as every other rule has), and, when the force alone explains z too, only if its misfit
   is smaller by ``combined_margin`` (tried before 3, decided after it).
5. ``UNEXPLAINED``: none of these (two failures at once, a contact elsewhere on the arm):
   no failure is declared.

Joints already detected or announced as failed, and joints within ``limit_margin`` of a
position limit (whose stop adds an unknown torque), are not evidence: their rows are left
out of every test; so are all joints while any joint is faster than ``speed_limit_scale``
times its velocity limit, and for ``impact_hold`` after the last one has slowed down (the
hard deceleration that ends such a spell is as violent as an impact). A joint is evidence
again once it is off the stop (and every joint is slow enough) and its residual, which
still carries what happened through the filters, is back under its threshold. When any
joint, failed ones included, arrives at a stop, no joint is evidence for ``impact_hold``:
the stop's impulse acts on that joint's row alone in the arm, but in the residual, through
the model's inertia error (A_model A_true⁻¹ − I) times the impulse, it reaches every row,
and the two filter stages carry it for ~5/K. A failure is therefore confirmed only by a
residual that persists after that transient is over. With fewer than ``min_evidence_rows``
evidence rows (a hand force has three components: with four rows or fewer it explains
almost any residual of the others) the tick is ``UNEXPLAINED``. A failure latches after
``persistence`` consecutive ticks naming the same joint whose residual has, summed over
those ticks, exceeded its threshold by ``confirmation_excess`` thresholds
(:meth:`FaultIsolator.persist`); it stays until :meth:`FaultIsolator.reset`.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np
from scipy.signal import lfilter

from uosc_ros.config.detection import DetectionConfig
from uosc_ros.detection import kernels
from uosc_ros.types import JointLimits, RobotState


class ResidualPattern(enum.Enum):
    """What explains the residual at one tick (see the module docstring)."""

    QUIET = 'quiet'
    EXTERNAL_FORCE = 'external_force'
    JOINT_FAILURE = 'joint_failure'
    FAILURE_AND_FORCE = 'failure_and_force'
    UNEXPLAINED = 'unexplained'


_PATTERNS = {
    kernels.QUIET: ResidualPattern.QUIET,
    kernels.EXTERNAL_FORCE: ResidualPattern.EXTERNAL_FORCE,
    kernels.JOINT_FAILURE: ResidualPattern.JOINT_FAILURE,
    kernels.FAILURE_AND_FORCE: ResidualPattern.FAILURE_AND_FORCE,
    kernels.UNEXPLAINED: ResidualPattern.UNEXPLAINED,
}


@dataclass
class TickDecision:
    """The pattern of one tick: the joint named (−1: none), the missing torque estimate
    m [N·m] (z_i, or z_i − (Jᵀ F̂)_i with a force) and the hand force estimate F̂ [N]."""

    pattern: ResidualPattern
    joint: int
    missing: float
    force: np.ndarray  # (3,), zeros unless the pattern has a force


class FaultIsolator:
    """Per-tick pattern classification with persistence and latching.

    :param nv: number of joints k.
    :param config: thresholds and isolation settings.
    :param limits: joint position limits [rad] (``RobotModel.limits``).
    :param noise_gain: G [1/s], the noise gain of the two filter stages (``noise_gain``).
    """

    def __init__(
        self,
        nv: int,
        config: DetectionConfig,
        limits: JointLimits,
        noise_gain: float,
        dt: float = 1e-3,
    ) -> None:
        self.config = config
        self.nv = nv
        self._hold_ticks = int(round(config.impact_hold / dt))
        self.hold_left = 0  # ticks of the impact hold still to run
        self._at_stop = np.zeros(nv, dtype=bool)  # within the margin of a limit, last tick
        self._arrived = np.zeros(nv, dtype=bool)
        self._beyond = np.zeros(nv, dtype=bool)  # scratch of _impact_hold (no per-tick arrays)
        self._speed_now = np.zeros(nv)
        self._over_speed = np.zeros(nv, dtype=bool)
        self._fast = False  # a joint was over its speed limit at the last tick
        self._floor = np.array(config.floors(nv))
        self._noise = config.noise_sigmas * config.velocity_noise * noise_gain
        self._lower = np.asarray(limits.lower, dtype=float) + config.limit_margin
        self._upper = np.asarray(limits.upper, dtype=float) - config.limit_margin
        self._speed = np.asarray(limits.velocity, dtype=float) * config.speed_limit_scale
        self.threshold = np.zeros(nv)  # θ(q) of the last tick [N·m]
        self.dynamics = np.zeros(nv)  # |A q̈| + |b| smoothed, for the relative term [N·m]
        self._scale = np.zeros(nv)
        self.latched = np.zeros(nv, dtype=bool)
        self.announced = np.zeros(nv, dtype=bool)  # failures reported by the drives
        self.blocked = np.zeros(nv, dtype=bool)  # near a stop, or its residual not yet back
        self.evidence = np.zeros(nv, dtype=bool)  # rows the last tick's tests used
        self._excluded = np.zeros(nv, dtype=bool)
        self._run_joint = -1
        self._run_length = 0
        self._run_excess = 0.0  # Σ (|m|/θ − 1) over the run
        self._candidate_since = -1  # run length at which it became a candidate
        self._none = TickDecision(ResidualPattern.QUIET, -1, 0.0, np.zeros(3))
        self._unexplained = TickDecision(ResidualPattern.UNEXPLAINED, -1, 0.0, np.zeros(3))
        self._force = np.zeros(3)  # the kernel's output
        self._lead = np.zeros(nv)  # each joint's lead over a push that fits too (rule 2)
        self._margins = kernel_margins(config)

    def reset(self) -> None:
        """Forget the latched failures, the persistence run and the impact hold."""
        self.latched[:] = False
        self.blocked[:] = False
        self.hold_left = 0
        self._lead[:] = 0.0
        self._run_joint, self._run_length, self._run_excess = -1, 0, 0.0

    def screen(self, z: np.ndarray, c: np.ndarray, state: RobotState) -> bool:
        """Update the thresholds θ_i = floor_i + ρ (|c_i| + D_i) + ν |q̇_i| + κ σ_v G ‖A_i,:(q)‖
        [N·m] (``DetectionConfig``) for the smoothed command c and the row's dynamics D
        (``dynamics``: the smoothed |A q̈| plus |b|, filled by the detector), the blocked
        joints and the evidence rows; return whether an evidence row is over its
        threshold."""
        cfg = self.config
        np.logical_or(self.latched, self.announced, out=self._excluded)
        self._impact_hold(state.q, state.v)
        scale = self._scale
        np.abs(c, out=scale)
        scale += self.dynamics
        over = bool(
            kernels.screen(
                (z, scale, state.A, state.q, state.v),
                (self._floor, self._noise, cfg.relative_threshold, cfg.viscous_threshold),
                (self._lower, self._upper, self._speed),
                (self._excluded, self.blocked),
                (self.threshold, self.evidence),
            )
        )
        if self.hold_left > 0:
            self.hold_left -= 1
            self.evidence[:] = False
            return False
        return over

    def _impact_hold(self, q: np.ndarray, v: np.ndarray) -> None:
        """Start the impact hold when a joint has arrived at a stop since the last tick, or
        when the last joint over its speed limit has come back under it (the hard
        deceleration that ends an over-speed spell carries the model's error through the
        filters as an impact does)."""
        at_stop, arrived = self._at_stop, self._arrived
        np.copyto(arrived, at_stop)
        np.less_equal(q, self._lower, out=at_stop)
        np.greater_equal(q, self._upper, out=self._beyond)
        at_stop |= self._beyond
        np.greater(at_stop, arrived, out=arrived)  # at a stop now and not before
        np.abs(v, out=self._speed_now)
        np.greater(self._speed_now, self._speed, out=self._over_speed)
        fast = bool(self._over_speed.any())
        if arrived.any() or (self._fast and not fast):
            self.hold_left = self._hold_ticks
        self._fast = fast

    def classify(self, z: np.ndarray, c: np.ndarray, state: RobotState) -> TickDecision:
        """The pattern of this tick for the decision signal z and the smoothed command c."""
        cfg = self.config
        if not self.screen(z, c, state):
            self._lead[:] = 0.0
            return self._none
        theta, evidence = self.threshold, self.evidence
        if np.count_nonzero(evidence) < cfg.min_evidence_rows:
            self._lead[:] = 0.0
            return self._unexplained  # too few rows to tell a failure from a hand force
        code, joint, missing = kernels.isolate(
            z,
            c,
            theta,
            state.J,
            evidence,
            cfg.max_hand_force,
            self._margins,
            self._lead,
            self._force,
        )
        return TickDecision(_PATTERNS[code], joint, missing, self._force.copy())

    def persist(self, decision: TickDecision) -> int:
        """Advance the persistence run; return the joint whose run has just become a
        candidate — at least ``persistence`` ticks naming it and an excess Σ (|m|/θ − 1)
        of its missing-torque estimate over its threshold, summed over the run, of at
        least ``confirmation_excess`` — and again every ``persistence`` ticks while it
        lasts, else −1. The caller confirms it with :meth:`latch`.

        The excess is a sequential test on the residual's size: a lost heavy drive is many
        thresholds over within a few ticks, while the model error of a fast reversal or an
        impact rises barely over its threshold and falls again; the first latches in
        ``persistence`` ticks, the second would need (excess / (ζ − 1)) ticks of it."""
        joint = decision.joint
        if joint < 0 or self.latched[joint] or self.announced[joint]:
            self._run_joint, self._run_length, self._run_excess = -1, 0, 0.0
            return -1
        if joint == self._run_joint:
            self._run_length += 1
        else:
            self._run_joint, self._run_length, self._run_excess = joint, 1, 0.0
            self._candidate_since = -1
        theta = max(float(self.threshold[joint]), 1e-12)
        self._run_excess += max(abs(decision.missing) / theta - 1.0, 0.0)
        cfg = self.config
        if self._candidate_since < 0:
            if self._run_length < cfg.persistence or self._run_excess < cfg.confirmation_excess:
                return -1
            self._candidate_since = self._run_length
        if (self._run_length - self._candidate_since) % cfg.persistence == 0:
            return joint
        return -1

    def latch(self, joint: int) -> None:
        """Declare ``joint`` failed (until :meth:`reset`)."""
        self.latched[joint] = True
        self._run_joint, self._run_length, self._run_excess = -1, 0, 0.0


def kernel_margins(config: DetectionConfig) -> tuple[float, float, float, float, float, float]:
    """The settings ``kernels.isolate`` takes as its ``margins``, in its order."""
    return (
        config.isolation_margin,
        config.isolation_lead,
        config.combined_margin,
        config.min_separation,
        config.overload,
        float(config.min_evidence_rows),
    )


def noise_gain(config: DetectionConfig, dt: float, taps: int = 20000) -> float:
    """G [1/s]: std of z per unit std of white velocity noise, per unit inertia, at control
    period dt [s].

    Velocity noise n enters eq. (1) of ``momentum_observer`` as A (n_{k+1} − n_k) / dt; with
    h the impulse response of the two first-order stages, var z_i = (σ_v ‖A_i,:‖ / dt)² Σ_j
    (h_j − h_{j−1})², so G = √(Σ_j (h_j − h_{j−1})²) / dt.
    """
    impulse = np.zeros(taps)
    impulse[0] = 1.0
    h = impulse
    for gain in (config.observer_gain, config.smoothing_gain):
        a = gain * dt  # y_{k+1} = y_k + a (x_k − y_k)
        h = lfilter([0.0, a], [1.0, a - 1.0], h)
    dh = np.diff(h, prepend=0.0)
    return float(np.sqrt(np.sum(dh * dh)) / dt)
