"""The under-actuation rows and the hard stops of failed joints (see :mod:`uosc_ros.dynamics_qp`).

A failed joint i is free: (A q̈ + b + g)_i = 0 (eq. 1, 2). Resting on its hard stop and
driven further in, it is held by the stop instead: q̈_i = 0, with the stop's torque
(A q̈ + b + g)_i only pushing out of the limit. ``locked`` (int8, k) marks such a contact:
+1 upper stop, −1 lower stop, 0 free.
"""

from __future__ import annotations

import numpy as np

from uosc_ros.jit import kernel

STOP_TOL = 2e-3  # [rad] a passive joint this close to a limit may be resting on its stop
STOP_FORCE_TOL = 1e-9  # [N·m] a held stop whose torque is not beyond this lets go
K = 7  # size of the warm-up examples


def _rows_example() -> tuple[object, ...]:
    return (np.eye(K), np.zeros(K), np.array([K - 1]), np.zeros(K, dtype=np.int8),
            np.zeros((1, K)), np.zeros(1), np.zeros(K), np.zeros(K))  # fmt: skip


@kernel(example=_rows_example)
def under_actuation_rows(
    A: np.ndarray,
    h: np.ndarray,
    unactuated: np.ndarray,
    locked: np.ndarray,
    A_eq: np.ndarray,
    b_eq: np.ndarray,
    lo: np.ndarray,
    up: np.ndarray,
) -> None:
    """Equality row e of each un-actuated joint (indices ``unactuated``): (A q̈)_i = −(b + g)_i,
    or q̈_i = 0 when ``locked[i]``; its torque row (``lo``/``up``, the torque block) unbounded,
    or one-sided for a held stop (the stop pushes: ≤ −(b + g)_i at the upper stop, ≥ at
    the lower)."""
    k = A.shape[0]
    for e in range(unactuated.shape[0]):
        i = unactuated[e]
        lo[i] = -np.inf
        up[i] = np.inf
        if locked[i] == 0:
            for j in range(k):
                A_eq[e, j] = A[i, j]
            b_eq[e] = -h[i]
        else:
            for j in range(k):
                A_eq[e, j] = 0.0
            A_eq[e, i] = 1.0
            b_eq[e] = 0.0
            if locked[i] > 0:
                up[i] = -h[i]
            else:
                lo[i] = -h[i]


def _driven_example() -> tuple[object, ...]:
    z = np.zeros(K)
    return np.zeros(K, dtype=np.int8), np.array([K - 1]), z, z, z, z


@kernel(example=_driven_example)
def driven_into_stops(
    locked: np.ndarray,
    unactuated: np.ndarray,
    q: np.ndarray,
    q_dd: np.ndarray,
    hard_lower: np.ndarray,
    hard_upper: np.ndarray,
) -> bool:
    """Set ``locked`` to +1/−1 for each un-actuated joint (indices) within STOP_TOL of its
    upper/lower hard stop that ``q_dd`` drives further in; whether there is any."""
    found = False
    for e in range(unactuated.shape[0]):
        i = unactuated[e]
        if q[i] >= hard_upper[i] - STOP_TOL and q_dd[i] > 0.0:
            locked[i] = 1
            found = True
        elif q[i] <= hard_lower[i] + STOP_TOL and q_dd[i] < 0.0:
            locked[i] = -1
            found = True
    return found


def _held_example() -> tuple[object, ...]:
    z = np.zeros(K)
    return np.zeros(K, dtype=np.int8), np.ones(K, dtype=np.bool_), z, z, z


@kernel(example=_held_example)
def still_held(
    held: np.ndarray,
    unactuated: np.ndarray,
    q: np.ndarray,
    hard_lower: np.ndarray,
    hard_upper: np.ndarray,
) -> bool:
    """Clear the entries of ``held`` (+1 upper / −1 lower stop) whose joint is actuated again
    or has left that stop by more than STOP_TOL; whether any is left."""
    left = False
    for i in range(held.shape[0]):
        if held[i] > 0:
            on_stop = q[i] >= hard_upper[i] - STOP_TOL
        elif held[i] < 0:
            on_stop = q[i] <= hard_lower[i] + STOP_TOL
        else:
            continue
        if unactuated[i] and on_stop:
            left = True
        else:
            held[i] = 0
    return left


@kernel(example=lambda: (np.zeros(K, dtype=np.int8), np.eye(K), np.zeros(K), np.zeros(K)))
def stops_push(held: np.ndarray, A: np.ndarray, h: np.ndarray, q_dd: np.ndarray) -> bool:
    """Every held stop's torque (A q̈ + b + g)_i strictly out of its limit: below
    −STOP_FORCE_TOL at an upper stop, above +STOP_FORCE_TOL at a lower one (at zero the
    joint would rather leave the stop)."""
    for i in range(held.shape[0]):
        if held[i] == 0:
            continue
        force = h[i]
        for j in range(q_dd.shape[0]):
            force += A[i, j] * q_dd[j]
        if force * held[i] > -STOP_FORCE_TOL:
            return False
    return True
