"""ROS parameter descriptors from the configuration's field specs (both nodes).

Each parameter's :class:`~uosc_ros.config.spec.FieldSpec` becomes its
``ParameterDescriptor``: the description (with unit, range and whether it may change at
run time) for ``ros2 param describe``, ``read_only`` unless the spec says ``runtime``, and a
``floating_point_range`` / ``integer_range`` for a bounded number, which rclpy itself then
enforces on ``ros2 param set`` (a list's bounds, which rclpy does not check, are in
``additional_constraints`` and checked by the configuration).
"""

from __future__ import annotations

import enum
import math
import sys
from collections.abc import Mapping
from typing import Any

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.node import Node
from rclpy.parameter import Parameter

from uosc_ros.config.spec import FieldSpec

INT64_MAX = sys.maxsize


def descriptor(name: str, spec: FieldSpec, default: Any) -> ParameterDescriptor:
    """The descriptor of parameter ``name`` whose default is ``default``."""
    out = ParameterDescriptor(
        name=name, description=spec.description(), read_only=not spec.runtime
    )
    constraints = []
    if spec.choices:
        constraints.append('one of: ' + ', '.join(spec.choices))
    bounded = spec.low is not None or spec.high is not None
    if bounded and isinstance(default, bool):
        bounded = False
    if bounded and isinstance(default, int):
        low = -INT64_MAX - 1 if spec.low is None else math.ceil(spec.low + spec.open_low)
        high = INT64_MAX if spec.high is None else math.floor(spec.high - spec.open_high)
        out.integer_range = [IntegerRange(from_value=int(low), to_value=int(high), step=0)]
    elif bounded and isinstance(default, float):
        low_f = -math.inf if spec.low is None else float(spec.low)
        high_f = math.inf if spec.high is None else float(spec.high)
        out.floating_point_range = [
            FloatingPointRange(from_value=low_f, to_value=high_f, step=0.0)
        ]
        if spec.open_low or spec.open_high:
            constraints.append(f'the ends of {spec.range_text} themselves are refused')
    elif bounded:
        constraints.append(f'each entry in {spec.range_text}')
    out.additional_constraints = '; '.join(constraints)
    return out


def _array_type(spec: FieldSpec) -> Parameter.Type:
    return Parameter.Type.STRING_ARRAY if spec.names else Parameter.Type.DOUBLE_ARRAY


def declare_described(
    node: Node, defaults: Mapping[str, Any], specs: Mapping[str, FieldSpec]
) -> dict[str, Any]:
    """Declare every parameter of ``defaults`` with its descriptor; their values.

    An empty list default is declared by type (ROS cannot type an empty list) and read back
    as ``[]`` when no value was given; lists come back as lists. A choice (an enum of
    :mod:`uosc_ros.config.choices`) is declared as its string: the configuration parses
    the values read back.
    """
    values: dict[str, Any] = {}
    for name, default in defaults.items():
        if isinstance(default, enum.Enum):
            default = default.value
        desc = descriptor(name, specs[name], default)
        if isinstance(default, tuple | list):
            if default:
                value = node.declare_parameter(name, list(default), desc).value
            else:
                value = node.declare_parameter(name, _array_type(specs[name]), desc).value
            values[name] = [] if value is None else list(value)
        else:
            values[name] = node.declare_parameter(name, default, desc).value
    return values
