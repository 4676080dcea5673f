"""Offscreen RGB snapshots of a pybullet client (the experiments' pictures of the arm)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pybullet as pb
from numpy.typing import NDArray


def render_client(
    client: int,
    width: int = 320,
    height: int = 240,
    target: Sequence[float] = (0.05, -0.25, 0.95),
    distance: float = 1.4,
    yaw: float = 60.0,
    pitch: float = -15.0,
    fov: float = 50.0,
) -> NDArray[np.uint8]:
    """An RGB snapshot (height × width × 3, uint8) from pybullet's offscreen renderer.

    :param target: point the camera looks at [m]; ``distance`` [m], ``yaw``, ``pitch``
        [deg] place the camera around it; ``fov`` [deg] vertical field of view.
    """
    view = pb.computeViewMatrixFromYawPitchRoll(
        list(target), distance, yaw, pitch, 0.0, 2, physicsClientId=client
    )
    projection = pb.computeProjectionMatrixFOV(
        fov, width / height, 0.05, 10.0, physicsClientId=client
    )
    _, _, rgba, _, _ = pb.getCameraImage(
        width, height, view, projection, renderer=pb.ER_TINY_RENDERER, physicsClientId=client
    )
    image = np.asarray(rgba, dtype=np.uint8).reshape(height, width, 4)
    return np.ascontiguousarray(image[:, :, :3])
