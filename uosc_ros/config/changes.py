"""A configuration with some fields changed, built the way a run-time change needs it.

:func:`with_changes` builds the new configuration from the current one with
:func:`dataclasses.replace`, part by part, so every part and the whole validate themselves
(``ConfigError`` with the reason; nothing is changed when one value is bad).
:func:`changed_names` and :func:`check_runtime_changes` say which fields differ and refuse a
change of a field that is not marked ``runtime`` in its :mod:`~uosc_ros.config.spec`.
"""

from __future__ import annotations

import dataclasses
import typing
from collections.abc import Mapping
from typing import Any, TypeVar

from uosc_ros.config.mapping import coerce, flatten
from uosc_ros.config.spec import field_specs
from uosc_ros.errors import ConfigError

T = TypeVar('T')


def with_changes(config: T, changes: Mapping[str, Any]) -> T:
    """``config`` with the dotted fields of ``changes`` set (values coerced to the fields'
    types: a list becomes a tuple, an int a float).

    :raises ConfigError: an unknown name, a value of the wrong type, or an invalid result.
    """
    groups: dict[str, dict[str, Any]] = {}
    own: dict[str, Any] = {}
    for name, value in changes.items():
        head, _, rest = name.partition('.')
        if rest:
            groups.setdefault(head, {})[rest] = value
        else:
            own[name] = value
    hints = typing.get_type_hints(type(config))
    fields = {f.name for f in dataclasses.fields(config)}  # type: ignore[arg-type]
    kwargs: dict[str, Any] = {}
    for name, value in own.items():
        if name not in fields or dataclasses.is_dataclass(getattr(config, name)):
            raise ConfigError(f'unknown parameter {name!r}')
        kwargs[name] = coerce(hints[name], value, name)
    for head, sub in groups.items():
        part = getattr(config, head, None) if head in fields else None
        if not dataclasses.is_dataclass(part):
            raise ConfigError(f'unknown parameter group {head!r}')
        try:
            kwargs[head] = with_changes(part, sub)
        except ConfigError as exc:
            raise ConfigError(f'{exc}'.replace("parameter '", f"parameter '{head}.", 1)) from exc
    return dataclasses.replace(config, **kwargs)  # type: ignore[type-var]


def changed_names(old: Any, new: Any) -> list[str]:
    """The dotted names of the fields whose values differ between two configurations."""
    a, b = flatten(old), flatten(new)
    return [name for name in a if a[name] != b[name]]


def check_runtime_changes(old: Any, new: Any) -> list[str]:
    """The changed fields, all of them changeable at run time.

    :raises ConfigError: a changed field is not (its spec is not ``runtime``).
    """
    specs = field_specs(old)
    changed = changed_names(old, new)
    fixed = [name for name in changed if not specs[name].runtime]
    if fixed:
        raise ConfigError(f'read-only at run time: {", ".join(fixed)} (set them at start)')
    return changed
