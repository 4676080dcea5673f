"""What the emulated arm's sensors report, and the checks of the vectors it is given."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uosc_ros.errors import ConfigError, MalformedInputError

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


@dataclass
class Measurement:
    """What the arm's sensors report after a step (arrays in joint order, owned copies)."""

    q: FloatArray  # [rad]
    v: FloatArray  # [rad/s]
    effort: FloatArray  # reported torque [N·m]: applied (saturated, × the fraction if failed,
    # brake if braked), or a silent failed drive's saturated command
    time: float  # [s] simulated time
    step: int  # number of physics steps since reset
    fresh: bool  # a fresh command was applied at the last step
    brakes: bool = False  # the watchdog brakes held the arm during the last step
    saturated: BoolArray = field(default_factory=lambda: np.zeros(0, dtype=bool))


def joint_vector(values: ArrayLike, length: int, name: str) -> FloatArray:
    """Return ``values`` as a finite float vector of ``length`` or raise MalformedInputError."""
    try:
        array = np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise MalformedInputError(f'{name}: not numeric ({exc})') from exc
    if array.shape != (length,):
        raise MalformedInputError(f'{name}: expected shape ({length},), got {array.shape}')
    if not np.isfinite(array).all():  # the method, not np.all: no Python-level wrapper
        raise MalformedInputError(f'{name}: contains NaN or inf')
    return array


def per_joint(value: float | Sequence[float], k: int, name: str) -> FloatArray:
    """Broadcast one value to k joints, or check that there are k values."""
    array = np.asarray(value, dtype=np.float64)
    if array.ndim == 0:
        return np.full(k, float(array))
    if array.shape != (k,):
        raise ConfigError(f'{name} must be one value or {k} values')
    return array.copy()
