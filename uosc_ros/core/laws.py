"""The control laws the core switches between, behind one interface (:class:`ControlLaw`).

``gravity`` (Γ = Sᵀ S̄ᵀ(b + g), the free swing of Fig. 2) and ``osc`` (eq. 16 with ẍ* of
eq. 11) are closed forms on the OSC terms; ``qp`` (:class:`uosc_ros.task_qp.solver.TaskQp`,
eq. 28–31) and ``dynamics_qp`` (:class:`uosc_ros.dynamics_qp.solver.DynamicsQp`) are QPs.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from uosc_ros.osc.terms import OscTerms, UnderactuatedOsc
from uosc_ros.types import RobotState, SolveResult, SolveStatus


class ControlLaw(Protocol):
    """One tick of a control law; never raises (a failure is a FALLBACK result)."""

    def solve(
        self,
        state: RobotState,
        terms: OscTerms,
        x_dd_ref: np.ndarray,
        q_dd_null: np.ndarray,
        posture_weight: float | None = None,
    ) -> SolveResult:
        """The torque for this tick. ``posture_weight``: the weight of the posture task q̈₀
        this tick, for the laws that weigh it (None: the configured one)."""
        ...

    def reset(self) -> None:
        """Forget every warm start (solver state carried from tick to tick)."""
        ...


class GravityLaw:
    """Γ = Sᵀ S̄ᵀ (b + g): gravity and Coriolis compensation through the actuated joints."""

    def solve(
        self,
        state: RobotState,
        terms: OscTerms,
        x_dd_ref: np.ndarray,
        q_dd_null: np.ndarray,
        posture_weight: float | None = None,
    ) -> SolveResult:
        raw = terms.bias_torque.copy()
        return SolveResult(raw, raw, np.zeros_like(x_dd_ref), SolveStatus.SOLVED)

    def reset(self) -> None:
        pass


class Eq16Law:
    """Γ of eq. 16 for the reference ẍ* (uosc_ros.osc)."""

    def __init__(self, osc: UnderactuatedOsc) -> None:
        self.osc = osc

    def solve(
        self,
        state: RobotState,
        terms: OscTerms,
        x_dd_ref: np.ndarray,
        q_dd_null: np.ndarray,
        posture_weight: float | None = None,
    ) -> SolveResult:
        raw = self.osc.torque(terms, x_dd_ref, q_dd_null)
        return SolveResult(raw, raw, x_dd_ref, SolveStatus.SOLVED)

    def reset(self) -> None:
        pass
