"""The parts of the controller's configuration, one frozen dataclass each.

Each part validates itself when it is built (``ConfigError`` on a bad value), so a
configuration that exists is a valid one. Every field is declared with
:func:`~uosc_ros.config.spec.spec`: its description, unit, range and whether it may change
at run time, for the nodes' parameter descriptors. ROS parameter names are ``<part>.<field>``
(``dynamics_qp.slack_weight``); see :mod:`uosc_ros.config.mapping`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from uosc_ros.config.choices import POSE_ROW_NAMES, FaultPlanKind, TaskSpace, row_indices
from uosc_ros.config.spec import spec
from uosc_ros.errors import ConfigError

INTEGRATORS = ('euler', 'rk2', 'rk3', 'rk4')
REACTION_KINDS = FaultPlanKind.values()  # ('plan', 'recovery')
DAQP_MIN_WEIGHT = 1e-9  # DAQP's Cholesky of the dynamics QP fails below this weight sum


def _require(condition: bool, message: str) -> None:
    if not condition:
        raise ConfigError(message)


def _three(name: str, value: tuple[float, ...]) -> None:
    _require(len(value) == 3, f'{name} must have 3 entries (x, y, z), got {len(value)}')


@dataclass(frozen=True)
class TaskConfig:
    """The hand task's rows and its orientation gains (:mod:`uosc_ros.task_space`).

    In ``pose`` the orientation rows' error is log₃(R_d Rᵀ) in the world frame and eq. 11
    reads ω̇* = k_p,o log₃(R_d Rᵀ) + k_v,o (ω_d − ω) + ω̇_d. The pose task runs while every
    joint is actuated; after a failure the position rows alone (position first: the
    orientation is left to the null space), so a fault reaction's goal is a position.
    """

    space: TaskSpace = spec(
        TaskSpace.POSITION,
        'hand task: position (3 rows, the paper) or pose (6 rows: position and orientation)',
        choices=TaskSpace.values(),
    )
    kp_orientation: float = spec(
        400.0, 'eq. 11 orientation gain (pose)', '1/s²', low=0.0, runtime=True
    )
    kv_orientation: float = spec(
        40.0, 'eq. 11 angular-velocity gain (pose)', '1/s', low=0.0, runtime=True
    )
    rows: tuple[str, ...] = spec(
        (),
        'the pose rows the task controls (pose; a mask, as TSID sets one): a subset of x y z rx '
        'ry rz, rotations about the world axes; empty: all six',
        names=True,
    )

    def __post_init__(self) -> None:
        object.__setattr__(self, 'space', TaskSpace.parse(self.space, 'task.space'))
        object.__setattr__(self, 'rows', tuple(self.rows))
        _require(
            min(self.kp_orientation, self.kv_orientation) >= 0.0,
            'task.kp_orientation and kv_orientation must be >= 0',
        )
        unknown = [r for r in self.rows if r not in POSE_ROW_NAMES]
        _require(not unknown, f'task.rows: unknown rows {unknown}; the rows are '
                              f'{" ".join(POSE_ROW_NAMES)}')  # fmt: skip
        _require(len(set(self.rows)) == len(self.rows), f'task.rows repeats a row: {self.rows}')
        _require(not self.rows or self.space is TaskSpace.POSE,
                 'task.rows selects rows of the pose task: set task.space to pose')  # fmt: skip

    @property
    def indices(self) -> tuple[int, ...]:
        """The task's rows while every joint is actuated, as indices into x y z rx ry rz."""
        if not self.rows:
            return row_indices(self.space.rows)
        return row_indices(tuple(POSE_ROW_NAMES.index(r) for r in self.rows))

    @property
    def masked(self) -> bool:
        """Some pose row is left out of the task (``rows`` is a strict subset)."""
        return len(self.indices) < self.space.rows


@dataclass(frozen=True)
class OscConfig:
    """Gains of eq. 11 and of the null-space task (``uosc_ros.osc``).

    ``kvj`` and ``kpj`` are acceleration-level (q̈₀ = k_pj(q_posture − q) − k_vj q̇, the
    package's reading of section 3.2.3). An empty ``posture`` means the posture at start.
    """

    kp: float = spec(400.0, 'eq. 11 position gain (paper: 400)', '1/s²', low=0.0, runtime=True)
    kv: float = spec(40.0, 'eq. 11 velocity gain (paper: 40)', '1/s', low=0.0, runtime=True)
    kvj: float = spec(40.0, 'null-space joint damping (paper: 40)', '1/s', low=0.0, runtime=True)
    kpj: float = spec(
        0.0, 'null-space posture stiffness (paper: none)', '1/s²', low=0.0, runtime=True
    )
    posture: tuple[float, ...] = spec((), 'null-space posture; empty: the posture at start', 'rad')
    rcond: float = spec(
        1e-6,
        'eigenvalue ratio below which the n×n inverses are damped',
        low=0.0,
        high=1.0,
        open_low=True,
        open_high=True,
    )

    def __post_init__(self) -> None:
        _require(min(self.kp, self.kv, self.kvj, self.kpj) >= 0.0, 'osc gains must be >= 0')
        _require(0.0 < self.rcond < 1.0, 'osc.rcond must be in (0, 1)')


@dataclass(frozen=True)
class TaskQpConfig:
    """The paper's task optimisation, eq. 26–31 (``uosc_ros.task_qp``)."""

    solver: str = spec('proxsuite', 'QP solver: proxsuite, daqp, or any qpsolvers name')
    h_a: tuple[float, ...] = spec(
        (1.0, 100.0, 100.0),
        'eq. 28 diag(H_a), x y z (paper Fig. 5)',
        low=0.0,
        open_low=True,
        runtime=True,
    )
    h_u: tuple[float, ...] = spec(
        (1.0, 100.0, 100.0), 'eq. 28 diag(H_u), x y z', low=0.0, open_low=True, runtime=True
    )
    x_dd_lower: tuple[float, ...] = spec(
        (-100.0, -100.0, -100.0), 'eq. 31 lower bound of ẍ′, x y z', 'm/s²', runtime=True
    )
    x_dd_upper: tuple[float, ...] = spec(
        (100.0, 100.0, 100.0), 'eq. 31 upper bound of ẍ′, x y z', 'm/s²', runtime=True
    )
    h_orientation: tuple[float, ...] = spec(
        (1.0, 1.0, 1.0),
        'eq. 28 diag(H_a) = diag(H_u) of the orientation rows (pose), about x y z',
        low=0.0,
        open_low=True,
        runtime=True,
    )
    angular_bound: float = spec(
        100.0, 'eq. 31 bound |ω̇′| of the orientation rows (pose)', 'rad/s²', low=0.0,
        open_low=True, runtime=True,
    )  # fmt: skip

    def __post_init__(self) -> None:
        for name in ('h_a', 'h_u', 'x_dd_lower', 'x_dd_upper', 'h_orientation'):
            _three(f'task_qp.{name}', getattr(self, name))
        _require(min(*self.h_a, *self.h_u) > 0.0, 'task_qp.h_a and h_u must be positive')
        _require(min(self.h_orientation) > 0.0, 'task_qp.h_orientation must be positive')
        _require(self.angular_bound > 0.0, 'task_qp.angular_bound must be positive')
        _require(
            all(lo <= hi for lo, hi in zip(self.x_dd_lower, self.x_dd_upper, strict=True)),
            'task_qp.x_dd_lower must not exceed x_dd_upper',
        )

    def weights(self, rows: int | tuple[int, ...]) -> tuple[np.ndarray, np.ndarray]:
        """diag(H_a), diag(H_u) of a task's rows (3: position; 6: and orientation; or the
        pose rows selected, :func:`~uosc_ros.config.choices.row_indices`)."""
        idx = list(row_indices(rows))
        h_o = tuple(self.h_orientation)
        h_a, h_u = np.array(tuple(self.h_a) + h_o), np.array(tuple(self.h_u) + h_o)
        return h_a[idx].astype(float), h_u[idx].astype(float)

    def box(self, rows: int | tuple[int, ...]) -> tuple[np.ndarray, np.ndarray]:
        """The bounds of eq. 31 on ẍ′ of a task's rows [m/s², then rad/s²]."""
        idx = list(row_indices(rows))
        bound = (self.angular_bound,) * 3
        lower = np.array(tuple(self.x_dd_lower) + tuple(-b for b in bound), dtype=float)
        upper = np.array(tuple(self.x_dd_upper) + bound, dtype=float)
        return lower[idx], upper[idx]


@dataclass(frozen=True)
class DynamicsQpConfig:
    """The limit-aware QP over q̈ (``uosc_ros.dynamics_qp``), beyond the paper."""

    solver: str = spec(
        'daqp', 'QP solver: daqp (proxsuite when not installed), proxsuite, or a qpsolvers name'
    )
    task_weight: tuple[float, ...] = spec(
        (100.0, 100.0, 100.0), 'diag(H) of the hand task, x y z', low=0.0, open_low=True,
        runtime=True,
    )  # fmt: skip
    orientation_weight: tuple[float, ...] = spec(
        (10.0, 10.0, 10.0), 'diag(H) of the orientation rows (pose), about x y z', low=0.0,
        open_low=True, runtime=True,
    )  # fmt: skip
    limit_horizon: float = spec(
        0.05, 'look-ahead of the position rows', 's', low=0.0, open_low=True
    )
    velocity_horizon: float = spec(
        0.01, 'look-ahead of the velocity rows', 's', low=0.0, open_low=True
    )
    braking_acceleration: float = spec(
        30.0, 'deceleration the braking bound assumes', 'rad/s²', low=0.0, open_low=True
    )
    slack_weight: float = spec(
        1e6, 'weight of the limit slacks of actuated joints', low=0.0, open_low=True
    )
    passive_limit_weight: float = spec(
        1.0, "slack weight of a failed joint's position rows", low=0.0, open_low=True
    )
    passive_speed_weight: float = spec(
        1e3, "slack weight of a failed joint's speed cap", low=0.0, open_low=True
    )
    passive_speed_fraction: float = spec(
        0.8, 'β of the speed cap (0: the URDF velocity limit)', low=0.0, high=1.0
    )
    regularisation: float = spec(1e-6, 'weight on ‖q̈‖²', low=0.0)
    posture_weight: float = spec(1e-4, 'weight of the null-space (posture/damping) task', low=0.0)

    def __post_init__(self) -> None:
        _three('dynamics_qp.task_weight', self.task_weight)
        _three('dynamics_qp.orientation_weight', self.orientation_weight)
        _require(min(self.task_weight) > 0.0, 'dynamics_qp.task_weight must be positive')
        _require(
            min(self.orientation_weight) > 0.0, 'dynamics_qp.orientation_weight must be positive'
        )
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

    def weights(self, rows: int | tuple[int, ...]) -> np.ndarray:
        """diag(H) of a task's rows (3: position; 6: and orientation; or the pose rows
        selected, :func:`~uosc_ros.config.choices.row_indices`)."""
        h = np.array(tuple(self.task_weight) + tuple(self.orientation_weight), dtype=float)
        return h[list(row_indices(rows))]


@dataclass(frozen=True)
class FaultPlanConfig:
    """``dynamics_qp``'s reaction to a failure (``uosc_ros.reactions``).

    An optimal-control plan (Crocoddyl box-FDDP over ``horizon``) from the state at the
    failure, tracked as the QP's posture task q̈₀ = q̈_k + k_p(q_k − q) + k_d(q̇_k − q̇);
    with ``select`` it is kept only if rollouts on the model predict an RMS hand error
    below ``gain`` × that of the QP alone. The plan's cost is
    Σ_k w_x‖x_ee − x*‖² + w_l B(q, q̇) + w_d‖q̇‖² + w_u‖Γ‖², B a quadratic barrier.

    ``kind: recovery`` reacts instead with a plan to a reachable static equilibrium
    (``uosc_ros.reactions.receding``: equilibrium search, box-FDDP over
    ``recovery_horizon`` with the equilibrium as terminal state), re-planned from the
    measured state every ``replan_period`` and tracked through its feedback gains
    (``uosc_ros.core.plan_tracking``); the weights and margins of that plan are its own
    (``RecoveryPlanSettings``), not the fields above.
    """

    enabled: bool = spec(True, 'dynamics_qp reacts to a failure with a plan')
    precompute: tuple[str, ...] = spec(
        (), 'the joints whose failure is planned ahead while the arm rests; empty: every '
        'joint (a failure of another joint is planned when it happens)', names=True,
    )  # fmt: skip
    kind: FaultPlanKind = spec(
        FaultPlanKind.RECOVERY, 'recovery: a plan to a reachable equilibrium, re-planned; '
        'plan: one plan at the failure; either kept if rollouts predict it helps',
        choices=REACTION_KINDS,
    )  # fmt: skip
    recovery_horizon: float = spec(2.0, "the recovery plan's horizon", 's', low=0.0, open_low=True)
    replan_period: float = spec(
        0.1, 'time between two re-plans of a recovery', 's', low=0.0, open_low=True
    )
    replan_iterations: int = spec(3, 'box-FDDP iterations of a re-plan', low=1)
    unreachable_error: float = spec(
        0.05, 'e* above which a recovery goes to the nearest equilibrium instead', 'm',
        low=0.0, open_low=True,
    )  # fmt: skip
    select: bool = spec(True, 'keep the plan only if the rollouts predict it helps')
    gain: float = spec(
        0.8, 'keep the plan if predicted RMS(plan) < gain × RMS(QP alone)', low=0.0, high=1.0,
        open_low=True,
    )  # fmt: skip
    horizon: float = spec(1.5, "the plan's horizon", 's', low=0.0, open_low=True)
    dt: float = spec(0.01, 'step of the plan (at most the horizon)', 's', low=0.0, open_low=True)
    integrator: str = spec(
        'rk4', "the plan's integrator (euler: semi-implicit)", choices=INTEGRATORS
    )
    iterations: int = spec(200, 'box-FDDP iteration cap', low=1)
    kp: float = spec(100.0, "tracking stiffness of the plan's posture", '1/s²', low=0.0)
    kd: float = spec(20.0, "tracking damping of the plan's posture", '1/s', low=0.0)
    weight: float = spec(1e-2, 'posture weight of the QP while the plan is tracked', low=0.0)
    task_weight: float = spec(1e4, "w_x, the plan's hand-error weight", '1/m²', low=0.0)
    limit_weight: float = spec(1e5, "w_l, the plan's joint-limit barrier weight", low=0.0)
    damping_weight: float = spec(1e-4, "w_d, the plan's joint-velocity weight", 's²/rad²', low=0.0)
    torque_weight: float = spec(1e-7, "w_u, the plan's torque weight", '1/(N·m)²', low=0.0)
    position_margin: float = spec(0.02, "the barrier's margin on actuated joints", 'rad')
    speed_fraction: float = spec(
        0.95, "the barrier's |q̇| bound on actuated joints, × q̇_max", low=0.0, high=1.0,
        open_low=True,
    )  # fmt: skip
    passive_speed: float = spec(1e3, "the barrier's |q̇| bound on failed joints, × q̇_max")
    passive_margin: float = spec(
        0.0, "the barrier's margin on failed joints (0: their stops)", 'rad'
    )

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
        # Parsed here, once, from the string of a file or a parameter.
        object.__setattr__(self, 'kind', FaultPlanKind.parse(self.kind, 'fault_plan.kind'))
        _require(
            min(self.recovery_horizon, self.replan_period, self.unreachable_error) > 0.0,
            'fault_plan.recovery_horizon, replan_period and unreachable_error must be > 0',
        )
        _require(self.replan_iterations >= 1, 'fault_plan.replan_iterations must be at least 1')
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

    stale_ticks: int = spec(
        20, 'expected ticks without a good joint state before safe mode', low=1
    )
    tick_period: float = spec(
        1e-3, 'expected period of the joint states (1 kHz)', 's', low=0.0, open_low=True
    )
    torque_rate_limit: float = spec(
        1000.0, 'slope of every transition ramp', 'N·m/s', low=0.0, open_low=True
    )
    qp_fail_ticks: int = spec(20, 'consecutive QP fallbacks that latch safe mode', low=1)
    stats_window: int = spec(
        2000, 'ticks kept for the compute-time percentiles and the rate', low=2
    )

    def __post_init__(self) -> None:
        _require(self.stale_ticks >= 1, 'supervisor.stale_ticks must be >= 1')
        _require(self.tick_period > 0.0, 'supervisor.tick_period must be > 0')
        _require(self.torque_rate_limit > 0.0, 'supervisor.torque_rate_limit must be > 0')
        _require(self.qp_fail_ticks >= 1, 'supervisor.qp_fail_ticks must be >= 1')
        _require(self.stats_window >= 2, 'supervisor.stats_window must be >= 2')


@dataclass(frozen=True)
class ReferenceConfig:
    """The task references an operator can ask for (``uosc_ros.references``)."""

    triangle_side: float = spec(
        0.1, 'side of the Fig. 5 triangle (~/start_triangle)', 'm', low=0.0, open_low=True
    )
    triangle_duration: float = spec(
        3.0, 'duration of the Fig. 5 triangle', 's', low=0.0, open_low=True
    )

    def __post_init__(self) -> None:
        _require(self.triangle_side > 0.0, 'reference.triangle_side must be > 0')
        _require(self.triangle_duration > 0.0, 'reference.triangle_duration must be > 0')
