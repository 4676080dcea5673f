"""A recovery plan as the core tracks it: knots, torques and the gains of its feedback law.

Made above the core (:mod:`uosc_ros.reactions.recovery_planner`: a box-FDDP plan to a static
equilibrium); here only what the 1 kHz law needs to evaluate the feedback law

    Γ = Γ_k − K_k ((q, q̇) − x_ref(t))        (Γ_e − K_∞ ((q, q̇) − x_e) after the end),

with x_ref linear between knots and the failed joints' torque exactly 0.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

KNOT_TOL = 1e-6  # [knots] (see RecoveryPlan.reference)


@dataclass(frozen=True)
class RecoveryPlan:
    """A solved plan: knots every ``dt`` from ``t0``; xs (N+1, 2k), us (N, k), gains (N, k, 2k)."""

    t0: float  # [s] time of the state it starts from
    dt: float  # [s]
    xs: np.ndarray  # (q, q̇) [rad, rad/s]
    us: np.ndarray  # Γ [N·m], exactly 0 on the failed joints
    gains: np.ndarray  # K_k [N·m/rad, N·m·s/rad], rows of failed joints 0
    unactuated: np.ndarray  # bool (k,)
    equilibrium: np.ndarray  # q_e [rad] (k,)
    hold_torque: np.ndarray  # Γ_e [N·m] (k,)
    hold_gain: np.ndarray  # K_∞ (k, 2k): the stationary LQR gain at (x_e, Γ_e)
    cost: float
    iterations: int
    solve_time: float  # [s] wall time, warm start and gains included
    converged: bool

    @property
    def knots(self) -> int:
        return int(self.us.shape[0])

    @property
    def t_end(self) -> float:
        return self.t0 + self.dt * self.knots

    def reference(self, t: float) -> tuple[int, np.ndarray]:
        """Knot index k of time t and the state reference x_ref(t) (linear between knots;
        before t0 the first state, after the end the last). A time within ``KNOT_TOL`` knots
        of a knot is that knot's: t0 + i·dt computed in floating point must give knot i, not
        the end of knot i − 1 with the torque of i − 1 (a rollout of the plan's own feedback law
        then leaves the plan)."""
        s = (t - self.t0) / self.dt
        k = int(min(max(np.floor(s + KNOT_TOL), 0), self.knots - 1))
        a = float(min(max(s - k, 0.0), 1.0))
        return k, (1.0 - a) * self.xs[k] + a * self.xs[k + 1]

    def nearest(
        self,
        q: np.ndarray,
        v: np.ndarray,
        tolerance: tuple[float, float],
        window: float,
        joints: np.ndarray | None = None,
    ) -> tuple[float, float]:
        """The τ ∈ [0, ``window``] (1 ms grid) whose reference x_ref(t0 + τ) is nearest to
        the arm's (q, q̇) in d = max(|Δq| / q_tol, |Δq̇| / q̇_tol) over ``joints`` (a bool
        mask; None: all), ``tolerance`` = (q_tol [rad], q̇_tol [rad/s]), and that distance
        d: (τ [s], d)."""
        q_tol, v_tol = tolerance
        n = q.shape[0]
        pick = np.ones(n, dtype=bool) if joints is None else np.asarray(joints, dtype=bool)
        best, best_tau = np.inf, 0.0
        for i in range(int(round(window / 1e-3)) + 1):
            tau = i * 1e-3
            _, x_ref = self.reference(self.t0 + tau)
            d = max(
                float(np.max(np.abs(q - x_ref[:n])[pick])) / q_tol,
                float(np.max(np.abs(v - x_ref[n:])[pick])) / v_tol,
            )
            if d < best:
                best, best_tau = d, tau
        return best_tau, best

    def distance(
        self,
        t: float,
        q: np.ndarray,
        v: np.ndarray,
        tolerance: tuple[float, float],
        joints: np.ndarray | None = None,
    ) -> float:
        """max(|Δq| / q_tol, |Δq̇| / q̇_tol) over ``joints`` (a bool mask; None: all) from
        the reference at t."""
        n = q.shape[0]
        pick = np.ones(n, dtype=bool) if joints is None else np.asarray(joints, dtype=bool)
        _, x_ref = self.reference(t)
        return max(
            float(np.max(np.abs(q - x_ref[:n])[pick])) / tolerance[0],
            float(np.max(np.abs(v - x_ref[n:])[pick])) / tolerance[1],
        )

    def feedback_torque(self, t: float, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Γ = Γ_k − K_k ((q, q̇) − x_ref(t)) [N·m] (k,), after the end Γ_e − K_∞((q, q̇) −
        x_e); exactly 0 on the failed joints, not clipped to the effort limits."""
        n = q.shape[0]
        dx = np.empty(2 * n)
        if t >= self.t_end:
            dx[:n] = q - self.equilibrium
            dx[n:] = v
            tau = self.hold_torque - self.hold_gain @ dx
        else:
            k, x_ref = self.reference(t)
            dx[:n] = q - x_ref[:n]
            dx[n:] = v - x_ref[n:]
            tau = self.us[k] - self.gains[k] @ dx
        tau[self.unactuated] = 0.0
        return tau
