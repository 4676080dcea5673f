"""The emulator node's ROS parameters: the emulated arm's (flat names, see
:func:`uosc_ros.emulator.config.emulator_parameter_defaults`) and the node's own
(``clock_mode``, ``announce_faults``, ``node.*``). Every one is described from its field
spec and read-only: the arm is built once, at start."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

from rclpy.node import Node

from uosc_ros.config import ClockMode, ExecutorKind, read_ros_parameters
from uosc_ros.config.mapping import build, dotted
from uosc_ros.config.spec import FieldSpec, field_specs, spec
from uosc_ros.emulator.config import (
    NODE_NAME,
    EmulatorConfig,
    emulator_config_from_mapping,
    emulator_parameter_defaults,
    emulator_parameter_specs,
)
from uosc_ros.errors import ConfigError
from uosc_ros.nodes.parameters import declare_described
from uosc_ros.nodes.realtime import DEFAULT_PRIORITY
from uosc_ros.nodes.ros_util import EXECUTORS
from uosc_ros.resources import config_path

CLOCK_MODES = ClockMode.values()  # ('realtime', 'lockstep')
GROUP = 'node'


@dataclass(frozen=True)
class EmulatorNodeSettings:
    """The node's own settings: ``clock_mode`` and ``node.<field>``."""

    executor: ExecutorKind = spec(
        ExecutorKind.EVENTS, 'the executor that spins the node', choices=EXECUTORS
    )
    idle_publish_period: float = spec(
        0.1, 'lockstep: republish joint_states while no command arrives', 's', low=0.0,
        open_low=True,
    )  # fmt: skip
    fault_mask_period: float = spec(
        0.1, 'fault_mask is published on every change and at this period', 's', low=0.0,
        open_low=True,
    )  # fmt: skip
    diagnostics_period: float = spec(0.5, 'period of /diagnostics', 's', low=0.0, open_low=True)
    realtime_priority: int = spec(
        DEFAULT_PRIORITY,
        'realtime mode: SCHED_FIFO priority of the physics thread (the executor and the DDS '
        'receive threads one less; what is granted is logged); 0: normal scheduling',
        low=0,
        high=99,
    )
    realtime_cpu: int = spec(-1, 'CPU of the physics, executor and DDS threads; -1: any', low=-1)
    hardware_id: str = spec('', 'hardware_id of /diagnostics; empty: the URDF robot name')

    def __post_init__(self) -> None:
        object.__setattr__(self, 'executor', ExecutorKind.parse(self.executor, 'node.executor'))
        periods = (self.idle_publish_period, self.fault_mask_period, self.diagnostics_period)
        if min(periods) <= 0.0:
            raise ConfigError('node.*_period must be > 0')


CLOCK_MODE = FieldSpec(
    'realtime: physics at 1/dt on the wall clock; lockstep: one step per command',
    choices=CLOCK_MODES,
)


ANNOUNCE_FAULTS = FieldSpec(
    'publish failed joints on fault_mask (true), or fail them silently as a drive that does '
    'not report (false: fault_mask stays all zero)'
)


def parameter_specs() -> dict[str, FieldSpec]:
    """Every parameter's spec (all read-only)."""
    specs = {
        'clock_mode': CLOCK_MODE,
        'announce_faults': ANNOUNCE_FAULTS,
        **field_specs(EmulatorNodeSettings, GROUP + '.'),
        **emulator_parameter_specs(),
    }
    return {name: dataclasses.replace(s, runtime=False) for name, s in specs.items()}


def parameter_defaults() -> dict[str, Any]:
    """Defaults: the backend's and the node's, overridden by the packaged
    config/emulator.yaml when it is there."""
    own = {f'{GROUP}.{f.name}': f.default for f in dataclasses.fields(EmulatorNodeSettings)}
    defaults = {
        'clock_mode': ClockMode.REALTIME.value,
        'announce_faults': True,
        **own,
        **emulator_parameter_defaults(),
    }
    try:
        from_file = dotted(read_ros_parameters(config_path('emulator.yaml'), NODE_NAME))
    except (FileNotFoundError, ConfigError):
        return defaults
    defaults.update({k: v for k, v in from_file.items() if k in defaults})
    return defaults


def declare_emulator_parameters(
    node: Node,
) -> tuple[EmulatorConfig, EmulatorNodeSettings, ClockMode, bool]:
    """Declare every parameter (described, read-only); the arm's configuration, the node's
    settings, the clock mode and whether failures are announced on ``fault_mask``.

    :raises ConfigError: an invalid value.
    """
    params = declare_described(node, parameter_defaults(), parameter_specs())
    clock_mode = ClockMode.parse(params.pop('clock_mode'), 'clock_mode')
    announce = params.pop('announce_faults')
    if not isinstance(announce, bool):
        raise ConfigError(f'announce_faults must be true or false, not {announce!r}')
    prefix = GROUP + '.'
    own = {k[len(prefix) :]: params.pop(k) for k in list(params) if k.startswith(prefix)}
    settings = build(EmulatorNodeSettings, own, GROUP)
    return emulator_config_from_mapping(params), settings, clock_mode, announce
