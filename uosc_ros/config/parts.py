"""The parts of the controller's configuration, one frozen dataclass each.

Each part validates itself when it is built (``ConfigError`` on a bad value), so a
configuration that exists is a valid one. ROS parameter names are ``<part>.<field>``
(``dynamics_qp.slack_weight``); see :mod:`uosc_ros.config.mapping`.
"""

from __future__ import annotations

from dataclasses import dataclass

from uosc_ros.errors import ConfigError

INTEGRATORS = ('euler', 'rk2', 'rk3', 'rk4')
DAQP_MIN_WEIGHT = 1e-9  # DAQP's Cholesky of the dynamics QP fails below this weight sum


def _require(condition: bool, message: str) -> None:
    if not condition:
        raise ConfigError(message)


def _three(name: str, value: tuple[float, ...]) -> None:
    _require(len(value) == 3, f'{name} must have 3 entries (x, y, z), got {len(value)}')


@dataclass(frozen=True)
class OscConfig:
    """Gains of eq. 11 and of the null-space task (``uosc_ros.osc``).

    ``kvj`` and ``kpj`` are acceleration-level (q̈₀ = k_pj(q_posture − q) − k_vj q̇, the
    package's reading of section 3.2.3). An empty ``posture`` means the posture at start.
    """

    kp: float = 400.0  # [1/s²] eq. 11 (paper: 400)
    kv: float = 40.0  # [1/s] eq. 11 (paper: 40)
    kvj: float = 40.0  # [1/s] null-space joint damping (paper: 40)
    kpj: float = 0.0  # [1/s²] null-space posture stiffness (paper: none)
    posture: tuple[float, ...] = ()  # [rad] empty: the posture at start
    rcond: float = 1e-6  # eigenvalue ratio below which the n×n inverses are damped

    def __post_init__(self) -> None:
        _require(min(self.kp, self.kv, self.kvj, self.kpj) >= 0.0, 'osc gains must be >= 0')
        _require(0.0 < self.rcond < 1.0, 'osc.rcond must be in (0, 1)')


@dataclass(frozen=True)
class TaskQpConfig:
    """The paper's task optimisation, eq. 26–31 (``uosc_ros.task_qp``)."""

    solver: str = 'proxsuite'  # proxsuite, daqp, or any qpsolvers name
    h_a: tuple[float, ...] = (1.0, 100.0, 100.0)  # eq. 28 diag(H_a) (paper Fig. 5)
    h_u: tuple[float, ...] = (1.0, 100.0, 100.0)  # eq. 28 diag(H_u)
    x_dd_lower: tuple[float, ...] = (-100.0, -100.0, -100.0)  # [m/s²] eq. 31
    x_dd_upper: tuple[float, ...] = (100.0, 100.0, 100.0)  # [m/s²] eq. 31

    def __post_init__(self) -> None:
        for name in ('h_a', 'h_u', 'x_dd_lower', 'x_dd_upper'):
            _three(f'task_qp.{name}', getattr(self, name))
        _require(min(self.h_a + self.h_u) > 0.0, 'task_qp.h_a and h_u must be positive')
        _require(
            all(lo <= hi for lo, hi in zip(self.x_dd_lower, self.x_dd_upper, strict=True)),
            'task_qp.x_dd_lower must not exceed x_dd_upper',
        )


@dataclass(frozen=True)
class DynamicsQpConfig:
    """The limit-aware QP over q̈ (``uosc_ros.dynamics_qp``), beyond the paper."""

    solver: str = 'daqp'  # daqp (default), proxsuite, or any qpsolvers name
    task_weight: tuple[float, ...] = (1.0, 100.0, 100.0)  # diag(H) of the hand task
    limit_horizon: float = 0.05  # [s] look-ahead of the position rows
    velocity_horizon: float = 0.01  # [s] look-ahead of the velocity rows
    braking_acceleration: float = 30.0  # [rad/s²] deceleration the braking bound assumes
    slack_weight: float = 1e6  # weight of the limit slacks of actuated joints
    passive_limit_weight: float = 1.0  # slack weight of a failed joint's position rows
    passive_speed_weight: float = 1e3  # slack weight of a failed joint's speed cap
    passive_speed_fraction: float = 0.8  # β of the speed cap (0: the URDF velocity limit)
    regularisation: float = 1e-6  # weight on ‖q̈‖²
    posture_weight: float = 1e-4  # weight of the null-space (posture/damping) task

    def __post_init__(self) -> None:
        _three('dynamics_qp.task_weight', self.task_weight)
        _require(min(self.task_weight) > 0.0, 'dynamics_qp.task_weight must be positive')
        _require(
            self.limit_horizon > 0.0 and self.velocity_horizon > 0.0,
            'dynamics_qp.limit_horizon and velocity_horizon must be positive',
        )
        _require(self.braking_acceleration > 0.0, 'dynamics_qp.braking_acceleration must be > 0')
        _require(
            min(self.slack_weight, self.passive_limit_weight, self.passive_speed_weight) > 0.0,
            'dynamics_qp slack weights must be > 0',
        )
        _require(
            min(self.regularisation, self.posture_weight) >= 0.0,
            'dynamics_qp.regularisation and posture_weight must be >= 0',
        )
        _require(
            0.0 <= self.passive_speed_fraction <= 1.0,
            'dynamics_qp.passive_speed_fraction must be within [0, 1]',
        )
        _require(
            self.solver != 'daqp' or self.posture_weight + self.regularisation >= DAQP_MIN_WEIGHT,
            'dynamics_qp.solver daqp factorises the Hessian, which needs posture_weight + '
            f'regularisation >= {DAQP_MIN_WEIGHT:g}; use proxsuite for smaller weights',
        )


@dataclass(frozen=True)
class FaultPlanConfig:
    """``dynamics_qp``'s reaction to a failure (``uosc_ros.reactions``).

    An optimal-control plan (Crocoddyl box-FDDP over ``horizon``) from the state at the
    failure, tracked as the QP's posture task q̈₀ = q̈_k + k_p(q_k − q) + k_d(q̇_k − q̇);
    with ``select`` it is kept only if rollouts on the model predict an RMS hand error
    below ``gain`` × that of the QP alone. The plan's cost is
    Σ_k w_x‖x_ee − x*‖² + w_l B(q, q̇) + w_d‖q̇‖² + w_u‖Γ‖², B a quadratic barrier.
    """

    enabled: bool = True
    select: bool = True  # keep the plan only if the rollouts predict it helps
    gain: float = 0.8  # ... by this factor: predicted RMS(plan) < gain × RMS(QP alone)
    horizon: float = 1.5  # [s]
    dt: float = 0.01  # [s] step of the plan
    integrator: str = 'rk4'  # rk4 | rk3 | rk2 | euler (semi-implicit)
    iterations: int = 200  # box-FDDP iteration cap
    kp: float = 100.0  # [1/s²] tracking of the plan's posture
    kd: float = 20.0  # [1/s]
    weight: float = 1e-2  # posture weight of the QP while the plan is tracked
    task_weight: float = 1e4  # w_x [1/m²]
    limit_weight: float = 1e5  # w_l of the barrier
    damping_weight: float = 1e-4  # w_d [s²/rad²]
    torque_weight: float = 1e-7  # w_u [1/(N·m)²]
    position_margin: float = 0.02  # [rad] the barrier's margin on actuated joints
    speed_fraction: float = 0.95  # the barrier's |q̇| bound on actuated joints [× q̇_max]
    passive_speed: float = 1e3  # the barrier's |q̇| bound on failed joints [× q̇_max]
    passive_margin: float = 0.0  # [rad] the barrier's margin on failed joints (0: stops)

    def __post_init__(self) -> None:
        _require(
            self.horizon > 0.0 and 0.0 < self.dt <= self.horizon,
            'fault_plan: need 0 < fault_plan.dt <= fault_plan.horizon',
        )
        _require(
            self.integrator in INTEGRATORS,
            f'fault_plan.integrator must be one of {INTEGRATORS}, not {self.integrator!r}',
        )
        _require(self.iterations >= 1, 'fault_plan.iterations must be at least 1')
        _require(
            min(self.kp, self.kd, self.weight) >= 0.0, 'fault_plan.kp, kd and weight must be >= 0'
        )
        _require(0.0 < self.gain <= 1.0, 'fault_plan.gain must be in (0, 1]')
        weights = (self.task_weight, self.limit_weight, self.damping_weight, self.torque_weight)
        _require(min(weights) >= 0.0, 'fault_plan cost weights must be >= 0')
        _require(0.0 < self.speed_fraction <= 1.0, 'fault_plan.speed_fraction must be in (0, 1]')


@dataclass(frozen=True)
class SupervisorConfig:
    """Input checks, staleness, latching and ramps (``uosc_ros.supervision``)."""

    stale_ticks: int = 20  # expected ticks without a good joint state before safe mode
    tick_period: float = 1e-3  # [s] expected period of the joint states (1 kHz)
    torque_rate_limit: float = 1000.0  # [N·m/s] slope of every transition ramp
    qp_fail_ticks: int = 20  # consecutive QP fallbacks that latch safe mode
    stats_window: int = 2000  # ticks kept for the compute-time percentiles and the rate

    def __post_init__(self) -> None:
        _require(self.stale_ticks >= 1, 'supervisor.stale_ticks must be >= 1')
        _require(self.tick_period > 0.0, 'supervisor.tick_period must be > 0')
        _require(self.torque_rate_limit > 0.0, 'supervisor.torque_rate_limit must be > 0')
        _require(self.qp_fail_ticks >= 1, 'supervisor.qp_fail_ticks must be >= 1')
        _require(self.stats_window >= 2, 'supervisor.stats_window must be >= 2')


@dataclass(frozen=True)
class ReferenceConfig:
    """The task references an operator can ask for (``uosc_ros.references``)."""

    triangle_side: float = 0.1  # [m] Fig. 5 triangle
    triangle_duration: float = 3.0  # [s]

    def __post_init__(self) -> None:
        _require(self.triangle_side > 0.0, 'reference.triangle_side must be > 0')
        _require(self.triangle_duration > 0.0, 'reference.triangle_duration must be > 0')
