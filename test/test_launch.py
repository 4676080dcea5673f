"""launch/uosc.launch.py: what it names exists, and (with launch_ros) what it launches.

There is no ``launch``/``launch_ros`` wheel on PyPI, so the first tests read the file with
``ast`` only; the last one loads it with launch_ros where that is installed (a ROS install)
and is skipped, saying so, elsewhere.
"""

from __future__ import annotations

import ast
import importlib.util
from pathlib import Path

import pytest

from uosc_ros.config import MODES

ROOT = Path(__file__).resolve().parent.parent
LAUNCH_FILE = ROOT / 'launch' / 'uosc.launch.py'
ARGUMENTS = {'mode', 'clock_mode', 'controller_params', 'emulator_params', 'record', 'output'}


def console_scripts() -> set[str]:
    """The executables setup.py installs (``name = module:function`` entries)."""
    tree = ast.parse((ROOT / 'setup.py').read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.keyword) and node.arg == 'entry_points':
            entries = ast.literal_eval(node.value)['console_scripts']
            return {entry.split('=')[0].strip() for entry in entries}
    raise AssertionError('setup.py has no console_scripts')


def calls(tree: ast.AST, name: str) -> list[ast.Call]:
    return [
        node
        for node in ast.walk(tree)
        if isinstance(node, ast.Call) and getattr(node.func, 'id', None) == name
    ]


def keyword(call: ast.Call, name: str) -> ast.expr | None:
    return next((k.value for k in call.keywords if k.arg == name), None)


def literal(call: ast.Call, name: str) -> object:
    """The literal value of keyword argument ``name`` of ``call``."""
    value = keyword(call, name)
    assert value is not None, f'no {name}='
    return ast.literal_eval(value)


def path_parts(call: ast.Call) -> tuple[str, ...]:
    """``PathJoinSubstitution([share, 'a', 'b'])`` -> ('a', 'b')."""
    first = call.args[0]
    assert isinstance(first, ast.List)
    return tuple(str(ast.literal_eval(e)) for e in first.elts[1:])


def module_constant(tree: ast.Module, name: str) -> object:
    for node in tree.body:
        if isinstance(node, ast.Assign) and getattr(node.targets[0], 'id', None) == name:
            return ast.literal_eval(node.value)
    raise AssertionError(f'{name} not defined')


def test_launch_file_names_what_the_package_has() -> None:
    """The file compiles; it starts the emulator, controller and recorder executables that
    setup.py installs; the parameter files it defaults to exist in config/; its arguments
    are the documented ones, with the controller's modes and the emulator's clock modes."""
    source = LAUNCH_FILE.read_text()
    compile(source, str(LAUNCH_FILE), 'exec')
    tree = ast.parse(source)
    assert any(
        isinstance(n, ast.FunctionDef) and n.name == 'generate_launch_description'
        for n in tree.body
    )
    nodes = calls(tree, 'Node')
    executables = {literal(n, 'executable') for n in nodes}
    assert executables == {'emulator', 'controller', 'recorder'}
    assert executables <= console_scripts()
    joins = calls(tree, 'PathJoinSubstitution')
    files = [Path(*path_parts(j)) for j in joins]
    assert files and all((ROOT / f).is_file() for f in files), files
    declared = {ast.literal_eval(c.args[0]) for c in calls(tree, 'DeclareLaunchArgument')}
    assert declared == ARGUMENTS
    from uosc_ros.nodes.emulator_params import CLOCK_MODES

    assert module_constant(tree, 'MODES') == list(MODES)
    assert module_constant(tree, 'CLOCK_MODES') == list(CLOCK_MODES)
    recorder = next(n for n in nodes if literal(n, 'executable') == 'recorder')
    assert keyword(recorder, 'condition') is not None


def test_setup_installs_the_launch_file() -> None:
    """setup.py's data_files put launch/*.launch.py under share/uosc_ros/launch."""
    text = (ROOT / 'setup.py').read_text()
    assert "('share/' + PACKAGE + '/launch', glob('launch/*.launch.py'))" in text


def test_launch_description_with_launch_ros() -> None:
    """With launch_ros: the description declares the arguments with their defaults and
    choices, runs the three uosc_ros executables, and starts the recorder only for
    record:=true."""
    if importlib.util.find_spec('launch_ros') is None:
        pytest.skip('launch_ros is not installed (no PyPI wheel; it comes with a ROS install)')
    from launch import LaunchContext
    from launch.launch_description_sources import get_launch_description_from_python_launch_file
    from launch_ros.actions import Node

    description = get_launch_description_from_python_launch_file(str(LAUNCH_FILE))
    arguments = {a.name: a for a in description.get_launch_arguments()}
    assert set(arguments) == ARGUMENTS
    assert list(arguments['mode'].choices) == list(MODES)
    nodes = [e for e in description.entities if isinstance(e, Node)]
    assert sorted(n.node_executable for n in nodes) == ['controller', 'emulator', 'recorder']
    assert {n.node_package for n in nodes} == {'uosc_ros'}
    recorder = next(n for n in nodes if n.node_executable == 'recorder')
    context = LaunchContext()
    for value, expected in (('true', True), ('false', False)):
        context.launch_configurations['record'] = value
        assert recorder.condition is not None
        assert recorder.condition.evaluate(context) is expected
