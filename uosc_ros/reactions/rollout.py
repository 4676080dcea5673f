"""Rollouts: a controller closing the loop on its own model, to predict a reaction's error."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from uosc_ros.core.controller import ControllerCore
from uosc_ros.types import TaskTarget

ROLLOUT_DT = 1e-3  # [s] control tick of the rollouts that choose the reaction


def rollout_error(
    core: ControllerCore,
    q: np.ndarray,
    v: np.ndarray,
    targets: Callable[[float], TaskTarget],
    t0: float,
    duration: float,
    dt: float = ROLLOUT_DT,
) -> float:
    """RMS hand error [m] of ``core`` closing the loop on its own model for ``duration``.

    The arm is Pinocchio's ABA under the core's torque, integrated with semi-implicit Euler
    at ``dt``. A joint that reaches a position limit is put on it and stopped by an
    inelastic impact (each step, before the positions move, while it rests there): the
    joint-space impulse e_i λ with λ = −q̇_i/(A⁻¹)_ii, so the whole arm's velocity changes
    by A⁻¹e_i λ (the stop's reaction through the inertia coupling), not the joint's alone.
    ``core`` must already hold its fault mask and its reaction source; its state and its
    solvers' warm starts are overwritten.
    """
    model = core.model
    lower, upper = model.limits.lower, model.limits.upper
    q, v = np.array(q, dtype=float), np.array(v, dtype=float)
    n = max(int(round(duration / dt)), 1)
    total = 0.0
    for i in range(n):
        t = t0 + i * dt
        target = targets(t)
        out = core.step(q, v, target, stamp=t)
        total += float(np.sum((out.x - target.x) ** 2))
        v += dt * model.forward_dynamics(q, v, out.tau)
        _stop_impacts(core.state.A, q, v, lower, upper)  # resting on a stop: before q moves
        q += dt * v
        if np.any(q < lower) or np.any(q > upper):  # arriving at a stop
            np.clip(q, lower, upper, out=q)
            _stop_impacts(core.state.A, q, v, lower, upper)
    return float(np.sqrt(total / n))


def _stop_impacts(
    A: np.ndarray, q: np.ndarray, v: np.ndarray, lower: np.ndarray, upper: np.ndarray
) -> None:
    """Inelastic impacts of the joints on a stop and moving into it, in place on v."""
    for j in np.flatnonzero(((q <= lower) & (v < 0.0)) | ((q >= upper) & (v > 0.0))):
        column = np.linalg.solve(A, np.eye(q.shape[0])[j])
        v -= column * (v[j] / column[j])
