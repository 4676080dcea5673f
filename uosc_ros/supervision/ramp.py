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


RESTORE_TICKS = 100  # the longest a restore's blend lasts [ticks]


class RestoreBlend:
    """The return to the law when joints are actuated again (restored by the drives,
    released by ``reset``): the law's torque changes at once on every joint (the reaction to
    the failure and the nominal law differ by up to ~15 N·m, a restored joint returns from
    its 0 N·m). At the first tick after it the difference Δ = τ_sent − τ_law is taken, and
    the command is τ_law + Δ (n − i) / n at the i-th tick, n = ⌈max |Δ| / step⌉ ≤
    ``RESTORE_TICKS``: each tick moves by at most ``step`` more than the law itself, and
    the blend ends after n ticks whatever the law does. A decaying offset, not a rate
    limit: a rate limit on a moving arm may never catch up with a law whose torque changes
    faster, and a lagging torque in the loop destabilises the arm (seen in the false-alarm
    run: a restore during the triangle under ``dynamics_qp`` behind such a ramp, the healthy
    arm thrashing at 20–38 rad/s); the offset leaves the law's feedback as it is."""

    def __init__(self, k: int) -> None:
        self._offset = np.zeros(k)
        self._pending = False
        self._ticks = 0  # n
        self._left = 0  # ticks of the blend still to run

    @property
    def active(self) -> bool:
        return self._pending or self._left > 0

    def start(self) -> None:
        """Blend from the next tick on."""
        self._pending = True

    def shape(self, target: np.ndarray, last: np.ndarray, step: float, out: np.ndarray) -> None:
        """``out`` = the law's ``target`` plus this tick's share of Δ; ``last`` is the torque
        sent at the tick before, ``step`` [N·m] the largest extra change per tick."""
        if self._pending:
            np.subtract(last, target, out=self._offset)
            largest = float(np.max(np.abs(self._offset), initial=0.0))
            self._ticks = min(max(int(np.ceil(largest / max(step, 1e-12))), 1), RESTORE_TICKS)
            self._left = self._ticks
            self._pending = False
        self._left -= 1
        np.multiply(self._offset, self._left / self._ticks, out=out)
        out += target
