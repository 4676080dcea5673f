"""Configuration to and from mappings: YAML files, ROS parameters, scenario overrides.

One direction only: YAML (nested, as ROS 2 parameter files nest) or flat dotted ROS
parameter names (``dynamics_qp.slack_weight``) → :class:`ControllerConfig`. Unknown keys are
errors; a key of the flat form used before the parts existed (``slack_weight``) is an error
that names its new place.
"""

from __future__ import annotations

import dataclasses
import typing
from collections.abc import Mapping
from pathlib import Path
from typing import Any, TypeVar

import yaml

from uosc_ros.config.choices import Choice
from uosc_ros.config.controller import ControllerConfig
from uosc_ros.errors import ConfigError
from uosc_ros.resources import config_path

T = TypeVar('T')
NODE_NAME = 'uosc_controller'
NODE_GROUP = 'node'  # parameters of the ROS node itself (uosc_ros.nodes), not of the core

# The flat keys of the first parameter files and where each one lives now.
LEGACY_KEYS: dict[str, str] = {
    **{k: f'osc.{k}' for k in ('kp', 'kv', 'kvj', 'kpj', 'posture', 'rcond')},
    'qp_solver': 'task_qp.solver',
    'h_a': 'task_qp.h_a (and dynamics_qp.task_weight for the dynamics QP)',
    **{k: f'task_qp.{k}' for k in ('h_u', 'x_dd_lower', 'x_dd_upper')},
    'dynamics_qp_solver': 'dynamics_qp.solver',
    **{
        k: f'dynamics_qp.{k}'
        for k in (
            'limit_horizon',
            'velocity_horizon',
            'braking_acceleration',
            'slack_weight',
            'passive_limit_weight',
            'passive_speed_weight',
            'passive_speed_fraction',
            'regularisation',
            'posture_weight',
        )
    },  # fmt: skip
    'fault_plan_select': 'fault_plan.select',
    **{
        f'fault_plan_{k}': f'fault_plan.{k}'
        for k in ('gain', 'horizon', 'dt', 'integrator', 'iterations', 'kp', 'kd', 'weight')
    },
    **{
        k: f'supervisor.{k}'
        for k in (
            'stale_ticks',
            'tick_period',
            'torque_rate_limit',
            'qp_fail_ticks',
            'stats_window',
        )
    },  # fmt: skip
    'triangle_side': 'reference.triangle_side',
    'triangle_duration': 'reference.triangle_duration',
    **{
        k: f'{NODE_GROUP}.{k}'
        for k in ('staleness_period', 'diagnostics_period', 'publish_terms_every', 'executor')
    },
}


def _unknown(key: str, where: str, known: list[str]) -> ConfigError:
    if key in LEGACY_KEYS:
        return ConfigError(f'{where}: parameter {key!r} is now {LEGACY_KEYS[key]!r}')
    return ConfigError(f'{where}: unknown parameter {key!r}; known: {known}')


def nest(params: Mapping[str, Any]) -> dict[str, Any]:
    """Dotted keys (``osc.kp``) as nested mappings; nested mappings pass through."""
    out: dict[str, Any] = {}
    for key, value in params.items():
        head, _, rest = str(key).partition('.')
        if rest:
            group = out.setdefault(head, {})
            if not isinstance(group, dict):
                raise ConfigError(f'{head!r} is a group of parameters, not a value')
            group.update(nest({rest: value}))
        elif isinstance(value, Mapping):
            group = out.setdefault(head, {})
            if not isinstance(group, dict):
                raise ConfigError(f'{head!r} is a group of parameters, not a value')
            group.update(nest(value))
        else:
            out[head] = value
    return out


def dotted(params: Mapping[str, Any], prefix: str = '') -> dict[str, Any]:
    """Nested mappings as dotted keys (the inverse of :func:`nest`)."""
    out: dict[str, Any] = {}
    for key, value in params.items():
        name = f'{prefix}{key}'
        if isinstance(value, Mapping):
            out.update(dotted(value, name + '.'))
        else:
            out[name] = value
    return out


def coerce(kind: Any, value: Any, where: str) -> Any:
    """``value`` as the field type ``kind`` (a nested part from a mapping); ``where`` names
    the parameter in errors. :raises ConfigError: a value of the wrong type or invalid."""
    if dataclasses.is_dataclass(kind):
        if not isinstance(value, Mapping):
            hint = " ('fault_plan' alone is now 'fault_plan.enabled')" * (where == 'fault_plan')
            raise ConfigError(f'{where} is a group of parameters; got {value!r}{hint}')
        return build(kind, value, where)  # type: ignore[arg-type]
    if isinstance(kind, type) and issubclass(kind, Choice):
        return kind.parse(value, where)  # the member whose string the file or parameter has
    try:
        if kind is bool:
            if not isinstance(value, bool):
                raise ConfigError(f'{where} must be true or false, got {value!r}')
            return value
        if kind in (int, float) and isinstance(value, bool):
            raise ConfigError(f'{where} must be a number, got {value!r}')
        if kind is int:
            if isinstance(value, float) and not value.is_integer():
                raise ConfigError(f'{where} must be an integer, got {value!r}')
            return int(value)
        if kind is float:
            return float(value)
        if kind is str:
            return str(value)
        if typing.get_origin(kind) is tuple:
            item = typing.get_args(kind)[0]
            if isinstance(value, str | bytes) or not hasattr(value, '__iter__'):
                raise ConfigError(f'{where} must be a list, got {value!r}')
            return tuple(coerce(item, v, f'{where}[]') for v in value)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f'{where}: {exc}') from exc
    raise ConfigError(f'{where}: unsupported parameter type {kind!r}')  # pragma: no cover


def build(cls: type[T], data: Mapping[str, Any], where: str = '') -> T:
    """An instance of the (nested) frozen dataclass ``cls`` from a nested mapping.

    Missing keys keep their defaults.

    :raises ConfigError: unknown or legacy keys, wrong types, or invalid values.
    """
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    kwargs: dict[str, Any] = {}
    for key, value in data.items():
        name = f'{where}.{key}' if where else str(key)
        if key not in fields:
            raise _unknown(str(key), where or cls.__name__, sorted(fields))
        kwargs[key] = coerce(hints[key], value, name)
    return cls(**kwargs)


def controller_config_from_mapping(params: Mapping[str, Any]) -> ControllerConfig:
    """A ``ControllerConfig`` from nested mappings or flat dotted keys (or a mix).

    :raises ConfigError: an unknown key, a key of the old flat form, or an invalid value.
    """
    return build(ControllerConfig, nest(params))


def flatten(config: Any, prefix: str = '') -> dict[str, Any]:
    """Dotted name → value of every leaf of a (nested) configuration dataclass."""
    out: dict[str, Any] = {}
    for f in dataclasses.fields(config):
        value = getattr(config, f.name)
        name = f'{prefix}{f.name}'
        if dataclasses.is_dataclass(value):
            out.update(flatten(value, name + '.'))
        else:
            out[name] = value
    return out


def read_ros_parameters(path: str | Path, node_name: str) -> dict[str, Any]:
    """The ``ros__parameters`` of ``node_name`` (or ``/**``) in a ROS 2 parameter file."""
    data = yaml.safe_load(Path(path).read_text()) or {}
    for key in (node_name, '/' + node_name, '/**'):
        if key in data:
            return dict(data[key].get('ros__parameters', {}))
    raise ConfigError(f'{path} has no parameters for node {node_name!r}')


def load_controller_config(path: str | Path | None = None, **overrides: Any) -> ControllerConfig:
    """``config/controller.yaml`` (or ``path``) with keyword overrides applied on top.

    Overrides are dotted or nested: ``load_controller_config(mode='qp', osc={'kp': 100})``.
    The node's own group (``node.*``) is not part of the core's configuration and is skipped.
    """
    params = nest(read_ros_parameters(path or config_path('controller.yaml'), NODE_NAME))
    params.pop(NODE_GROUP, None)
    return controller_config_from_mapping(merge(params, nest(overrides)))


def merge(base: Mapping[str, Any], changes: Mapping[str, Any]) -> dict[str, Any]:
    """``base`` with ``changes`` applied, group by group (nested mappings)."""
    out = dict(base)
    for key, value in changes.items():
        if isinstance(value, Mapping) and isinstance(out.get(key), Mapping):
            out[key] = merge(out[key], value)
        else:
            out[key] = value
    return out
