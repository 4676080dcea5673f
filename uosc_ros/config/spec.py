"""What each configuration field means: a description, its unit, its range, whether it may
change at run time, kept as the dataclass field's metadata.

A field is declared with :func:`spec` instead of a bare default::

    kp: float = spec(400.0, 'eq. 11 position gain (paper: 400)', '1/s²', low=0.0, runtime=True)

The nodes build their ``ParameterDescriptor`` s from these (``ros2 param describe``), the
controller core accepts exactly the ``runtime`` fields in
:meth:`~uosc_ros.core.controller.ControllerCore.reconfigure`, and ``test/test_config.py``
checks that each range agrees with the part's own validation. Bounds are inclusive unless
``open_low``/``open_high``; for a list they hold for every entry.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

SPEC_KEY = 'uosc_spec'  # the metadata key of a field's FieldSpec


@dataclass(frozen=True)
class FieldSpec:
    """The meaning of one configuration field (see the module)."""

    doc: str
    unit: str = ''  # SI unit of the value ('' for a pure number or a name)
    low: float | None = None  # smallest allowed value (each entry of a list)
    high: float | None = None  # largest allowed value
    open_low: bool = False  # low itself is excluded
    open_high: bool = False  # high itself is excluded
    runtime: bool = False  # may change while the controller runs
    choices: tuple[str, ...] = ()  # the allowed names of a string field
    names: bool = False  # a list of names (strings), not of numbers

    @property
    def range_text(self) -> str:
        """The range as an interval (``(0, ∞)``, ``[0, 1]``), '' when there is none."""
        if self.low is None and self.high is None:
            return ''
        low = '-∞' if self.low is None else f'{self.low:g}'
        high = '∞' if self.high is None or math.isinf(self.high) else f'{self.high:g}'
        left = '(' if self.open_low or self.low is None else '['
        right = ')' if self.open_high or self.high is None or math.isinf(self.high) else ']'
        return f'{left}{low}, {high}{right}'

    def description(self, read_only_reason: str = '') -> str:
        """One line for ``ros2 param describe``: what, unit, range, and when it may change."""
        parts = [self.doc]
        if self.unit:
            parts.append(f'[{self.unit}]')
        if self.range_text:
            parts.append(f'range {self.range_text}')
        if self.choices:
            parts.append('one of ' + ', '.join(self.choices))
        parts.append('changeable at run time' if self.runtime else read_only_reason or 'read-only')
        return '; '.join(parts)


def spec(
    default: Any,
    doc: str,
    unit: str = '',
    *,
    low: float | None = None,
    high: float | None = None,
    open_low: bool = False,
    open_high: bool = False,
    runtime: bool = False,
    choices: tuple[str, ...] = (),
    names: bool = False,
) -> Any:
    """A dataclass field with ``default`` and its :class:`FieldSpec` as metadata."""
    meaning = FieldSpec(doc, unit, low, high, open_low, open_high, runtime, choices, names)
    return dataclasses.field(default=default, metadata={SPEC_KEY: meaning})


def field_spec(f: dataclasses.Field[Any]) -> FieldSpec | None:
    """The spec of a dataclass field (None for a group or an undescribed field)."""
    found = f.metadata.get(SPEC_KEY)
    return found if isinstance(found, FieldSpec) else None


def field_specs(config: Any, prefix: str = '') -> dict[str, FieldSpec]:
    """Dotted name → spec of every leaf of a (nested) configuration dataclass or class.

    :raises TypeError: a leaf without a spec (every parameter must be described).
    """
    out: dict[str, FieldSpec] = {}
    for f in dataclasses.fields(config):
        name = f'{prefix}{f.name}'
        default = f.default_factory() if f.default_factory is not dataclasses.MISSING else None
        if dataclasses.is_dataclass(default):
            out.update(field_specs(default, name + '.'))
            continue
        found = field_spec(f)
        if found is None:
            raise TypeError(f'configuration field {name!r} has no spec')
        out[name] = found
    return out


def runtime_names(config: Any) -> tuple[str, ...]:
    """The dotted names of the fields that may change at run time."""
    return tuple(name for name, s in field_specs(config).items() if s.runtime)
