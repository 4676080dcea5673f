"""The ROS-free core stays ROS-free: importing it in a fresh interpreter never loads rclpy."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGE_DIR = ROOT / 'uosc_ros'
ROS_PACKAGES = ('uosc_ros.nodes',)  # the only place rclpy may be imported
# Runs under the TSID environment's interpreter only (Pinocchio 3.4), never imported here.
OTHER_ENVIRONMENT = ('uosc_ros.peers.tsid_server',)

PROBE = """
import importlib, json, sys
found = {}
for name in sys.argv[1:]:
    importlib.import_module(name)
    found[name] = sorted(m for m in sys.modules if m == 'rclpy' or m.startswith('rclpy.'))
print(json.dumps(found))
"""


def core_modules() -> list[str]:
    """Every module of the package outside ``uosc_ros.nodes``, from the source tree."""
    names = []
    for path in sorted(PACKAGE_DIR.rglob('*.py')):
        parts = path.relative_to(ROOT).with_suffix('').parts
        name = '.'.join(parts[:-1] if parts[-1] == '__init__' else parts)
        if name == '__main__' or name.endswith('.__main__'):
            continue
        if not name.startswith(ROS_PACKAGES) and name not in OTHER_ENVIRONMENT:
            names.append(name)
    return names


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
        timeout=300,
        check=False,
    )
    assert result.returncode == 0, result.stderr
    return json.loads(result.stdout.splitlines()[-1])


def test_core_does_not_import_rclpy(tmp_path: Path) -> None:
    """Each module outside ``uosc_ros.nodes`` (found in the tree, so a new one is covered
    without editing this test) imports without loading rclpy."""
    modules = core_modules()
    assert 'uosc_ros.core.controller' in modules and 'uosc_ros.experiments.compare' in modules
    found = probe(modules, tmp_path)
    assert list(found) == modules
    culprits = {name: loaded for name, loaded in found.items() if loaded}
    assert not culprits, f'rclpy loaded by {culprits}'


def test_probe_detects_rclpy(tmp_path: Path) -> None:
    """Control: the same probe does report rclpy when a module really imports it."""
    found = probe(['uosc_ros.model', 'rclpy'], tmp_path)
    assert found['uosc_ros.model'] == []
    assert 'rclpy' in found['rclpy']
