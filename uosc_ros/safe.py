"""The package's safe command: what the arm gets whenever the control law cannot be trusted.

Every layer falls back to it (a QP that fails, a torque that is not finite, stale input in
the supervisor), so it lives below all of them.
"""

from __future__ import annotations

import numpy as np

from uosc_ros.types import Actuation, RobotState

SAFE_DAMPING = 10.0  # [1/s] acceleration-level joint damping of the safe torque


def safe_torque(
    state: RobotState, actuation: Actuation, lower: np.ndarray, upper: np.ndarray
) -> np.ndarray:
    """Gravity compensation plus joint damping on actuated joints, clipped to the limits.

    Γ_i = g_i − A_ii · SAFE_DAMPING · q̇_i on actuated joints, exactly 0 on the others: the
    safe state of the package (docs/reliability.md). Finite whenever the state is (callers
    check: a non-finite state gives a non-finite torque here).
    """
    tau = state.g - np.diag(state.A) * SAFE_DAMPING * state.v
    tau[actuation.unactuated] = 0.0
    np.clip(tau, lower, upper, out=tau)
    tau[actuation.unactuated] = 0.0
    return tau
