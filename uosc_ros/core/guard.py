"""The last word on every torque the core returns: finite, within limits, 0 where un-actuated."""

from __future__ import annotations

import numpy as np

from uosc_ros.jit import kernel

SATURATION_TOL = 1e-9  # [N·m] a raw torque beyond its limit by more than this is saturated


def _guard_example() -> tuple[object, ...]:
    z = np.zeros(7)
    return z, z, (np.full(7, -1.0), np.ones(7)), np.zeros(7, np.bool_), np.zeros(7)


@kernel(example=_guard_example)
def guard_torque(
    tau: np.ndarray,
    raw: np.ndarray,
    limits: tuple[np.ndarray, np.ndarray],
    unactuated: np.ndarray,
    out: np.ndarray,
) -> tuple[bool, bool]:
    """out = clip(tau, lower, upper), exactly 0 on un-actuated joints.

    ``tau`` is the law's command (a QP's is clipped already), ``raw`` the same before any
    clipping, ``limits`` = (lower, upper). Returns (finite, saturated): ``saturated`` when
    some actuated joint's raw torque is beyond its limit by more than SATURATION_TOL; when
    ``tau`` is not finite ``out`` is left for the caller.
    """
    lower, upper = limits
    for i in range(tau.shape[0]):
        if not np.isfinite(tau[i]):
            return False, False
    saturated = False
    for i in range(tau.shape[0]):
        value = min(max(tau[i], lower[i]), upper[i])
        out[i] = 0.0 if unactuated[i] else value
        if not unactuated[i] and (
            raw[i] > upper[i] + SATURATION_TOL or raw[i] < lower[i] - SATURATION_TOL
        ):
            saturated = True
    return True, saturated
