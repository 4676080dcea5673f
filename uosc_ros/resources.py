"""Locate the package's share files (URDF, config) in a source tree or a colcon install."""

from __future__ import annotations

import os
from pathlib import Path

PACKAGE = 'uosc_ros'


def share_dir() -> Path:
    """Return the directory that holds ``urdf/`` and ``config/``.

    Looks first beside the sources (a checkout or an editable install), then in every
    prefix of ``AMENT_PREFIX_PATH`` (a colcon or ROS install), then in this interpreter's
    prefix (a plain ``pip install``).
    """
    source_root = Path(__file__).resolve().parent.parent
    if (source_root / 'urdf').is_dir() and (source_root / 'config').is_dir():
        return source_root
    prefixes = [p for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    import sys

    prefixes.append(sys.prefix)
    for prefix in prefixes:
        candidate = Path(prefix) / 'share' / PACKAGE
        if (candidate / 'urdf').is_dir():
            return candidate
    raise FileNotFoundError(f'cannot find the share directory of {PACKAGE}')


def urdf_path(name: str = 'coman_plus_right_arm.urdf') -> Path:
    """Return the path of a URDF shipped with the package."""
    return share_dir() / 'urdf' / name


def config_path(name: str) -> Path:
    """Return the path of a configuration file shipped with the package."""
    return share_dir() / 'config' / name


def urdf_robot_name(path: str | Path) -> str:
    """The ``name`` of the ``<robot>`` element of a URDF file ('' when it has none)."""
    import xml.etree.ElementTree as ElementTree

    return ElementTree.parse(path).getroot().get('name', '')
