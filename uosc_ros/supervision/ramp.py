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


RAMP_TICKS = 100  # the longest the rate ramp runs before the blend takes over [ticks]


class Transition:
    """The supervisor's transitions and its final guard (module :mod:`uosc_ros.supervision`).

    A transition (start-up from 0 N·m, control ↔ safe mode, a mode switch, a joint actuated
    again) starts the rate ramp: each tick the command moves towards the target by at most
    ``step`` until every joint has caught up (:func:`ramp_torque`). The ramp runs for at most
    ``RAMP_TICKS`` ticks: a law whose torque changes faster than the ramp on a moving arm is
    never caught up, and a rate-limited, lagging torque in the loop destabilises the arm
    (seen in the false-alarm run: a mode switch at the start of a triangle and a restore
    during one, the healthy arm thrashing at 20–38 rad/s behind a ramp that never ended).
    The blend then takes over: at its first tick the difference Δ = τ_sent − τ_target is
    taken (τ_target clipped to the limits) and the command is τ_target + Δ (n − i) / n at
    its i-th tick, n = ⌈max |Δ| / step⌉ ≤ (Γ_ub − Γ_lb) / step: a decaying offset that moves
    at most ``step`` per tick more than the law, leaves the law's feedback as it is and ends
    after n ticks whatever the law does. Between transitions the target passes
    through the guard unchanged.
    """

    def __init__(self, k: int, limits: tuple[np.ndarray, np.ndarray]) -> None:
        self.limits = limits
        self.last = np.zeros(k)  # the torque sent at the last tick; the arm starts at 0 N·m
        self.out = np.zeros(k)
        self.ramping = True  # the rate ramp runs (the start-up's from 0 N·m)
        self.changed = False  # the last apply changed its target (ramp, blend or guard)
        self._ramp_ticks = 0
        self._blended = np.zeros(k)
        self._offset = np.zeros(k)
        self._pending = False  # the blend starts at the next apply
        self._ticks = 0  # n
        self._left = 0  # ticks of the blend still to run

    @property
    def active(self) -> bool:
        """A ramp or a blend shapes the command."""
        return self.ramping or self._pending or self._left > 0

    def start(self) -> None:
        """A transition: the rate ramp from the next tick on."""
        self.ramping = True
        self._ramp_ticks = 0

    def apply(self, target: np.ndarray, step: float, unactuated: np.ndarray) -> np.ndarray:
        """The command for ``target`` [N·m] (``out``, also kept as ``last``): ramped or
        blended while a transition lasts, then guarded (clipped, 0 on ``unactuated``).

        ``step`` 0 (the same measurement again: the arm's time has not moved) during a
        transition holds the last command, a newly un-actuated joint at 0, and advances
        neither ramp nor blend; outside one the target passes the guard as on any tick."""
        target = np.asarray(target, dtype=np.float64)
        if step <= 0.0 and self.active:
            np.copyto(self.out, self.last)
            self.out[unactuated] = 0.0
            np.copyto(self.last, self.out)
            self.changed = not np.array_equal(self.out, target)
            return self.out
        if self.ramping:
            self._ramp_ticks += 1
            if self._ramp_ticks > RAMP_TICKS:  # the law outruns the ramp: the blend
                self.ramping, self._pending = False, True
        blending = self._pending or self._left > 0
        if blending:
            self._blend(target, step)
            target = self._blended
        self.ramping, self.changed = ramp_torque(
            target, self.last, self.limits, unactuated, (self.ramping, step), self.out
        )
        self.changed |= blending
        return self.out

    def _blend(self, target: np.ndarray, step: float) -> None:
        if self._pending:
            lower, upper = self.limits
            np.clip(target, lower, upper, out=self._offset)
            np.subtract(self.last, self._offset, out=self._offset)  # both inside the limits
            if not np.all(np.isfinite(self._offset)):
                self._offset[:] = 0.0  # a non-finite law: the guard's zero torque, unblended
            largest = float(np.max(np.abs(self._offset), initial=0.0))
            self._ticks = max(int(np.ceil(largest / max(step, 1e-12))), 1)
            self._left = self._ticks
            self._pending = False
        self._left -= 1
        np.multiply(self._offset, self._left / self._ticks, out=self._blended)
        self._blended += target
