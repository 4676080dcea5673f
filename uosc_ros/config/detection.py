"""Settings of the actuation-failure detector (``uosc_ros.detection``): the momentum
observer's gains, the thresholds and the isolation's margins.

ROS parameter names are ``detection.<field>``; the control period (the observer's step) is
``supervisor.tick_period``, and every gain K must satisfy 0 < K · tick_period ≤ 1
(checked by ``ControllerConfig``). ``docs/fault-detection.md`` shows the measurements the
defaults come from (the robustness experiment's sensor noise and model mismatch, pushes of
up to 30 N).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from uosc_ros.config.choices import FaultSource
from uosc_ros.config.spec import spec
from uosc_ros.errors import ConfigError

FAULT_SOURCES: tuple[str, ...] = FaultSource.values()  # ('topic', 'observer', 'both')


@dataclass(frozen=True)
class DetectionConfig:
    """Gains, thresholds and isolation settings of ``uosc_ros.detection``.

    The decision signal z is the residual r through one more first-order stage (gain
    ``smoothing_gain``); the commanded torque goes through the same two stages (c). Per
    joint i the threshold is θ_i = floor_i + ``relative_threshold`` (|c_i| + D_i) +
    ``viscous_threshold`` |q̇_i| + ``noise_sigmas`` · ``velocity_noise`` · G ‖A_i,:(q)‖, G
    [1/s] the white-noise gain of the two stages (``isolation.noise_gain``), D_i the row's
    dynamics: the inertial torque (A q̈)_i through the same two stages, in magnitude, plus
    |b_i| (Coriolis and centrifugal). A failure latches after ``persistence`` ticks naming
    the same joint whose missing torque m has exceeded its threshold by Σ (|m|/θ − 1) ≥
    ``confirmation_excess`` over them, and only if the change-point fit of the delivered
    fraction (``fraction``) over ``fraction_window`` ticks lies in [−overload,
    max_fraction]. A steady load at the hand (``hand_load_time``, ``max_hand_load``:
    ``detection.hand_load``) is taken out of z first. See ``uosc_ros.detection.isolation``
    for the rules the margins enter.
    """

    observer_gain: float = spec(
        100.0, 'K of the momentum residual (time constant 1/K); K x tick period <= 1', '1/s',
        low=0.0, open_low=True,
    )  # fmt: skip
    smoothing_gain: float = spec(
        100.0, 'gain of the stage the isolation decides on; x tick period <= 1', '1/s',
        low=0.0, open_low=True,
    )  # fmt: skip
    threshold_floor: tuple[float, ...] = spec(
        (0.4,), 'friction and unmodelled load: one value or one per joint', 'N·m', low=0.0
    )
    relative_threshold: float = spec(
        0.05, "model error in proportion to the smoothed command and the row's dynamics "
        '(|A qdd| + |b|)', low=0.0,
    )  # fmt: skip
    viscous_threshold: float = spec(0.1, 'unmodelled viscous friction', 'N·m·s/rad', low=0.0)
    velocity_noise: float = spec(
        0.01, 'expected standard deviation of the measured joint velocity', 'rad/s', low=0.0
    )
    noise_sigmas: float = spec(6.0, 'noise standard deviations a residual must exceed', low=0.0)
    persistence: int = spec(3, 'consecutive ticks naming a joint before it latches', low=1)
    confirmation_excess: float = spec(
        2.0, "the residual's excess over its threshold, sum over the run of (|m|/theta - 1), "
        'a failure must gather before it latches: a transient barely over the threshold '
        'does not', low=0.0,
    )  # fmt: skip
    min_evidence_rows: int = spec(
        5, 'fewest evidence rows with which a failure is told from a hand force (3 + 2)', low=1
    )
    max_hand_force: float = spec(
        36.0, 'largest force at the hand explained as a push', 'N', low=0.0, open_low=True
    )
    isolation_margin: float = spec(
        0.1, 'misfit margin by which a joint failure must beat a hand force', low=0.0
    )
    isolation_lead: float = spec(
        0.5, 'lead over a push that fits too, sum over consecutive ticks of (the push misfit '
        "- the failure's - isolation_margin), a failure must gather before it is preferred",
        low=0.0,
    )  # fmt: skip
    combined_margin: float = spec(
        0.5, "margin by which 'force and joint failure' must beat the force alone", low=0.0
    )
    min_separation: float = spec(
        0.2, "distance of a joint's residual from span(J^T) for 'force and failure'",
        low=0.0, high=1.0,
    )  # fmt: skip
    overload: float = spec(
        0.2, 'a lost torque may exceed the command by this fraction (plus the threshold)',
        low=0.0,
    )  # fmt: skip
    limit_margin: float = spec(
        0.02, 'a joint this close to a position limit is not evidence', 'rad', low=0.0
    )
    speed_limit_scale: float = spec(
        2.0, 'no joint is evidence while one is faster than this x its velocity limit',
        low=0.0, open_low=True,
    )  # fmt: skip
    fraction_window: int = spec(
        64, 'ticks of history of the delivered-fraction fit; >= 2 x persistence', low=2
    )
    impact_hold: float = spec(
        0.08,
        'after any joint (failed ones too) arrives at a stop, or the last one over its speed '
        "limit slows down, no joint is evidence for this long: the impact's impulse leaks "
        "into the other rows through the model's inertia error and leaves the filters after "
        '~5/K',
        's',
        low=0.0,
    )
    use_reported_effort: bool = spec(
        True,
        "pair each state with its message's effort (the torque in force over the step: "
        'late, repeated or clipped commands) instead of the last command sent, when the '
        'message reports one per joint',
    )
    max_fraction: float = spec(
        0.5, 'largest delivered fraction that still latches a failure (above it, model '
        'error in a fast motion fakes it)', low=0.0, high=1.0, open_low=True,
    )  # fmt: skip

    hand_load_time: float = spec(
        5.0,
        'time constant of the estimate of a steady load at the hand (a payload), taken out '
        'of the residual before the isolation; 0: no estimate',
        's',
        low=0.0,
    )
    max_hand_load: float = spec(
        20.0, 'largest steady load at the hand the estimate may reach', 'N',
        low=0.0, open_low=True,
    )  # fmt: skip

    def __post_init__(self) -> None:
        object.__setattr__(self, 'threshold_floor', tuple(float(x) for x in self.threshold_floor))
        for name in ('observer_gain', 'smoothing_gain'):
            gain = getattr(self, name)
            if not (math.isfinite(gain) and gain > 0.0):
                raise ConfigError(f'detection.{name} must be positive [1/s], got {gain}')
        floor = self.threshold_floor
        if not floor or not all(math.isfinite(x) and x >= 0.0 for x in floor):
            raise ConfigError(f'detection.threshold_floor must be values >= 0, got {floor}')
        for name in (
            'relative_threshold',
            'viscous_threshold',
            'velocity_noise',
            'noise_sigmas',
            'overload',
            'limit_margin',
            'isolation_margin',
            'isolation_lead',
            'combined_margin',
            'impact_hold',
            'hand_load_time',
            'confirmation_excess',
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ConfigError(f'detection.{name} must be finite and >= 0, got {value}')
        scale = self.speed_limit_scale
        if not (math.isfinite(scale) and scale > 0.0):
            raise ConfigError(f'detection.speed_limit_scale must be positive, got {scale}')
        force = self.max_hand_force
        if not (math.isfinite(force) and force > 0.0):
            raise ConfigError(f'detection.max_hand_force must be positive [N], got {force}')
        load = self.max_hand_load
        if not (math.isfinite(load) and load > 0.0):
            raise ConfigError(f'detection.max_hand_load must be positive [N], got {load}')
        if not 0.0 <= self.min_separation <= 1.0:
            raise ConfigError(
                f'detection.min_separation must be in [0, 1], got {self.min_separation}'
            )
        if not 0.0 < self.max_fraction <= 1.0:
            raise ConfigError(f'detection.max_fraction must be in (0, 1], got {self.max_fraction}')
        if self.min_evidence_rows < 1:
            raise ConfigError(
                f'detection.min_evidence_rows must be >= 1, got {self.min_evidence_rows}'
            )
        if self.persistence < 1:
            raise ConfigError(f'detection.persistence must be >= 1 tick, got {self.persistence}')
        if self.fraction_window < max(2, 2 * self.persistence):
            raise ConfigError('detection.fraction_window must be at least 2 x persistence ticks')
        if self.noise_sigmas == 0.0 and all(x == 0.0 for x in floor):
            raise ConfigError(
                'detection thresholds would be 0: set threshold_floor or noise_sigmas'
            )

    def floors(self, nv: int) -> tuple[float, ...]:
        """``threshold_floor`` for nv joints (one value broadcast) or ``ConfigError``."""
        floor = self.threshold_floor
        if len(floor) == 1:
            return floor * nv
        if len(floor) != nv:
            raise ConfigError(f'threshold_floor needs 1 or {nv} values, got {len(floor)}')
        return floor

    def check_period(self, dt: float) -> None:
        """Raise ``ConfigError`` unless 0 < K dt ≤ 1 for both gains at control period dt [s]."""
        for name in ('observer_gain', 'smoothing_gain'):
            gain = getattr(self, name)
            if not (math.isfinite(dt) and dt > 0.0 and gain * dt <= 1.0):
                raise ConfigError(
                    f'detection.{name} K must satisfy K dt <= 1 at dt = {dt} s, got K = {gain} 1/s'
                )
