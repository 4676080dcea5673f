"""The controller node's ROS parameters: the core's configuration under dotted names, and
the node's own settings (``node.*``), each declared with the descriptor its field spec
gives (:mod:`uosc_ros.nodes.parameters`)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from rclpy.node import Node

from uosc_ros.config import (
    NODE_GROUP,
    ControllerConfig,
    ExecutorKind,
    controller_config_from_mapping,
    flatten,
)
from uosc_ros.config.mapping import LEGACY_KEYS, build
from uosc_ros.config.spec import FieldSpec, field_specs, spec
from uosc_ros.errors import ConfigError
from uosc_ros.nodes.parameters import declare_described
from uosc_ros.nodes.realtime import DEFAULT_PRIORITY
from uosc_ros.nodes.ros_util import EXECUTORS

MIN_MARKER_PERIOD = 1.0 / 30.0  # [s] the live view at most at 30 Hz, off the 1 kHz path
ROS_OWN = ('use_sim_time', 'qos_overrides.', 'start_type_description_service')


@dataclass(frozen=True)
class NodeSettings:
    """The node's own settings (parameters ``node.<field>``)."""

    # events: rclpy's EventsExecutor, spun by spin_once, about half the CPU per tick of the
    # Python one (uosc_ros.nodes.ros_util.spin_executor)
    executor: ExecutorKind = spec(
        ExecutorKind.EVENTS, 'the executor that spins the node', choices=EXECUTORS
    )
    staleness_period: float = spec(
        0.01, 'staleness poll (and safe-command) period', 's', low=0.0, open_low=True
    )
    diagnostics_period: float = spec(0.5, 'period of /diagnostics', 's', low=0.0, open_low=True)
    publish_terms_every: int = spec(
        1,
        'publish each optional topic (eq. 25 terms, hand position, pose and reference, QP '
        'cost) every n-th tick, the topics spread over those n ticks',
        low=1,
    )
    residual_every: int = spec(
        10, 'publish ~/momentum_residual every n-th tick (only while it has subscribers)', low=1
    )
    detected_mask_period: float = spec(
        0.1, '~/detected_fault_mask is published on every change and at this period', 's',
        low=0.0, open_low=True,
    )  # fmt: skip
    realtime_priority: int = spec(
        DEFAULT_PRIORITY,
        'SCHED_FIFO priority of the thread that answers the joint states (the DDS receive '
        'threads one less); 0: normal scheduling',
        low=0,
        high=99,
    )
    realtime_cpu: int = spec(-1, 'CPU of that thread; -1: any', low=-1)
    marker_period: float = spec(
        MIN_MARKER_PERIOD, 'period of ~/markers (built only while subscribed; ≤ 30 Hz)', 's',
        low=MIN_MARKER_PERIOD,
    )  # fmt: skip
    hardware_id: str = spec('', 'hardware_id of /diagnostics; empty: the URDF robot name')

    def __post_init__(self) -> None:
        object.__setattr__(self, 'executor', ExecutorKind.parse(self.executor, 'node.executor'))
        if not (self.staleness_period > 0.0 and self.diagnostics_period > 0.0):
            raise ConfigError('node.staleness_period and node.diagnostics_period must be > 0')
        if not self.marker_period >= MIN_MARKER_PERIOD * (1.0 - 1e-9):
            raise ConfigError(f'node.marker_period must be >= {MIN_MARKER_PERIOD:.4f} s (30 Hz)')
        if self.publish_terms_every < 1:
            raise ConfigError('node.publish_terms_every must be >= 1')
        if self.residual_every < 1:
            raise ConfigError('node.residual_every must be >= 1')
        if not self.detected_mask_period > 0.0:
            raise ConfigError('node.detected_mask_period must be > 0')
        if not 0 <= self.realtime_priority <= 99:
            raise ConfigError('node.realtime_priority must be in 0..99 (0: normal scheduling)')
        if self.realtime_cpu < -1:
            raise ConfigError('node.realtime_cpu must be -1 (any) or a CPU number')


def parameter_defaults() -> dict[str, Any]:
    """Dotted name → default of every parameter the node declares."""
    return {
        **flatten(ControllerConfig()),
        **flatten(NodeSettings(), NODE_GROUP + '.'),
    }


def parameter_specs() -> dict[str, FieldSpec]:
    """Dotted name → spec of every parameter the node declares."""
    return {
        **field_specs(ControllerConfig),
        **field_specs(NodeSettings, NODE_GROUP + '.'),
    }


def unknown_overrides(names: list[str]) -> list[str]:
    """The parameters given to the node that it does not have.

    :raises ConfigError: one of them is a key of the old flat parameter files (the error
        names its new place); others (a ``/**`` section meant for several nodes) are only
        returned, for a warning.
    """
    known = parameter_defaults()
    unknown = []
    for name in names:
        if name in known or name.startswith(ROS_OWN):
            continue
        if name in LEGACY_KEYS:
            raise ConfigError(f'parameter {name!r} is now {LEGACY_KEYS[name]!r}')
        unknown.append(name)
    return unknown


def declare_controller_parameters(node: Node) -> tuple[ControllerConfig, NodeSettings]:
    """Declare every parameter on ``node`` and build the configuration from their values.

    :raises ConfigError: an unknown or legacy parameter, or an invalid value.
    """
    # rclpy keeps the parameters given at start (command line, parameter files) here; it
    # has no public accessor for the ones the node does not declare.
    overrides = getattr(node, '_parameter_overrides', {})
    unknown = unknown_overrides(list(overrides))
    if unknown:
        node.get_logger().warn(f'ignoring parameters the controller does not have: {unknown}')
    values = declare_described(node, parameter_defaults(), parameter_specs())
    prefix = NODE_GROUP + '.'
    own = {k[len(prefix) :]: v for k, v in values.items() if k.startswith(prefix)}
    core = {k: v for k, v in values.items() if not k.startswith(prefix)}
    return controller_config_from_mapping(core), build(NodeSettings, own, NODE_GROUP)
