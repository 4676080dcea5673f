"""The supervisor's transition ramp and final guard, compiled (see :mod:`uosc_ros.supervision`)."""

from __future__ import annotations

import numpy as np

from uosc_ros.jit import kernel


def _ramp_example() -> tuple[object, ...]:
    z = np.zeros(7)
    limits = (np.full(7, -1.0), np.ones(7))
    return z, z.copy(), limits, np.zeros(7, np.bool_), (True, 1.0), z.copy()


@kernel(example=_ramp_example)
def ramp_torque(
    target: np.ndarray,
    last: np.ndarray,
    limits: tuple[np.ndarray, np.ndarray],
    unactuated: np.ndarray,
    ramp: tuple[bool, float],
    out: np.ndarray,
) -> tuple[bool, bool]:
    """out = clip(target) (zero if ``target`` is not finite); while ramping it moves from
    ``last`` by at most ``max_step`` per entry, and the ramp ends once every entry is within
    ``max_step``; then exactly 0 on un-actuated joints, clipped again; ``last`` = out.

    ``limits`` = (lower, upper), ``ramp`` = (ramping, max_step [N·m]). Returns (ramping, out
    differs from target in some entry).
    """
    lower, upper = limits
    ramping, max_step = ramp
    n = target.shape[0]
    finite = True
    for i in range(n):
        if not np.isfinite(target[i]):
            finite = False
    for i in range(n):
        value = target[i] if finite else 0.0
        if value < lower[i]:
            value = lower[i]
        if value > upper[i]:
            value = upper[i]
        out[i] = value
    if ramping:
        caught_up = True
        for i in range(n):
            if not abs(out[i] - last[i]) <= max_step:
                caught_up = False
        if caught_up:
            ramping = False
        else:
            for i in range(n):
                delta = out[i] - last[i]
                if delta < -max_step:
                    delta = -max_step
                if delta > max_step:
                    delta = max_step
                out[i] = last[i] + delta
    for i in range(n):
        if unactuated[i]:
            out[i] = 0.0
    finite = True
    for i in range(n):
        if not np.isfinite(out[i]):
            finite = False
    changed = False
    for i in range(n):
        value = out[i] if finite else 0.0
        if value < lower[i]:
            value = lower[i]
        if value > upper[i]:
            value = upper[i]
        out[i] = value
        last[i] = value
        if value != target[i]:
            changed = True
    return ramping, changed
