"""Configuration: YAML → flat parameters → frozen dataclasses → core.

The controller's YAML (``config/controller.yaml``) is a ROS 2 parameter file keyed by node
name; :func:`load_controller_config` reads the same file outside ROS, and the node
declares exactly the fields of :class:`ControllerConfig` as parameters.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import yaml

from uosc_ros.errors import ConfigError
from uosc_ros.resources import config_path, urdf_path

Mode = Literal['gravity', 'osc', 'qp', 'dynamics_qp']
MODES: tuple[str, ...] = ('gravity', 'osc', 'qp', 'dynamics_qp')

COMAN_JOINTS: tuple[str, ...] = (
    'RShSag',
    'RShLat',
    'RShYaw',
    'RElbj',
    'RForearmPlate',
    'RWrj1',
    'RWrj2',
)


@dataclass(frozen=True)
class ControllerConfig:
    """Every setting of the controller core; the node's parameters have these names.

    Gains follow eq. 11 and the package's null-space convention (see ``uosc_ros.osc``):
    ``kp`` [1/s²], ``kv`` [1/s], ``kvj`` [1/s] joint damping and ``kpj`` [1/s²] posture
    stiffness, both acceleration-level. Empty ``posture`` means "the posture at start".
    """

    urdf: str = ''  # empty: the packaged COMAN+ right arm
    joints: tuple[str, ...] = COMAN_JOINTS
    ee_frame: str = 'RBall'
    mode: str = 'osc'
    kp: float = 400.0
    kv: float = 40.0
    kvj: float = 40.0
    kpj: float = 0.0
    posture: tuple[float, ...] = ()
    rcond: float = 1e-6
    # QP task optimisation (eq. 28–31) and the dynamics QP share the solver settings.
    qp_solver: str = 'proxsuite'  # the task QP of eq. 28–31
    h_a: tuple[float, ...] = (1.0, 100.0, 100.0)
    h_u: tuple[float, ...] = (1.0, 100.0, 100.0)
    x_dd_lower: tuple[float, ...] = (-100.0, -100.0, -100.0)  # [m/s²] eq. 31
    x_dd_upper: tuple[float, ...] = (100.0, 100.0, 100.0)
    torque_lower: tuple[float, ...] = ()  # empty: −effort limit of the URDF
    torque_upper: tuple[float, ...] = ()  # empty: +effort limit of the URDF
    # dynamics_qp (beyond the paper): horizon of the joint-limit bounds and weights.
    dynamics_qp_solver: str = 'daqp'  # the dynamics QP: same backends, default DAQP
    limit_horizon: float = 0.05  # [s] of the position rows
    velocity_horizon: float = 0.01  # [s] of the velocity rows
    braking_acceleration: float = 30.0  # [rad/s²] deceleration the joint-limit bound assumes
    slack_weight: float = 1e6
    passive_limit_weight: float = 1.0  # slack weight of an un-actuated joint's position rows
    passive_speed_weight: float = 1e3  # slack weight of its speed cap (velocity rows)
    passive_speed_fraction: float = 0.8  # β of the speed cap (0: the URDF velocity limit)
    regularisation: float = 1e-6
    posture_weight: float = 1e-4
    # dynamics_qp's fault plan (uosc_ros.fault_plan): solved once when a joint fails, then
    # tracked as the QP's posture task q̈₀ = q̈_k + k_p(q_k − q) + k_d(q̇_k − q̇).
    fault_plan: bool = True
    fault_plan_select: bool = True  # keep the plan only if a model rollout predicts it helps
    fault_plan_gain: float = 0.8  # ... by this factor: predicted RMS(plan) < gain × RMS(QP)
    fault_plan_horizon: float = 1.5  # [s]
    fault_plan_dt: float = 0.01  # [s]
    fault_plan_integrator: str = 'rk4'  # rk4 | rk3 | rk2 | euler (semi-implicit)
    fault_plan_iterations: int = 200
    fault_plan_kp: float = 100.0  # [1/s²]
    fault_plan_kd: float = 20.0  # [1/s]
    fault_plan_weight: float = 1e-2  # posture weight of the QP while a plan is tracked
    extra: Mapping[str, Any] = field(default_factory=dict)

    def resolved_urdf(self) -> Path:
        """The URDF path, the packaged one when ``urdf`` is empty."""
        return Path(self.urdf) if self.urdf else urdf_path()

    def validate(self) -> ControllerConfig:
        """Raise ``ConfigError`` on an invalid combination; return self."""
        if self.mode not in MODES:
            raise ConfigError(f'mode must be one of {MODES}, got {self.mode!r}')
        for name in ('h_a', 'h_u', 'x_dd_lower', 'x_dd_upper'):
            if len(getattr(self, name)) != 3:
                raise ConfigError(f'{name} must have 3 entries (x, y, z)')
        if any(w <= 0.0 for w in self.h_a + self.h_u):
            raise ConfigError('QP weights h_a, h_u must be positive')
        if any(lo > hi for lo, hi in zip(self.x_dd_lower, self.x_dd_upper, strict=True)):
            raise ConfigError('x_dd_lower must not exceed x_dd_upper')
        for name in ('torque_lower', 'torque_upper'):
            value = getattr(self, name)
            if value and len(value) != len(self.joints):
                raise ConfigError(f'{name} must be empty or have {len(self.joints)} entries')
        if self.posture and len(self.posture) != len(self.joints):
            raise ConfigError(f'posture must be empty or have {len(self.joints)} entries')
        if min(self.kp, self.kv, self.kvj, self.kpj) < 0.0:
            raise ConfigError('gains must be non-negative')
        if min(self.fault_plan_kp, self.fault_plan_kd, self.fault_plan_weight) < 0.0:
            raise ConfigError('fault_plan_kp, fault_plan_kd and fault_plan_weight must be >= 0')
        if not 0.0 < self.fault_plan_gain <= 1.0:
            raise ConfigError('fault_plan_gain must be in (0, 1]')
        return self


def _coerce(cls_field: dataclasses.Field[Any], value: Any) -> Any:
    default = cls_field.default
    if isinstance(default, tuple):
        return tuple(value)
    if isinstance(default, float):
        return float(value)
    if isinstance(default, str):
        return str(value)
    return value


def controller_config_from_mapping(params: Mapping[str, Any]) -> ControllerConfig:
    """Build a ``ControllerConfig`` from flat parameters; unknown keys are an error."""
    fields = {f.name: f for f in dataclasses.fields(ControllerConfig) if f.name != 'extra'}
    unknown = sorted(set(params) - set(fields))
    if unknown:
        raise ConfigError(f'unknown controller parameters {unknown}; known: {sorted(fields)}')
    kwargs = {k: _coerce(fields[k], v) for k, v in params.items()}
    return ControllerConfig(**kwargs).validate()


def read_ros_parameters(path: str | Path, node_name: str) -> dict[str, Any]:
    """Read the ``ros__parameters`` of ``node_name`` (or ``/**``) from a parameter file."""
    data = yaml.safe_load(Path(path).read_text()) or {}
    for key in (node_name, '/' + node_name, '/**'):
        if key in data:
            params = data[key].get('ros__parameters', {})
            return dict(params)
    raise ConfigError(f'{path} has no parameters for node {node_name!r}')


def load_controller_config(path: str | Path | None = None, **overrides: Any) -> ControllerConfig:
    """Load ``config/controller.yaml`` (or ``path``) and apply keyword overrides."""
    params = read_ros_parameters(path or config_path('controller.yaml'), 'uosc_controller')
    params = {k: v for k, v in params.items() if k in _CORE_KEYS}
    params.update(overrides)
    return controller_config_from_mapping(params)


_CORE_KEYS = {f.name for f in dataclasses.fields(ControllerConfig)} - {'extra'}
