"""The arms an experiment can run on, as data: URDF, joints, hand frame.

A scenario names its arm (``robot: coman`` by default, or ``panda``); the experiment loop
builds the controller's model, its configuration and the emulated pybullet arm from the
:class:`RobotDescription` of that name, so the same core path runs on either arm.

- ``coman``: the packaged COMAN+ right arm (``urdf/coman_plus_right_arm.urdf``), hand frame
  ``RBall``.
- ``panda``: the Franka Emika Panda of example-robot-data (``panda_description/urdf/
  panda.urdf``), joints ``panda_joint1`` … ``panda_joint7``, hand frame ``panda_hand``, as a
  copy of that URDF with the two finger joints made fixed at 0 (a rigid hand: what
  ``RobotModel`` makes of them when it locks them) and without visual and collision
  elements (their meshes are ``package://`` paths pybullet cannot resolve), written once to
  the per-user cache directory. The controller's model, pybullet and TSID all load that one
  copy, so all three see the same 7-joint arm.
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import os
import xml.etree.ElementTree as ElementTree
from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

from uosc_ros.config import COMAN_JOINTS
from uosc_ros.errors import ConfigError
from uosc_ros.model import RobotModel
from uosc_ros.resources import urdf_path

PANDA_JOINTS: tuple[str, ...] = tuple(f'panda_joint{i}' for i in range(1, 8))
PANDA_URDF = 'cmeel.prefix/share/example-robot-data/robots/panda_description/urdf/panda.urdf'


@dataclass(frozen=True)
class RobotDescription:
    """One arm of the experiments.

    :param name: the name scenarios use (``robot:``).
    :param joints: the controlled joints, in the order of every array.
    :param hand_frame: the frame of the 3-D hand task (a link of the URDF, for pybullet too).
    :param urdf: returns the URDF of the arm (controller's model, pybullet and TSID).
    :param packaged: the package's own arm: its configuration needs no URDF override.
    """

    name: str
    joints: tuple[str, ...]
    hand_frame: str
    urdf: Callable[[], Path]
    packaged: bool = False

    def controller_overrides(self) -> dict[str, Any]:
        """``ControllerConfig`` overrides that select this arm ({} for the packaged one)."""
        if self.packaged:
            return {}
        return {'urdf': str(self.urdf()), 'joints': list(self.joints),
                'ee_frame': self.hand_frame}  # fmt: skip

    def model(self) -> RobotModel:
        """The controller's model of this arm."""
        return RobotModel(self.urdf(), self.hand_frame, list(self.joints))


def panda_urdf() -> Path:
    """example-robot-data's ``panda.urdf``.

    :raises ConfigError: example-robot-data is not installed.
    """
    try:
        path = importlib.metadata.distribution('example-robot-data').locate_file(PANDA_URDF)
    except importlib.metadata.PackageNotFoundError as exc:
        raise ConfigError('the panda arm needs the example-robot-data package') from exc
    return Path(str(path))


def panda_rigid_hand_urdf() -> Path:
    """A copy of ``panda.urdf`` with the finger joints fixed and no visual or collision
    elements (module docstring), written once per content to the per-user cache."""
    source = panda_urdf()
    tree = ElementTree.parse(source)
    for joint in tree.getroot().iter('joint'):
        if joint.get('name') not in PANDA_JOINTS and joint.get('type') != 'fixed':
            joint.set('type', 'fixed')
    for link in tree.getroot().iter('link'):
        for tag in ('visual', 'collision'):
            for element in link.findall(tag):
                link.remove(element)
    text = ElementTree.tostring(tree.getroot(), encoding='unicode')
    digest = hashlib.sha256(text.encode()).hexdigest()[:12]
    home = Path.home()
    cache = Path(os.environ.get('XDG_CACHE_HOME', home / '.cache')) / 'uosc_ros' / 'urdf'
    path = cache / f'panda_rigid_hand_{digest}.urdf'
    if not path.is_file():
        cache.mkdir(parents=True, exist_ok=True)
        partial = path.with_suffix(f'.{os.getpid()}.tmp')
        partial.write_text(text)
        partial.replace(path)  # atomic: a concurrent run reads the whole file or none
    return path


ROBOTS: dict[str, RobotDescription] = {
    'coman': RobotDescription('coman', COMAN_JOINTS, 'RBall', urdf_path, packaged=True),
    'panda': RobotDescription('panda', PANDA_JOINTS, 'panda_hand', panda_rigid_hand_urdf),
}


def robot_description(name: str) -> RobotDescription:
    """The arm called ``name``.

    :raises ConfigError: no such arm.
    """
    try:
        return ROBOTS[name]
    except KeyError:
        raise ConfigError(f'unknown robot {name!r}; known: {sorted(ROBOTS)}') from None


@lru_cache(maxsize=4)
def arm_model(name: str) -> RobotModel:
    """The controller's model of the arm ``name``, built once per process (a grid task's
    worker builds it where it runs instead of receiving it)."""
    return robot_description(name).model()
