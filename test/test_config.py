"""The configuration: nested parts that validate themselves, dotted ROS names, old keys.

Checked against the files the package ships (config/controller.yaml, the scenarios) and
against hand-written mappings, never against the code's own defaults alone.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
import yaml

from uosc_ros.config import (
    LEGACY_KEYS,
    ControllerConfig,
    DynamicsQpConfig,
    FaultPlanConfig,
    OscConfig,
    SupervisorConfig,
    TaskQpConfig,
    controller_config_from_mapping,
    flatten,
    load_controller_config,
)
from uosc_ros.config.mapping import dotted, nest
from uosc_ros.errors import ConfigError
from uosc_ros.experiments.scenarios import load_scenario, scenario_dir
from uosc_ros.resources import config_path

PARTS = ('osc', 'task_qp', 'dynamics_qp', 'fault_plan', 'supervisor', 'reference')


def test_the_shipped_file_sets_every_parameter_to_its_default() -> None:
    """config/controller.yaml (nested, as ROS 2 parameter files nest) names every leaf of
    the configuration except the optional lists, with the dataclass defaults: one source
    of truth that a user can read."""
    data = yaml.safe_load(config_path('controller.yaml').read_text())
    params = dotted(data['uosc_controller']['ros__parameters'])
    defaults = flatten(ControllerConfig())
    optional = {name for name, value in defaults.items() if value == ()}  # ROS: no empty list
    assert {'osc.posture', 'torque_lower', 'task.rows'} <= optional
    core = {k: v for k, v in params.items() if not k.startswith('node.')}
    assert set(core) == set(defaults) - optional
    for name, value in core.items():
        default = defaults[name]
        assert (list(default) if isinstance(default, tuple) else default) == value, name


def test_dotted_and_nested_keys_build_the_same_configuration() -> None:
    """``osc.kp`` and ``{'osc': {'kp': ...}}`` are the same key; other parts keep defaults."""
    a = controller_config_from_mapping({'osc.kp': 100.0, 'dynamics_qp.slack_weight': 5.0})
    b = controller_config_from_mapping(
        {'osc': {'kp': 100.0}, 'dynamics_qp': {'slack_weight': 5.0}}
    )
    assert a == b
    assert a.osc.kp == 100.0 and a.osc.kv == OscConfig().kv
    assert a.dynamics_qp.slack_weight == 5.0 and a.task_qp == TaskQpConfig()


@pytest.mark.parametrize('key', sorted(LEGACY_KEYS))
def test_old_flat_keys_are_rejected_with_their_new_place(key: str) -> None:
    """Every key of the old flat parameter files fails with an error naming its new key."""
    new = LEGACY_KEYS[key].split(' ')[0]
    with pytest.raises(ConfigError, match=new.replace('.', r'\.')):
        controller_config_from_mapping({key: 1.0})


def test_old_fault_plan_switch_names_its_new_key() -> None:
    """``fault_plan: true`` (the old switch) is now a group: the error says so."""
    with pytest.raises(ConfigError, match=r'fault_plan\.enabled'):
        controller_config_from_mapping({'fault_plan': True})


def test_an_old_flat_parameter_file_is_rejected(tmp_path: Path) -> None:
    """A parameter file of the first release (flat keys) does not load silently."""
    path = tmp_path / 'old.yaml'
    path.write_text('uosc_controller:\n  ros__parameters:\n    kp: 200.0\n    mode: qp\n')
    with pytest.raises(ConfigError, match=r'osc\.kp'):
        load_controller_config(path)


@pytest.mark.parametrize(
    ('mapping', 'message'),
    [
        ({'osc': {'kp': -1.0}}, 'gains'),
        ({'osc': {'kp': 'fast'}}, 'osc.kp'),
        ({'osc': {'kp': True}}, 'osc.kp'),
        ({'task_qp': {'h_a': [1.0, 2.0]}}, 'h_a'),
        ({'task_qp': {'x_dd_lower': [1.0] * 3, 'x_dd_upper': [0.0] * 3}}, 'x_dd_lower'),
        ({'dynamics_qp': {'posture_weight': 0.0, 'regularisation': 0.0}}, 'daqp'),
        ({'dynamics_qp': {'velocity_horizon': 0.0}}, 'horizon'),
        ({'fault_plan': {'gain': 1.5}}, 'gain'),
        ({'fault_plan': {'iterations': 2.5}}, 'integer'),
        ({'supervisor': {'stale_ticks': 0}}, 'stale_ticks'),
        ({'mode': 'fast'}, 'mode'),
        ({'torque_lower': [1.0] * 7}, 'torque_lower'),
        ({'osc': {'posture': [0.0] * 3}}, 'posture'),
        ({'osc': 3.0}, 'group'),
        ({'supervision': {}}, 'supervision'),
    ],
)
def test_invalid_values_are_config_errors(mapping: dict[str, object], message: str) -> None:
    """Each part checks its own values when it is built; the error says what is wrong."""
    with pytest.raises(ConfigError, match=message):
        controller_config_from_mapping(mapping)


def test_parts_cannot_exist_invalid() -> None:
    """The parts validate in their constructor, so an invalid one cannot be made directly
    either (not only through a mapping)."""
    for make in (
        lambda: OscConfig(rcond=0.0),
        lambda: DynamicsQpConfig(passive_speed_fraction=2.0),
        lambda: FaultPlanConfig(integrator='rk5'),
        lambda: SupervisorConfig(tick_period=0.0),
        lambda: dataclasses.replace(ControllerConfig(), joints=('a', 'a')),
    ):
        with pytest.raises(ConfigError):
            make()


def test_every_scenario_file_configures_a_valid_controller() -> None:
    """The controller overrides of every shipped scenario build a configuration (the nested
    form; a flat key left in a scenario would fail here)."""
    from uosc_ros.experiments.runner import controller_config

    # compare.yaml and recovery.yaml are grids (rows x cases), loaded by their experiments.
    names = sorted(
        p.stem
        for p in scenario_dir().glob('*.yaml')
        if p.stem not in ('compare', 'recovery', 'recovery-moving')
    )
    assert len(names) >= 6
    for name in names:
        sc = load_scenario(name)
        for run in sc.runs:
            cfg = controller_config(sc, run)
            assert cfg.mode == run.mode


def test_nest_merges_groups() -> None:
    assert nest({'a.b': 1, 'a': {'c': 2}, 'd': 3}) == {'a': {'b': 1, 'c': 2}, 'd': 3}
    assert dotted(nest({'a.b.c': 1, 'x': 2})) == {'a.b.c': 1, 'x': 2}


def test_controller_node_parameters_reject_old_names() -> None:
    """The node's check of the parameters it was given: an old flat name is an error that
    names the new key; a parameter of another node (a ``/**`` section) is returned for a
    warning; ROS's own parameters and the node's ``node.*`` group pass."""
    from uosc_ros.nodes.controller_params import parameter_defaults, unknown_overrides

    with pytest.raises(ConfigError, match=r'supervisor\.stale_ticks'):
        unknown_overrides(['stale_ticks'])
    assert unknown_overrides(['clock_mode', 'use_sim_time', 'node.executor', 'osc.kp']) == [
        'clock_mode'
    ]
    names = parameter_defaults()
    assert all(f'{part}.' in ' '.join(names) for part in PARTS)
