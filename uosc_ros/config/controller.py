"""The controller's whole configuration: the arm, the mode, the torque limits, and its parts."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

from uosc_ros.config.choices import FaultSource, Mode, TaskSpace
from uosc_ros.config.detection import FAULT_SOURCES, DetectionConfig
from uosc_ros.config.parts import (
    DynamicsQpConfig,
    FaultPlanConfig,
    OscConfig,
    ReferenceConfig,
    SupervisorConfig,
    TaskConfig,
    TaskQpConfig,
)
from uosc_ros.config.spec import spec
from uosc_ros.errors import ConfigError
from uosc_ros.resources import urdf_path

MODES: tuple[str, ...] = Mode.values()  # ('gravity', 'osc', 'qp', 'dynamics_qp')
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
    """Every setting of the controller: YAML → (ROS parameters) → this → the core.

    Modes: ``gravity`` (Γ = Sᵀ S̄ᵀ(b̂ + ĝ), Fig. 2), ``osc`` (eq. 16), ``qp`` (eq. 28–31),
    ``dynamics_qp`` (beyond the paper). Empty torque limits mean the URDF's effort limits.
    """

    urdf: str = spec('', 'URDF file; empty: the packaged COMAN+ right arm')
    joints: tuple[str, ...] = spec(
        COMAN_JOINTS, 'the controlled joints, in the order of arrays', names=True
    )
    ee_frame: str = spec('RBall', 'the hand frame of the 3-D position task')
    mode: Mode = spec(Mode.DYNAMICS_QP, 'control law', choices=MODES, runtime=True)
    torque_lower: tuple[float, ...] = spec(
        (), 'lower torque limit per joint; empty: −effort limit of the URDF', 'N·m', high=0.0,
        runtime=True,
    )  # fmt: skip
    torque_upper: tuple[float, ...] = spec(
        (), 'upper torque limit per joint; empty: +effort limit of the URDF', 'N·m', low=0.0,
        runtime=True,
    )  # fmt: skip
    fault_source: FaultSource = spec(
        FaultSource.BOTH,
        'where failed joints come from: the fault_mask topic, the momentum observer, or both '
        '(the union)',
        choices=FAULT_SOURCES,
    )
    task: TaskConfig = field(default_factory=TaskConfig)
    osc: OscConfig = field(default_factory=OscConfig)
    task_qp: TaskQpConfig = field(default_factory=TaskQpConfig)
    dynamics_qp: DynamicsQpConfig = field(default_factory=DynamicsQpConfig)
    fault_plan: FaultPlanConfig = field(default_factory=FaultPlanConfig)
    supervisor: SupervisorConfig = field(default_factory=SupervisorConfig)
    reference: ReferenceConfig = field(default_factory=ReferenceConfig)
    detection: DetectionConfig = field(default_factory=DetectionConfig)

    def __post_init__(self) -> None:
        # The choices arrive as the strings of a file or a parameter: parsed here, once.
        object.__setattr__(self, 'mode', Mode.parse(self.mode, 'mode'))
        if not self.joints or len(set(self.joints)) != len(self.joints):
            raise ConfigError(f'joints must be non-empty and unique, got {list(self.joints)}')
        k = len(self.joints)
        for name in ('torque_lower', 'torque_upper'):
            value = getattr(self, name)
            if value and len(value) != k:
                raise ConfigError(f'{name} must be empty or have {k} entries')
        if self.torque_lower and max(self.torque_lower) > 0.0:
            raise ConfigError('torque_lower must be <= 0 (a failed joint gets 0 N·m)')
        if self.torque_upper and min(self.torque_upper) < 0.0:
            raise ConfigError('torque_upper must be >= 0 (a failed joint gets 0 N·m)')
        source = FaultSource.parse(self.fault_source, 'fault_source')
        object.__setattr__(self, 'fault_source', source)
        self.detection.check_period(self.supervisor.tick_period)
        if len(self.detection.threshold_floor) not in (1, k):
            raise ConfigError(f'detection.threshold_floor must have 1 or {k} entries')
        unknown = set(self.fault_plan.precompute) - set(self.joints)
        if unknown:
            raise ConfigError(f'fault_plan.precompute names unknown joints {sorted(unknown)}')
        if self.osc.posture and len(self.osc.posture) != k:
            raise ConfigError(f'osc.posture must be empty or have {k} entries')

    def position_task(self) -> ControllerConfig:
        """This configuration with ``task.space: position``: what the core runs while a
        joint has failed whatever the space (:mod:`uosc_ros.task_space`), so what the fault
        reactions' rollouts run."""
        if self.task.space is TaskSpace.POSITION:
            return self
        return replace(self, task=replace(self.task, space=TaskSpace.POSITION, rows=()))

    def resolved_urdf(self) -> Path:
        """The URDF path, the packaged one when ``urdf`` is empty."""
        return Path(self.urdf) if self.urdf else urdf_path()
