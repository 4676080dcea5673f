"""Warm starts and the stationary hold gain of the recovery plan (``recovery_planner``).

- :func:`cold_guess`: rest along the smoothstep path from q₀ to the equilibrium q_e, torque
  Γ_e (infeasible: FDDP closes the gaps);
- :func:`closed_loop_rollout`: the previous plan's feedback law rolled out on the plan's own model
  from the new x₀ (feasible and close to the optimum; None when it diverges);
- :func:`shifted_guess`: the previous plan shifted in time, with one gap at x₀;
- :func:`stationary_gain`: K_∞ of the discrete LQR at (x_e, Γ_e), the feedback law after the end.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy.linalg import solve_discrete_are

from uosc_ros.core.recovery_plan import RecoveryPlan

Guess = tuple[list[np.ndarray], list[np.ndarray], bool]  # xs, us, feasible
DIVERGED_SPEED = 4.0  # [× q̇_max] a rollout faster than this has diverged


def cold_guess(x0: np.ndarray, q_e: np.ndarray, u_e: np.ndarray, knots: int) -> Guess:
    """Rest along the smoothstep path from q₀ to q_e, torque Γ_e (infeasible)."""
    k = q_e.shape[0]
    s = np.linspace(0.0, 1.0, knots + 1)
    s = 3.0 * s**2 - 2.0 * s**3
    q0 = x0[:k]
    xs = [np.r_[q0 + si * (q_e - q0), np.zeros(k)] for si in s]
    xs[0] = x0.copy()
    return xs, [u_e.copy() for _ in range(knots)], False


def shifted_guess(warm: RecoveryPlan, x0: np.ndarray, t0: float, knots: int) -> Guess:
    """The previous plan's states and torques shifted to t₀ (x_e, Γ_e after its end), the
    first state replaced by x₀: a guess with one gap."""
    k, dt = warm.equilibrium.shape[0], warm.dt
    x_e = np.r_[warm.equilibrium, np.zeros(k)]
    xs, us = [x0.copy()], []
    for i in range(knots):
        t = t0 + i * dt
        j, _ = warm.reference(t)
        us.append(warm.us[j].copy() if t < warm.t_end else warm.hold_torque.copy())
        xs.append(warm.reference(t + dt)[1].copy() if t + dt < warm.t_end else x_e.copy())
    return xs, us, False


def closed_loop_rollout(
    problem: Any,
    warm: RecoveryPlan,
    x0: np.ndarray,
    t0: float,
    torque_box: tuple[np.ndarray, np.ndarray],
    velocity_limit: np.ndarray,
) -> Guess | None:
    """The previous plan's feedback law rolled out on the shooting problem's own models from x₀ at
    t₀ (its stationary hold law after its end), torques clipped to ``torque_box``; None
    if the state leaves ``DIVERGED_SPEED`` × the velocity limits or is not finite."""
    k = velocity_limit.shape[0]
    limit = DIVERGED_SPEED * np.r_[np.full(k, np.inf), velocity_limit]
    x = x0.copy()
    xs, us = [x], []
    for i, (model, data) in enumerate(
        zip(problem.runningModels, problem.runningDatas, strict=True)
    ):
        t = t0 + i * warm.dt
        u = np.clip(warm.feedback_torque(t, x[:k], x[k:]), *torque_box)
        model.calc(data, x, u)
        x = np.array(data.xnext)
        if not np.all(np.isfinite(x)) or np.any(np.abs(x) > limit):
            return None
        xs.append(x)
        us.append(u)
    return xs, us, True


def stationary_gain(
    model: Any, x_e: np.ndarray, u_e: np.ndarray, unactuated: np.ndarray
) -> np.ndarray | None:
    """K_∞ of the discrete LQR of an action model and its costs linearised at (x_e, Γ_e),
    over the actuated torques (Γ = Γ_e − K_∞(x − x_e)), rows of failed joints 0; None when
    the Riccati equation has no stabilising solution."""
    data = model.createData()
    model.calc(data, x_e, u_e)
    model.calcDiff(data, x_e, u_e)
    act = np.flatnonzero(~unactuated)
    A, B = np.array(data.Fx), np.array(data.Fu)[:, act]
    Q = np.array(data.Lxx)
    scale = max(float(np.max(np.abs(np.diag(Q)))), 1.0)
    Q = 0.5 * (Q + Q.T) + 1e-9 * scale * np.eye(A.shape[0])
    R = np.array(data.Luu)[np.ix_(act, act)] + 1e-12 * np.eye(act.size)
    S = np.array(data.Lxu)[:, act]
    try:
        P = solve_discrete_are(A, B, Q, R, s=S)
        K_a = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A + S.T)
    except (np.linalg.LinAlgError, ValueError):
        return None
    if not np.all(np.isfinite(K_a)) or np.max(np.abs(np.linalg.eigvals(A - B @ K_a))) >= 1.0:
        return None
    K = np.zeros((unactuated.size, A.shape[0]))
    K[act] = K_a
    return K
