"""The controller node's ROS parameters: the core's configuration under dotted names, and
the node's own settings (``node.*``)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from rclpy.parameter import Parameter

from uosc_ros.config import NODE_GROUP, ControllerConfig, controller_config_from_mapping, flatten
from uosc_ros.config.mapping import LEGACY_KEYS, build
from uosc_ros.errors import ConfigError
from uosc_ros.nodes.realtime import DEFAULT_PRIORITY
from uosc_ros.nodes.ros_util import EXECUTORS

RUNTIME = ('mode',)  # parameters that may change while the node runs
ROS_OWN = ('use_sim_time', 'qos_overrides.', 'start_type_description_service')


@dataclass(frozen=True)
class NodeSettings:
    """The node's own settings (parameters ``node.<field>``)."""

    # events (rclpy's EventsExecutor, spun by spin_once: about half the CPU per tick of the
    # Python one, see uosc_ros.nodes.ros_util.spin_executor) | single
    executor: str = 'events'
    staleness_period: float = 0.01  # [s] staleness poll (and safe-command) period
    diagnostics_period: float = 0.5  # [s] /diagnostics (~2 Hz)
    # publish each optional topic (eq. 25 terms, hand position and reference, QP cost) every
    # n-th tick, the topics spread over those n ticks (ros_util.SidePublisher)
    publish_terms_every: int = 1
    # SCHED_FIFO priority of the thread that answers the joint states (the DDS receive threads
    # one less), 0 = normal scheduling; its CPU, -1 = any (uosc_ros.nodes.realtime)
    realtime_priority: int = DEFAULT_PRIORITY
    realtime_cpu: int = -1

    def __post_init__(self) -> None:
        if self.executor not in EXECUTORS:
            raise ConfigError(f'node.executor must be one of {EXECUTORS}, not {self.executor!r}')
        if not (self.staleness_period > 0.0 and self.diagnostics_period > 0.0):
            raise ConfigError('node.staleness_period and node.diagnostics_period must be > 0')
        if self.publish_terms_every < 1:
            raise ConfigError('node.publish_terms_every must be >= 1')
        if not 0 <= self.realtime_priority <= 99:
            raise ConfigError('node.realtime_priority must be in 0..99 (0: normal scheduling)')
        if self.realtime_cpu < -1:
            raise ConfigError('node.realtime_cpu must be -1 (any) or a CPU number')


def _array_type(default: tuple[Any, ...], name: str) -> Parameter.Type:
    if name == 'joints':
        return Parameter.Type.STRING_ARRAY
    return Parameter.Type.DOUBLE_ARRAY


def parameter_defaults() -> dict[str, Any]:
    """Dotted name → default of every parameter the node declares."""
    return {
        **flatten(ControllerConfig()),
        **flatten(NodeSettings(), NODE_GROUP + '.'),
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
    values: dict[str, Any] = {}
    for name, default in parameter_defaults().items():
        descriptor = ParameterDescriptor(read_only=name not in RUNTIME)
        if isinstance(default, tuple):
            if default:
                value = node.declare_parameter(name, list(default), descriptor).value
            else:
                kind = _array_type(default, name)
                value = node.declare_parameter(name, kind, descriptor).value
            values[name] = [] if value is None else list(value)
        else:
            values[name] = node.declare_parameter(name, default, descriptor).value
    prefix = NODE_GROUP + '.'
    own = {k[len(prefix) :]: v for k, v in values.items() if k.startswith(prefix)}
    core = {k: v for k, v in values.items() if not k.startswith(prefix)}
    return controller_config_from_mapping(core), build(NodeSettings, own, NODE_GROUP)
