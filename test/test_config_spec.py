"""Every configuration field is described (uosc_ros.config.spec), and each range it states
is the range its part's own validation enforces.

The validation in each part's ``__post_init__`` is the independent side: a value just
outside a stated range must be refused by it, the edges of a closed range accepted.
"""

from __future__ import annotations

import dataclasses
import math
import typing
from typing import Any

import pytest

from uosc_ros.config import ControllerConfig, flatten
from uosc_ros.config.changes import with_changes
from uosc_ros.config.spec import FieldSpec, field_specs, spec
from uosc_ros.emulator.config import (
    emulator_config_from_mapping,
    emulator_parameter_defaults,
    emulator_parameter_specs,
)
from uosc_ros.errors import ConfigError

SPECS = field_specs(ControllerConfig)
EPS = 1e-9  # relative step outside a bound
# Ranges the checks cannot reach alone: dt ≤ horizon bounds dt from above, the fraction
# window's lower bound is 2 × persistence.
COUPLED = {'fault_plan.dt', 'detection.fraction_window'}


def _leaf_type(name: str) -> Any:
    cls: Any = ControllerConfig
    *groups, leaf = name.split('.')
    for group in groups:
        cls = typing.get_type_hints(cls)[group]
    return typing.get_type_hints(cls)[leaf]


def _value(name: str, x: float) -> Any:
    """x as the field's value (every entry of a list, a rounded int for an int field)."""
    kind = _leaf_type(name)
    if kind is int:
        x = int(math.floor(x)) if x < 0 or x == int(x) else int(x)
    if typing.get_origin(kind) is tuple:
        per_joint = name.startswith('torque_') or name == 'detection.threshold_floor'
        return [x] * (7 if per_joint else 3)
    return x


def test_every_field_has_a_description() -> None:
    """field_specs walks every leaf (91 of them, the same as flatten), none undescribed,
    and refuses a dataclass with an undescribed field."""
    assert set(SPECS) == set(flatten(ControllerConfig())) and len(SPECS) == 91
    assert all(s.doc for s in SPECS.values())

    @dataclasses.dataclass(frozen=True)
    class Half:
        a: float = spec(1.0, 'described')
        b: float = 2.0

    with pytest.raises(TypeError, match="'b' has no spec"):
        field_specs(Half)


def bounded() -> list[tuple[str, FieldSpec]]:
    return [
        (name, s)
        for name, s in SPECS.items()
        if (s.low is not None or s.high is not None) and name not in COUPLED
    ]


@pytest.mark.parametrize(('name', 's'), bounded(), ids=[n for n, _ in bounded()])
def test_the_stated_range_is_the_validated_one(name: str, s: FieldSpec) -> None:
    """Just below low / above high is refused; low / high themselves are refused when the
    range is open there and accepted when it is closed (ints: the next integer out)."""
    base = ControllerConfig()
    is_int = _leaf_type(name) is int
    for bound, is_open, sign in ((s.low, s.open_low, -1.0), (s.high, s.open_high, 1.0)):
        if bound is None or math.isinf(bound):
            continue
        outside = bound + sign * (1.0 if is_int else max(abs(bound), 1.0) * EPS)
        with pytest.raises(ConfigError):
            with_changes(base, {name: _value(name, outside)})
        if is_open:
            with pytest.raises(ConfigError):
                with_changes(base, {name: _value(name, bound)})
        else:
            with_changes(base, {name: _value(name, bound)})  # accepted


def test_choices_are_the_validated_names() -> None:
    """A string field with choices accepts each of them and refuses another name."""
    for name, s in SPECS.items():
        if not s.choices:
            continue
        for choice in s.choices:
            with_changes(ControllerConfig(), {name: choice})
        with pytest.raises(ConfigError):
            with_changes(ControllerConfig(), {name: 'not-a-choice'})


def test_descriptions_read_as_ros2_param_describe_shows_them() -> None:
    """Unit, interval and whether the value may change at run time are in the line."""
    assert SPECS['osc.kp'].description() == (
        'eq. 11 position gain (paper: 400); [1/s²]; range [0, ∞); changeable at run time'
    )
    assert SPECS['osc.rcond'].range_text == '(0, 1)'
    assert SPECS['torque_lower'].range_text == '(-∞, 0]'
    assert SPECS['dynamics_qp.slack_weight'].description().endswith('; read-only')


EMULATOR_SPECS = emulator_parameter_specs()


def test_every_emulator_parameter_is_described() -> None:
    """Each flat parameter of the emulated arm has a spec from its dataclass field."""
    assert set(EMULATOR_SPECS) == set(emulator_parameter_defaults())
    assert all(s.doc and not s.runtime for s in EMULATOR_SPECS.values())


@pytest.mark.parametrize(
    'name', [n for n, s in EMULATOR_SPECS.items() if s.low is not None or s.high is not None]
)
def test_the_emulator_ranges_are_the_validated_ones(name: str) -> None:
    """As for the controller: outside refused, a closed edge accepted, an open one refused
    (by EmulatorConfig.validate, through the node's own mapping)."""
    s = EMULATOR_SPECS[name]
    is_int = isinstance(emulator_parameter_defaults()[name], int)
    for bound, is_open, sign in ((s.low, s.open_low, -1.0), (s.high, s.open_high, 1.0)):
        if bound is None:
            continue
        outside = bound + sign * (1.0 if is_int else max(abs(bound), 1.0) * EPS)
        with pytest.raises(ConfigError):
            emulator_config_from_mapping({name: int(outside) if is_int else outside})
        if is_open:
            with pytest.raises(ConfigError):
                emulator_config_from_mapping({name: bound})
        else:
            emulator_config_from_mapping({name: int(bound) if is_int else bound})
