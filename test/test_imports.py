"""The ROS-free core stays ROS-free: importing it in a fresh interpreter never loads rclpy."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGE_DIR = ROOT / 'uosc_ros'

# Always present.
CORE = [
    'uosc_ros',
    'uosc_ros.errors',
    'uosc_ros.resources',
    'uosc_ros._kernels',
    'uosc_ros.model',
    'uosc_ros.osc',
    'uosc_ros.config',
    'uosc_ros.trajectory',
    'uosc_ros.controller',
]
# ROS-free by design, checked when the module exists.
OPTIONAL = [
    'uosc_ros.qp',
    'uosc_ros.qp_backend',
    'uosc_ros.dynamics_qp',
    'uosc_ros.emulator',
    'uosc_ros.supervisor',
    'uosc_ros.experiments.scenarios',
    'uosc_ros.experiments.metrics',
]

PROBE = """
import importlib, json, sys
found = {}
for name in sys.argv[1:]:
    importlib.import_module(name)
    found[name] = sorted(m for m in sys.modules if m == 'rclpy' or m.startswith('rclpy.'))
print(json.dumps(found))
"""


def module_exists(name: str) -> bool:
    relative = Path(*name.split('.')[1:])
    return (PACKAGE_DIR / relative).with_suffix('.py').is_file() or (
        PACKAGE_DIR / relative / '__init__.py'
    ).is_file()


def probe(modules: list[str], cwd: Path) -> dict[str, list[str]]:
    """Import ``modules`` in order in a fresh interpreter; per module, the rclpy modules loaded."""
    env = dict(os.environ)
    env['PYTHONPATH'] = os.pathsep.join([str(ROOT), env.get('PYTHONPATH', '')]).rstrip(os.pathsep)
    result = subprocess.run(
        [sys.executable, '-c', PROBE, *modules],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert result.returncode == 0, result.stderr
    return json.loads(result.stdout.splitlines()[-1])


def test_core_does_not_import_rclpy(tmp_path: Path) -> None:
    """Each core module (and each present optional one) imports without loading rclpy."""
    modules = CORE + [m for m in OPTIONAL if module_exists(m)]
    found = probe(modules, tmp_path)
    assert list(found) == modules
    culprits = {name: loaded for name, loaded in found.items() if loaded}
    assert not culprits, f'rclpy loaded by {culprits}'


def test_probe_detects_rclpy(tmp_path: Path) -> None:
    """Control: the same probe does report rclpy when a module really imports it."""
    found = probe(['uosc_ros.model', 'rclpy'], tmp_path)
    assert found['uosc_ros.model'] == []
    assert 'rclpy' in found['rclpy']
