"""The packaged parameter files, typed as the nodes declare their parameters.

``ros2 launch`` and ``--ros-args --params-file config/*.yaml`` hand every value to rclpy
with the type its YAML literal has: ``kp: 400`` is an integer, ``kp: 400.0`` a double. A
node declares each parameter with the type of its default (the configuration dataclasses'
defaults, :mod:`uosc_ros.nodes.controller_params` and :mod:`uosc_ros.nodes.emulator_params`),
and rclpy refuses an override of another type at start (InvalidParameterTypeException), while
the offline loader (``load_controller_config``, ``test_config.py``'s ``==``) takes ``400`` and
``400.0`` alike. So every value in the files must be written as the type declared for it; the
last tests show rclpy refusing an integer for a double, so the rule checked here is rclpy's.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import rclpy
import yaml
from rclpy.context import Context
from rclpy.exceptions import InvalidParameterTypeException
from rclpy.node import Node
from rclpy.parameter import Parameter

from uosc_ros.config import read_ros_parameters
from uosc_ros.config.mapping import NODE_NAME as CONTROLLER_NODE
from uosc_ros.config.mapping import dotted
from uosc_ros.emulator.config import NODE_NAME as EMULATOR_NODE
from uosc_ros.emulator.config import emulator_parameter_defaults
from uosc_ros.nodes import controller_params, emulator_params
from uosc_ros.nodes.controller_params import declare_controller_parameters
from uosc_ros.nodes.emulator_params import EmulatorNodeSettings, declare_emulator_parameters

ROOT = Path(__file__).resolve().parent.parent
CONTROLLER_YAML = ROOT / 'config' / 'controller.yaml'
EMULATOR_YAML = ROOT / 'config' / 'emulator.yaml'


def declared_type(name: str, default: Any) -> Parameter.Type:
    """The type rclpy gives the parameter ``name`` declared with ``default`` (an empty list
    is declared by type: uosc_ros.nodes.parameters.declare_described)."""
    if isinstance(default, tuple | list):
        if not default:
            return Parameter.Type.STRING_ARRAY if name == 'joints' else Parameter.Type.DOUBLE_ARRAY
        default = list(default)
    return Parameter.Type.from_parameter_value(default)


def controller_declared() -> dict[str, Parameter.Type]:
    return {n: declared_type(n, d) for n, d in controller_params.parameter_defaults().items()}


def emulator_declared() -> dict[str, Parameter.Type]:
    """From the dataclasses' defaults (the node also reads the packaged file for its
    defaults, so a wrong literal there would change the declared type itself)."""
    own = {
        f'{emulator_params.GROUP}.{f.name}': f.default
        for f in dataclasses.fields(EmulatorNodeSettings)
    }
    defaults = {
        'clock_mode': 'realtime',
        'announce_faults': True,
        **own,
        **emulator_parameter_defaults(),
    }
    return {n: declared_type(n, d) for n, d in defaults.items()}


def file_values(path: Path, node: str) -> dict[str, Any]:
    return dotted(read_ros_parameters(path, node))


def mistyped(values: dict[str, Any], declared: dict[str, Parameter.Type]) -> list[str]:
    out = []
    for name, value in values.items():
        assert name in declared, f'{name} is not a parameter of the node'
        try:
            given = Parameter.Type.from_parameter_value(value)
        except TypeError as exc:  # a list mixing types (e.g. [1.0, 2])
            out.append(f'{name}: {value!r} ({exc})')
            continue
        if given != declared[name]:
            out.append(f'{name}: {value!r} is {given.name}, declared {declared[name].name}')
    return out


@pytest.mark.parametrize(
    ('path', 'node', 'declared'),
    [
        (CONTROLLER_YAML, CONTROLLER_NODE, controller_declared),
        (EMULATOR_YAML, EMULATOR_NODE, emulator_declared),
    ],
    ids=['controller', 'emulator'],
)
def test_every_value_in_the_yaml_has_its_declared_type(
    path: Path, node: str, declared: Any
) -> None:
    """Each value of config/controller.yaml and config/emulator.yaml (every double written
    as a float literal, every double list with float entries only, integers as integers,
    booleans as booleans) has the ROS type the node declares the parameter with; the check
    covers the files' every key (no key is left out as unknown) and a double and a double
    list of each file (so the rule is not vacuous)."""
    types = declared()
    values = file_values(path, node)
    assert len(values) > 15, values
    assert mistyped(values, types) == []
    kinds = {types[n] for n in values}
    assert {Parameter.Type.DOUBLE, Parameter.Type.DOUBLE_ARRAY} <= kinds, kinds


def test_the_check_finds_an_integer_literal_for_a_double() -> None:
    """The check itself: ``kp: 400`` and a list with an integer entry are reported (so a
    file that passes it is typed, not merely parsed)."""
    types = controller_declared()
    found = mistyped({'osc.kp': 400, 'task_qp.h_a': [1.0, 100, 100.0]}, types)
    assert len(found) == 2 and 'osc.kp' in found[0] and 'task_qp.h_a' in found[1], found


@pytest.fixture
def context() -> Iterator[Any]:
    """A fresh rclpy context whose arguments each test gives (``init(args)``)."""
    made: list[Context] = []

    def init(*args: str) -> Context:
        ctx = Context()
        rclpy.init(args=['--ros-args', *args], context=ctx)
        made.append(ctx)
        return ctx

    try:
        yield init
    finally:
        for ctx in made:
            rclpy.try_shutdown(context=ctx)


def _with(path: Path, node: str, tmp: Path, key: str, value: Any) -> Path:
    """A copy of ``path`` with ``key`` (top level of the node's parameters) set to ``value``."""
    data = yaml.safe_load(path.read_text())
    data[node]['ros__parameters'][key] = value
    out = tmp / path.name
    out.write_text(yaml.safe_dump(data))
    return out


@pytest.mark.ros
def test_rclpy_declares_the_files_and_refuses_an_integer_for_a_double(
    context: Any, tmp_path: Path
) -> None:
    """What the nodes do at start, with rclpy: each packaged file given by --params-file is
    declared without error (the controller's mode and gains, the emulator's dt, read back);
    the same file with an integer where a double is declared (controller ``osc.kp: 400``,
    emulator ``dt: 1``) raises InvalidParameterTypeException naming the parameter."""
    ctl_ctx = context('--params-file', str(CONTROLLER_YAML))
    node = Node(CONTROLLER_NODE, context=ctl_ctx)
    try:
        config, _ = declare_controller_parameters(node)
        assert config.osc.kp == file_values(CONTROLLER_YAML, CONTROLLER_NODE)['osc.kp']
    finally:
        node.destroy_node()
    emu_ctx = context('--params-file', str(EMULATOR_YAML))
    node = Node(EMULATOR_NODE, context=emu_ctx)
    try:
        emu_config, *_ = declare_emulator_parameters(node)
        assert emu_config.dt == file_values(EMULATOR_YAML, EMULATOR_NODE)['dt']
    finally:
        node.destroy_node()

    data = yaml.safe_load(CONTROLLER_YAML.read_text())
    data[CONTROLLER_NODE]['ros__parameters']['osc']['kp'] = 400
    bad_ctl = tmp_path / 'controller.yaml'
    bad_ctl.write_text(yaml.safe_dump(data))
    node = Node(CONTROLLER_NODE, context=context('--params-file', str(bad_ctl)))
    try:
        with pytest.raises(InvalidParameterTypeException, match='osc.kp'):
            declare_controller_parameters(node)
    finally:
        node.destroy_node()
    bad_emu = _with(EMULATOR_YAML, EMULATOR_NODE, tmp_path, 'dt', 1)
    node = Node(EMULATOR_NODE, context=context('--params-file', str(bad_emu)))
    try:
        with pytest.raises(InvalidParameterTypeException, match='dt'):
            declare_emulator_parameters(node)
    finally:
        node.destroy_node()
