"""Configuration of the controller: nested frozen dataclasses, built from YAML or ROS parameters.

``ControllerConfig`` holds the arm, the mode and the torque limits, and one part per layer
(``task``, ``osc``, ``task_qp``, ``dynamics_qp``, ``fault_plan``, ``supervisor``, ``reference``,
``detection``), each
validating itself. ROS parameter names are the dotted paths (``dynamics_qp.slack_weight``).
"""

from uosc_ros.config.choices import (
    Choice,
    ClockMode,
    ExecutorKind,
    FaultPlanKind,
    FaultSource,
    Mode,
    TaskSpace,
    TextEnum,
)
from uosc_ros.config.controller import COMAN_JOINTS, MODES, ControllerConfig
from uosc_ros.config.detection import FAULT_SOURCES, DetectionConfig
from uosc_ros.config.mapping import (
    LEGACY_KEYS,
    NODE_GROUP,
    NODE_NAME,
    controller_config_from_mapping,
    flatten,
    load_controller_config,
    read_ros_parameters,
)
from uosc_ros.config.parts import (
    DynamicsQpConfig,
    FaultPlanConfig,
    OscConfig,
    ReferenceConfig,
    SupervisorConfig,
    TaskConfig,
    TaskQpConfig,
)

__all__ = [
    'COMAN_JOINTS',
    'FAULT_SOURCES',
    'LEGACY_KEYS',
    'MODES',
    'NODE_GROUP',
    'NODE_NAME',
    'Choice',
    'ClockMode',
    'ControllerConfig',
    'DetectionConfig',
    'DynamicsQpConfig',
    'ExecutorKind',
    'FaultPlanConfig',
    'FaultPlanKind',
    'FaultSource',
    'Mode',
    'OscConfig',
    'ReferenceConfig',
    'SupervisorConfig',
    'TaskConfig',
    'TaskQpConfig',
    'TaskSpace',
    'TextEnum',
    'controller_config_from_mapping',
    'flatten',
    'load_controller_config',
    'read_ros_parameters',
]
