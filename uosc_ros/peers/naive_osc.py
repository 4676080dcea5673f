"""The "naive Python" peer: eq. 16 written the textbook way, for comparison only.

Same control law and conventions as ``uosc_ros.osc`` (the misprint of eq. 16 fixed to
Λ̂ ẍ*, acceleration-level null-space torque Γ_a,0 = S̄ᵀ A q̈₀, q̈* = J̄ ẍ* in eq. 25), but
every inverse is an explicit ``np.linalg.inv``, every matrix a fresh array, S a dense
selection matrix, and nothing is factorised once and reused: what a first implementation
looks like. It is what the benchmark's "naive NumPy" row times, and the tests check that
it gives the torque of :class:`uosc_ros.osc.UnderactuatedOsc`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from uosc_ros.config import COMAN_JOINTS
from uosc_ros.controller import TaskTarget
from uosc_ros.errors import ConfigError
from uosc_ros.resources import urdf_path


@dataclass
class NaiveOutput:
    """One tick of the naive controller [N·m, m/s²]."""

    tau: np.ndarray  # clipped, zero on failed joints
    tau_raw: np.ndarray  # eq. 16 before clipping
    x_dd_ref: np.ndarray  # ẍ*, eq. 11
    x_a: np.ndarray  # eq. 25 terms
    x_u1: np.ndarray
    x_u2: np.ndarray
    jdot_qdot: np.ndarray


class NaiveOsc:
    """Eq. 11, 4–16 and 25 with explicit inverses; Pinocchio for A, b, g, J, J̇q̇.

    :param urdf: URDF (default: the packaged arm); its moving joints must be ``joints``.
    :param kp: [1/s²], ``kv`` [1/s]: eq. 11; ``kvj`` [1/s], ``kpj`` [1/s²]: null space.
    :param posture: posture of the null-space task; None means the first measured q.
    """

    def __init__(
        self,
        urdf: str | Path | None = None,
        joints: Sequence[str] = COMAN_JOINTS,
        ee_frame: str = 'RBall',
        kp: float = 400.0,
        kv: float = 40.0,
        kvj: float = 40.0,
        kpj: float = 0.0,
        posture: Sequence[float] | None = None,
    ) -> None:
        self.model = pin.buildModelFromUrdf(str(urdf or urdf_path()))
        if list(self.model.names)[1:] != list(joints):
            raise ConfigError(f'the URDF joints {list(self.model.names)[1:]} are not {joints}')
        self.data = self.model.createData()
        self.frame = self.model.getFrameId(ee_frame)
        self.kp, self.kv, self.kvj, self.kpj = kp, kv, kvj, kpj
        self.posture = None if posture is None else np.array(posture, dtype=float)
        self.effort = np.array(self.model.effortLimit, dtype=float)

    def step(
        self, q: np.ndarray, v: np.ndarray, target: TaskTarget, mask: Sequence[float] | np.ndarray
    ) -> NaiveOutput:
        """Torque of eq. 16 for measured (q, q̇), a target and a fault mask (1 = failed)."""
        model, data = self.model, self.data
        q = np.array(q, dtype=float)
        v = np.array(v, dtype=float)
        if self.posture is None:
            self.posture = q.copy()
        k = model.nv
        lwa = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED

        # Model: A (upper triangle from CRBA), b + g, g, J, J̇q̇, x, ẋ.
        M = pin.crba(model, data, q)
        A = np.triu(M) + np.triu(M, 1).T
        h = np.array(pin.nonLinearEffects(model, data, q, v))
        pin.forwardKinematics(model, data, q, v, np.zeros(k))
        pin.updateFramePlacements(model, data)
        jdot_qdot = np.array(
            pin.getFrameClassicalAcceleration(model, data, self.frame, lwa).linear
        )
        x = np.array(data.oMf[self.frame].translation)
        J = np.array(pin.computeFrameJacobian(model, data, q, self.frame, lwa))[:3]
        xd = J @ v

        # Selection of actuated joints (eq. 2).
        actuated = np.asarray(mask, dtype=float) == 0.0
        S = np.eye(k)[actuated]

        # Eq. 4–14, every inverse explicit.
        A_inv = np.linalg.inv(A)
        Lam = np.linalg.inv(J @ A_inv @ J.T)  # eq. 6
        Jbar = A_inv @ J.T @ Lam  # J̄ (k×3), eq. 7 transposed
        W = S @ A_inv @ S.T  # eq. 12
        W_inv = np.linalg.inv(W)
        Sbar_T = W_inv @ S @ A_inv  # S̄ᵀ, eq. 4
        Jhat = Jbar.T @ S.T  # Ĵ = J̄ᵀ Sᵀ
        Jhat_pinv = W_inv @ Jhat.T @ np.linalg.inv(Jhat @ W_inv @ Jhat.T)  # eq. 13
        N_T = np.eye(S.shape[0]) - Jhat_pinv @ Jhat  # eq. 14

        # References: eq. 11 and the null-space acceleration.
        x_dd_ref = self.kp * (target.x - x) + self.kv * (target.xd - xd) + target.xdd
        q_dd_0 = self.kpj * (self.posture - q) - self.kvj * v

        # Eq. 16 (Λ̂ ẍ*, acceleration-level Γ_a,0 = S̄ᵀ A q̈₀).
        gamma_0 = Sbar_T @ A @ q_dd_0
        gamma_a = Jhat_pinv @ Lam @ x_dd_ref + N_T @ gamma_0 + Sbar_T @ h
        tau_raw = S.T @ gamma_a
        tau = np.clip(tau_raw, -self.effort, self.effort)
        tau[~actuated] = 0.0

        # Eq. 25 with q̈* = J̄ ẍ*.
        StS = S.T @ S
        x_a = J @ StS @ Jbar @ x_dd_ref
        x_u1 = J @ (np.eye(k) - StS) @ Jbar @ x_dd_ref
        x_u2 = -J @ A_inv @ (np.eye(k) - S.T @ Sbar_T) @ h
        return NaiveOutput(tau, tau_raw, x_dd_ref, x_a, x_u1, x_u2, jdot_qdot)
