"""The slowly varying load at the hand (a payload, a tool, a cable), estimated from the
decision signal and taken out of it before the isolation.

An unmodelled mass m at the hand adds Jᵀ F_load, F_load = (0, 0, −m g), to the momentum
residual in every posture. Where a posture loads one healthy joint against its command,
that row alone is over its threshold and looks like a drive delivering part of its torque;
where too few other rows carry the load's signature (a failed joint and one on a stop left
out), the hand-force explanation of ``isolation`` cannot win. A load is steady, a push and a
failure are not, so the load is what stays of the hand force over seconds:

    F̄ ← F̄ + (dt / T) F̂,   F̂ = argmin_F Σ_i∈evidence ((z_i − (Jᵀ F̄)_i − (Jᵀ F)_i) / θ_i)²

on the ticks whose residual, once F̄ is taken out, is explained by a hand force or by
nothing (``QUIET``, ``EXTERNAL_FORCE``) on at least ``min_evidence_rows`` evidence rows
that see every direction of F (``MIN_EIGENVALUE``); on every other tick (one naming a
joint, an unexplained one, an impact hold, too few rows, a posture whose evidence rows
hardly see one direction — an arm resting on a stop with the wrist rows left) F̄ holds.
One tick's |F̂| and |F̄| are at most ``max_hand_load``. The isolation decides on z − Jᵀ F̄.
In world coordinates F̄ is the same whatever the posture, so a load learnt before a
failure still explains its share of the residual after the arm has fallen into a new
posture.

What this costs: a push lasting t_p moves F̄ by t_p / T of its force (then decays back over
T while the residual is quiet); the residual of a silent failure still under its threshold
(before it is seen) is absorbed at the same rate — with T = ``hand_load_time`` (5 s) and the
detector's 13–375 ms delays, under 8 % of it.
"""

from __future__ import annotations

import numpy as np

from uosc_ros.config.detection import DetectionConfig
from uosc_ros.detection import load_kernels
from uosc_ros.detection.isolation import ResidualPattern

_LEARNS = (ResidualPattern.QUIET, ResidualPattern.EXTERNAL_FORCE)
# [1/N²] the least the evidence rows must see every direction of F (the smallest eigenvalue
# of J W² Jᵀ, W = diag(1/θ)): 0.006 at q₀ with every row, 0 with the wrist rows alone (the
# hand's point lies on the wrist's axes); under it one tick's fit of a quiet residual can
# be hundreds of newtons along the unseen direction.
MIN_EIGENVALUE = 2e-3


class HandLoad:
    """F̄ [N] of the module docstring, with its update and its removal from z.

    :param config: ``hand_load_time`` T [s] (0: no estimate), ``max_hand_load`` [N],
        ``min_evidence_rows``.
    :param dt: control period [s].
    """

    def __init__(self, config: DetectionConfig, dt: float) -> None:
        self.force = np.zeros(3)  # F̄ [N], world frame
        time_constant = config.hand_load_time
        self._rate = 0.0 if time_constant == 0.0 else min(dt / time_constant, 1.0)
        self._settings = (
            int(config.min_evidence_rows),
            MIN_EIGENVALUE,
            self._rate,
            float(config.max_hand_load),
        )
        self._fit = np.zeros(3)

    def reset(self) -> None:
        """Forget the load (a restart of the detector)."""
        self.force[:] = 0.0

    def remove(self, z_raw: np.ndarray, jac: np.ndarray, out: np.ndarray) -> np.ndarray:
        """out = z_raw − Jᵀ F̄ (``jac``: the hand's 3 × k position Jacobian)."""
        load_kernels.remove_load(z_raw, jac, self.force, out)
        return out

    def learn(
        self,
        pattern: ResidualPattern,
        z: np.ndarray,
        threshold: np.ndarray,
        jac: np.ndarray,
        evidence: np.ndarray,
    ) -> None:
        """One step of F̄ from this tick's decision signal ``z`` (F̄ already taken out), its
        pattern, thresholds and evidence rows (``load_kernels.learn_load``)."""
        if self._rate == 0.0 or pattern not in _LEARNS:
            return
        load_kernels.learn_load(z, threshold, jac, evidence, self._settings, self.force, self._fit)
