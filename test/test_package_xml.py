"""package.xml: every dependency is a rosdep key that resolves for Jazzy, and it agrees with
setup.py.

The reference is a snapshot of every key that resolves for Jazzy
(``test/data/rosdep-keys-jazzy.txt``, see ``test/data/README.md``); rosdep itself needs the
network to build its database, which tests do not have. When the snapshot is absent the key
test is skipped with that reason.
"""

from __future__ import annotations

import ast
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGE_XML = ROOT / 'package.xml'
SNAPSHOT = Path(__file__).resolve().parent / 'data' / 'rosdep-keys-jazzy.txt'
DEPENDENCY_TAGS = (
    'depend',
    'build_depend',
    'build_export_depend',
    'buildtool_depend',
    'buildtool_export_depend',
    'exec_depend',
    'test_depend',
    'doc_depend',
)
# setup.py's install_requires -> the package.xml key that provides it; None: pip only,
# optional at run time (DAQP has no key; the dynamics QP falls back to proxsuite).
PYPI_TO_ROSDEP: dict[str, str | None] = {
    'setuptools': None,  # the build's, provided by colcon / ament_python
    'numpy': 'python3-numpy',
    'scipy': 'python3-scipy',
    'pin': 'pinocchio',
    'proxsuite': 'proxsuite',
    'daqp': None,
    'crocoddyl': 'crocoddyl',
    'qpsolvers': 'python3-qpsolvers-pip',
    'pybullet': 'python3-pybullet-pip',
    'pyyaml': 'python3-yaml',
    'matplotlib': 'python3-matplotlib',
    'tqdm': 'python3-tqdm',
    'psutil': 'python3-psutil',
    'numba': 'python3-numba',
    'mcap': 'mcap-ros2-support',  # which depends on it
    'mcap-ros2-support': 'mcap-ros2-support',
}


def dependency_keys(package_xml: Path) -> list[str]:
    """Every dependency key of a format-3 package.xml, in file order."""
    root = ET.parse(package_xml).getroot()
    assert root.tag == 'package' and root.get('format') == '3'
    return [
        (element.text or '').strip()
        for element in root
        if isinstance(element.tag, str) and element.tag in DEPENDENCY_TAGS
    ]


def resolvable_keys(snapshot: Path) -> set[str]:
    """The keys of the snapshot file (comments and blank lines skipped)."""
    lines = (line.strip() for line in snapshot.read_text().splitlines())
    return {line for line in lines if line and not line.startswith('#')}


def unknown_keys(package_xml: Path, snapshot: Path) -> list[str]:
    """The dependency keys of ``package_xml`` that the snapshot does not resolve."""
    known = resolvable_keys(snapshot)
    return [key for key in dependency_keys(package_xml) if key not in known]


def install_requires() -> list[str]:
    """setup.py's ``install_requires`` distribution names (lower case, no version)."""
    tree = ast.parse((ROOT / 'setup.py').read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.keyword) and node.arg == 'install_requires':
            requirements = ast.literal_eval(node.value)
            break
    else:
        raise AssertionError('setup.py has no install_requires')
    names = []
    for requirement in requirements:
        name = requirement
        for separator in ('>', '<', '=', '!', '~', ';', '['):
            name = name.split(separator)[0]
        names.append(name.strip().lower())
    return names


needs_snapshot = pytest.mark.skipif(
    not SNAPSHOT.is_file(), reason=f'no rosdep key snapshot at {SNAPSHOT.name}'
)


@needs_snapshot
def test_every_dependency_key_resolves_for_jazzy() -> None:
    """Every dependency of package.xml is a key that resolves for Jazzy (the snapshot)."""
    keys = dependency_keys(PACKAGE_XML)
    assert keys, 'package.xml lists no dependencies'
    assert unknown_keys(PACKAGE_XML, SNAPSHOT) == []
    assert len(keys) == len(set(keys)), 'a key is listed twice'


@needs_snapshot
def test_the_check_rejects_a_key_that_does_not_resolve(tmp_path: Path) -> None:
    """Control: the same check on a copy of package.xml with the old, unresolvable keys
    added reports exactly those keys."""
    bogus = ['python3-daqp-pip', 'python3-proxsuite-pip']
    text = PACKAGE_XML.read_text()
    extra = ''.join(f'  <exec_depend>{key}</exec_depend>\n' for key in bogus)
    copy = tmp_path / 'package.xml'
    copy.write_text(text.replace('  <export>', extra + '  <export>'))
    assert unknown_keys(copy, SNAPSHOT) == bogus


def test_package_xml_agrees_with_setup_py() -> None:
    """Same name and version as setup.py, and every Python runtime dependency of setup.py
    has its rosdep key in package.xml (or is one of the documented pip-only ones)."""
    root = ET.parse(PACKAGE_XML).getroot()
    setup_text = (ROOT / 'setup.py').read_text()
    assert root.findtext('name') == 'uosc_ros' and "PACKAGE = 'uosc_ros'" in setup_text
    assert f"version='{root.findtext('version')}'" in setup_text
    keys = set(dependency_keys(PACKAGE_XML))
    requires = install_requires()
    unmapped = [name for name in requires if name not in PYPI_TO_ROSDEP]
    assert unmapped == [], f'add these to PYPI_TO_ROSDEP and package.xml: {unmapped}'
    missing = [
        (name, PYPI_TO_ROSDEP[name])
        for name in requires
        if PYPI_TO_ROSDEP[name] is not None and PYPI_TO_ROSDEP[name] not in keys
    ]
    assert missing == []
    assert root.findtext('export/build_type') == 'ament_python'


# The extras of setup.py -> the rosdep keys a ROS user would need for them (checked against
# the snapshot: none resolves, so they stay pip-only and out of package.xml).
EXTRA_KEYS = {'cluster': ('python3-dask', 'python3-distributed', 'python3-dask-pip',
                          'python3-distributed-pip')}  # fmt: skip


def extras_require() -> dict[str, list[str]]:
    """setup.py's ``extras_require``."""
    for node in ast.walk(ast.parse((ROOT / 'setup.py').read_text())):
        if isinstance(node, ast.keyword) and node.arg == 'extras_require':
            value: dict[str, list[str]] = ast.literal_eval(node.value)
            return value
    return {}


@needs_snapshot
def test_the_cluster_extra_is_pip_only_because_jazzy_has_no_key_for_dask() -> None:
    """``pip install uosc_ros[cluster]`` brings Dask; no key for Dask resolves for Jazzy,
    so package.xml cannot list it (the serial path runs without it, and says how to get it)."""
    extras = extras_require()
    assert set(extras) == set(EXTRA_KEYS)
    assert any(r.startswith('dask[distributed]') for r in extras['cluster'])
    known = resolvable_keys(SNAPSHOT)
    assert [k for k in EXTRA_KEYS['cluster'] if k in known] == []
    assert not any('dask' in k or 'distributed' in k for k in dependency_keys(PACKAGE_XML))
