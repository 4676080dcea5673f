"""Random pushes at the hand (Fig. 4c): seeded, one every ``period`` ± ``jitter`` seconds."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from uosc_ros.experiments.scenarios import PushSpec


@dataclass(frozen=True)
class Push:
    """A constant force at the hand from ``t_on`` to ``t_off`` [s, s, N]."""

    t_on: float
    t_off: float
    force: np.ndarray


def push_schedule(spec: PushSpec | None, t_fail: float, t_end: float) -> list[Push]:
    """The seeded pushes of a run: magnitudes U(lo, hi), directions uniform on the sphere.

    From ``t_fail + start`` on, one every ``duration + period ± jitter`` seconds; the last
    one ends at least ``period`` before ``t_end``, so the recovery is seen.
    """
    if spec is None:
        return []
    rng = np.random.default_rng(spec.seed)
    pushes = []
    t = t_fail + spec.start
    while t + spec.duration <= t_end - spec.period:
        direction = rng.normal(size=3)
        if spec.horizontal:
            direction[2] = 0.0
        direction /= np.linalg.norm(direction)
        magnitude = rng.uniform(*spec.magnitude)
        pushes.append(Push(t, t + spec.duration, magnitude * direction))
        t += spec.duration + spec.period + rng.uniform(-spec.jitter, spec.jitter)
    return pushes


def active_push(pushes: Sequence[Push], t: float) -> int:
    """Index of the push acting at time t, or -1."""
    for j, push in enumerate(pushes):
        if push.t_on <= t < push.t_off:
            return j
    return -1
