"""The "naive Python" peer: eq. 16 written the textbook way, for comparison only.

The package's executable specification (:mod:`uosc_ros.osc.spec`: every inverse an
explicit ``np.linalg.inv``, S a dense selection matrix, nothing factorised once and reused)
on Pinocchio's A, b + g, J and J̇q̇ recomputed from scratch every tick: what a first
implementation looks like. It is what the benchmark's "naive NumPy" row times, and it is an
:class:`~uosc_ros.types.Controller` like the core and TSID.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from uosc_ros.config import COMAN_JOINTS
from uosc_ros.errors import ConfigError
from uosc_ros.osc import spec as eq
from uosc_ros.resources import urdf_path
from uosc_ros.types import ControllerStep, Decomposition, TaskTarget


@dataclass(frozen=True)
class NaiveGains:
    """Eq. 11 (``kp`` [1/s²], ``kv`` [1/s]) and the null space (``kvj`` [1/s], ``kpj`` [1/s²])."""

    kp: float = 400.0
    kv: float = 40.0
    kvj: float = 40.0
    kpj: float = 0.0


@dataclass
class NaiveOutput:
    """One tick of the naive controller [N·m, m/s²]."""

    tau: np.ndarray  # clipped, zero on failed joints
    tau_raw: np.ndarray  # eq. 16 before clipping
    x_dd_ref: np.ndarray  # ẍ*, eq. 11
    decomposition: Decomposition  # eq. 25 and the prediction for tau


class NaiveOsc:
    """Eq. 11, 4–16 and 25 with explicit inverses; Pinocchio for A, b, g, J, J̇q̇.

    :param urdf: URDF (default: the packaged arm); its moving joints must be ``joints``.
    :param posture: posture of the null-space task; None means the first measured q.
    """

    def __init__(
        self,
        urdf: str | Path | None = None,
        joints: Sequence[str] = COMAN_JOINTS,
        ee_frame: str = 'RBall',
        gains: NaiveGains | None = None,
        posture: Sequence[float] | None = None,
    ) -> None:
        self.model = pin.buildModelFromUrdf(str(urdf or urdf_path()))
        if list(self.model.names)[1:] != list(joints):
            raise ConfigError(f'the URDF joints {list(self.model.names)[1:]} are not {joints}')
        self.data = self.model.createData()
        self.frame = self.model.getFrameId(ee_frame)
        self.gains = gains or NaiveGains()
        self.posture = None if posture is None else np.array(posture, dtype=float)
        self.effort = np.array(self.model.effortLimit, dtype=float)

    def compute(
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
        # Model: A (upper triangle from CRBA), b + g, J, J̇q̇, x, ẋ.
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
        failed = np.asarray(mask, dtype=float) != 0.0
        g = self.gains
        terms = eq.ExplicitTerms.of(A, J, failed)
        x_dd_ref = eq.task_reference(g.kp, g.kv, x, J @ v, target)
        q_dd_0 = eq.null_space_acceleration(g.kpj, g.kvj, q, v, self.posture)
        tau_raw = eq.osc_torque(terms, A, h, x_dd_ref, q_dd_0)
        tau = np.clip(tau_raw, -self.effort, self.effort)
        tau[failed] = 0.0
        decomposition = eq.decompose(terms, J, h, jdot_qdot, x_dd_ref, tau)
        return NaiveOutput(tau, tau_raw, x_dd_ref, decomposition)

    def step(
        self,
        q: np.ndarray,
        v: np.ndarray,
        target: TaskTarget,
        mask: np.ndarray,
        t: float,
        effort: np.ndarray | None = None,
    ) -> ControllerStep:
        """One tick as a :class:`~uosc_ros.types.Controller`."""
        start = time.perf_counter()
        out = self.compute(q, v, target, mask)
        return ControllerStep(out.tau, out.tau_raw, time.perf_counter() - start, 'ok')
