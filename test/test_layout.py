"""The ament_python layout: a colcon build installs what ``ros2 run`` and the nodes need.

One real ``colcon build`` (isolated install, not a symlink install) into a temporary
directory per session; then the installed tree is checked and used from a clean
environment that only sources the install's ``setup.bash``.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = [pytest.mark.slow]

ROOT = Path(__file__).resolve().parent.parent
PACKAGE = 'uosc_ros'
EXECUTABLES = ('controller', 'emulator', 'demo', 'recorder')
BIN = Path(sys.executable).parent


@pytest.fixture(scope='module')
def install(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Run ``colcon build`` once; return the install base."""
    base = tmp_path_factory.mktemp('colcon')
    colcon = shutil.which('colcon', path=str(BIN)) or shutil.which('colcon')
    assert colcon is not None, 'colcon is not installed next to this interpreter'
    env = dict(os.environ, PATH=f'{BIN}{os.pathsep}{os.environ.get("PATH", "")}')
    env.pop('AMENT_PREFIX_PATH', None)
    env.pop('COLCON_PREFIX_PATH', None)
    result = subprocess.run(
        [
            colcon,
            '--log-base',
            str(base / 'log'),
            'build',
            '--base-paths',
            str(ROOT),
            '--build-base',
            str(base / 'build'),
            '--install-base',
            str(base / 'install'),
            '--packages-select',
            PACKAGE,
        ],
        cwd=base,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert result.returncode == 0, result.stdout + result.stderr
    return base / 'install'


def clean_env() -> dict[str, str]:
    """A minimal environment: no PYTHONPATH, no ROS variables, the venv's bin on PATH."""
    return {
        'HOME': os.environ.get('HOME', '/tmp'),
        'PATH': f'{BIN}{os.pathsep}/usr/bin{os.pathsep}/bin',
        'LANG': 'C.UTF-8',
    }


def sourced(install: Path, command: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    """Run ``command`` in bash after sourcing the install's setup.bash."""
    script = f'. {install / "setup.bash"} && {command}'
    return subprocess.run(
        ['bash', '-c', script],
        cwd=cwd,
        env=clean_env(),
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )


def test_ament_index_and_share_files(install: Path) -> None:
    """The ament index marker, package.xml, config, URDF and launch file are installed,
    byte-identical."""
    prefix = install / PACKAGE
    assert (prefix / 'share' / 'ament_index' / 'resource_index' / 'packages' / PACKAGE).is_file()
    share = prefix / 'share' / PACKAGE
    for relative in (
        'package.xml',
        'config/controller.yaml',
        'urdf/coman_plus_right_arm.urdf',
        'launch/uosc.launch.py',
    ):
        installed = share / relative
        assert installed.is_file(), relative
        assert installed.read_bytes() == (ROOT / relative).read_bytes(), relative


def test_executables_installed(install: Path) -> None:
    """lib/uosc_ros holds the controller, emulator, demo and recorder entry points, executable."""
    lib = install / PACKAGE / 'lib' / PACKAGE
    for name in EXECUTABLES:
        path = lib / name
        assert path.is_file(), f'{path} missing'
        assert os.access(path, os.X_OK), f'{path} is not executable'


def test_setup_bash_sets_ament_prefix_path(install: Path, tmp_path: Path) -> None:
    """Sourcing setup.bash puts the package prefix on AMENT_PREFIX_PATH and its site-packages
    on PYTHONPATH."""
    result = sourced(install, 'echo "$AMENT_PREFIX_PATH"; echo "$PYTHONPATH"', tmp_path)
    assert result.returncode == 0, result.stderr
    ament, pythonpath = result.stdout.splitlines()[:2]
    assert str(install / PACKAGE) in ament.split(os.pathsep)
    assert any(
        Path(p).is_relative_to(install / PACKAGE / 'lib') and Path(p).name == 'site-packages'
        for p in pythonpath.split(os.pathsep)
        if p
    )


def test_installed_package_finds_installed_share(install: Path, tmp_path: Path) -> None:
    """From a clean cwd, the installed uosc_ros is imported and share_dir() is install/share."""
    code = (
        'import uosc_ros; from uosc_ros.resources import share_dir, urdf_path, config_path; '
        'print(uosc_ros.__file__); print(share_dir()); print(urdf_path().is_file()); '
        "print(config_path('controller.yaml').is_file())"
    )
    result = sourced(install, f'python -c "{code}"', tmp_path)
    assert result.returncode == 0, result.stderr
    module, share, urdf_ok, config_ok = result.stdout.splitlines()[-4:]
    assert Path(module).resolve().is_relative_to(install.resolve()), module
    assert Path(share).resolve() == (install / PACKAGE / 'share' / PACKAGE).resolve()
    assert urdf_ok == 'True' and config_ok == 'True'
