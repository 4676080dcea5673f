"""Under-actuated operational space control of the seed paper (eq. 4–16) and eq. 25.

Conventions, stated once for the whole package
----------------------------------------------
- k joints, u of them un-actuated; the fault mask has 1.0 for an un-actuated joint.
- S selects the actuated rows (eq. 2). Every torque vector here has all k entries, with
  *exactly* zero on un-actuated joints: Γ = Sᵀ Γ_a.
- The task reference ẍ* enters eq. 16 with the paper's misprint fixed: Λ̂ ẍ*, not Â ẍ*.
  As printed, eq. 16 compensates b and g in joint space and leaves out −Λ J̇q̇, so with a
  perfect model and Ĵ of full row rank the closed loop is

      ẍ = ẍ* + ẍ_u2 + J̇q̇.

- Eq. 23/25 use q̈* = J̄ ẍ* (not J̄(ẍ* − J̇q̇)), which is the reading consistent with that
  response (paper-notes):

      ẍ_a  = J SᵀS J̄ ẍ*          (producible part, actuated joints)
      ẍ_u1 = J (I − SᵀS) J̄ ẍ*    (part demanded of the un-actuated joints)
      ẍ_u2 = −J A⁻¹ (I − P_a)(b + g)
      ẍ    = ẍ_a + ẍ_u1 + ẍ_u2 + J̇q̇.

- The null-space torque is acceleration-level: Γ_a,0 = S̄ᵀ Â q̈₀ with
  q̈₀ = k_pj (q_posture − q) − k_vj q̇. (The paper's literal S̄ᵀ(−k_vj q̇) with k_vj = 40
  N·m·s/rad is unstable on the light wrist at 1 kHz; see the notes.) Since
  S̄ᵀ A = W⁻¹ S, this is Γ_a,0 = W⁻¹ q̈₀[actuated].

Numerics: A is factorised once per tick (Cholesky) and solved against [Jᵀ | b + g]. W⁻¹ is
never formed by inverting W: the inverse of a principal block of A⁻¹ is the Schur
complement A_aa − A_au A_uu⁻¹ A_ua. The two n×n inverses (Λ and (Ĵ W⁻¹ Ĵᵀ)⁻¹) go through a
symmetric eigen-decomposition that reports the condition number and damps directions
whose eigenvalue falls below ``rcond`` times the largest (fewer than n actuated joints,
singular configurations).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from uosc_ros import _kernels
from uosc_ros.errors import MalformedInputError
from uosc_ros.model import RobotState


@dataclass(frozen=True)
class Actuation:
    """Which joints still have actuation. ``unactuated[i]`` is True for a failed joint."""

    unactuated: np.ndarray  # bool (k,)
    actuated_idx: np.ndarray  # int (k − u,)
    unactuated_idx: np.ndarray  # int (u,)

    @classmethod
    def from_mask(cls, mask: Sequence[float] | np.ndarray, k: int) -> Actuation:
        """Build from a fault mask (1.0 = un-actuated, 0.0 = actuated) of length k.

        :raises MalformedInputError: wrong length, or a value other than 0 and 1.
        """
        arr = np.asarray(mask, dtype=float)
        if arr.shape != (k,):
            raise MalformedInputError(f'fault mask must have {k} entries, got {arr.shape}')
        if not np.all((arr == 0.0) | (arr == 1.0)):
            raise MalformedInputError(f'fault mask values must be 0 or 1, got {arr.tolist()}')
        failed = arr == 1.0
        return cls(
            unactuated=failed,
            actuated_idx=np.flatnonzero(~failed),
            unactuated_idx=np.flatnonzero(failed),
        )

    @classmethod
    def full(cls, k: int) -> Actuation:
        """All k joints actuated."""
        return cls.from_mask(np.zeros(k), k)

    @property
    def k(self) -> int:
        return int(self.unactuated.shape[0])

    @property
    def n_actuated(self) -> int:
        return int(self.actuated_idx.shape[0])

    def selection_matrix(self) -> np.ndarray:
        """S of eq. 2: the rows of the identity that belong to actuated joints."""
        return np.eye(self.k)[self.actuated_idx]

    def as_mask(self) -> np.ndarray:
        """The fault mask as floats (1.0 = un-actuated)."""
        return self.unactuated.astype(float)


@dataclass
class DampedInverse:
    """Inverse of a symmetric positive semi-definite n×n matrix, with its conditioning."""

    inverse: np.ndarray
    condition: float  # largest / smallest eigenvalue (inf when singular)
    damped: bool  # True when a damping term was added


def damped_spd_inverse(m: np.ndarray, rcond: float) -> DampedInverse:
    """Invert symmetric PSD ``m``, damping eigenvalues below ``rcond`` × the largest.

    Eigenvalue e becomes e / (e² + λ²) with λ² = (ε e_max)² (1 − (e_min / ε e_max)²) once
    e_min < ε e_max (ε = rcond), so the inverse is continuous at the threshold and finite
    when ``m`` is singular.
    """
    inverse, condition, damped = _kernels.damped_spd_inverse(
        np.ascontiguousarray(m, dtype=float), rcond
    )
    return DampedInverse(inverse, float(condition), bool(damped))


@dataclass
class OscTerms:
    """Every state-dependent matrix of eq. 4–16 for one tick and one actuation.

    Full-size (k-row) maps have zero rows on un-actuated joints, so Γ = task_map ẍ + ...
    is already Sᵀ Γ_a.
    """

    actuation: Actuation
    a_inv_jt: np.ndarray  # A⁻¹ Jᵀ (k, n)
    a_inv_h: np.ndarray  # A⁻¹ (b + g) (k,)
    lam: np.ndarray  # Λ, eq. 6 (n, n)
    jbar: np.ndarray  # J̄ = A⁻¹ Jᵀ Λ, eq. 7 transposed (k, n)
    w_inv: np.ndarray  # W⁻¹, eq. 12 (k−u, k−u)
    jhat: np.ndarray  # Ĵ = J̄ᵀ Sᵀ (n, k−u)
    jhat_pinv: np.ndarray  # Ĵ⁺ = W⁻¹ Ĵᵀ (Ĵ W⁻¹ Ĵᵀ)⁻¹, eq. 13 (k−u, n)
    null_proj: np.ndarray  # Nᵀ = I − Ĵ⁺ Ĵ, eq. 14 (k−u, k−u)
    task_map: np.ndarray  # Sᵀ Ĵ⁺ Λ: Γ per unit ẍ* (k, n)
    bias_torque: np.ndarray  # Sᵀ S̄ᵀ (b + g) (k,)
    x_u2: np.ndarray  # −J A⁻¹ (I − P_a)(b + g), eq. 25 (n,)
    m_a: np.ndarray  # J SᵀS J̄: ẍ_a per unit ẍ* (n, n)
    m_u: np.ndarray  # J (I − SᵀS) J̄: ẍ_u1 per unit ẍ* (n, n)
    lambda_condition: float
    task_condition: float  # condition number of Ĵ W⁻¹ Ĵᵀ
    damped: bool  # a damped inverse was used (singular or under-actuated task)

    @classmethod
    def allocate(cls, actuation: Actuation, n: int) -> OscTerms:
        """Zeroed arrays of the right shapes for ``actuation`` and an n-row task."""
        k, na = actuation.k, actuation.n_actuated
        return cls(
            actuation=actuation,
            a_inv_jt=np.zeros((k, n)),
            a_inv_h=np.zeros(k),
            lam=np.zeros((n, n)),
            jbar=np.zeros((k, n)),
            w_inv=np.zeros((na, na)),
            jhat=np.zeros((n, na)),
            jhat_pinv=np.zeros((na, n)),
            null_proj=np.zeros((na, na)),
            task_map=np.zeros((k, n)),
            bias_torque=np.zeros(k),
            x_u2=np.zeros(n),
            m_a=np.zeros((n, n)),
            m_u=np.zeros((n, n)),
            lambda_condition=1.0,
            task_condition=1.0,
            damped=False,
        )


@dataclass
class Decomposition:
    """The terms of eq. 25 [m/s²] and the model's prediction of the task acceleration."""

    x_a: np.ndarray
    x_u1: np.ndarray
    x_u2: np.ndarray
    jdot_qdot: np.ndarray
    x_dd_eq25: np.ndarray  # ẍ_a + ẍ_u1 + ẍ_u2 + J̇q̇
    x_dd_predicted: np.ndarray  # J A⁻¹ (Γ − b − g) + J̇q̇ for the torque actually commanded


class UnderactuatedOsc:
    """The controller of eq. 16 for a given actuation; stateless apart from its settings.

    :param rcond: eigenvalue ratio below which the n×n inverses are damped.
    """

    def __init__(self, rcond: float = 1e-6) -> None:
        self.rcond = rcond

    def terms(
        self, state: RobotState, actuation: Actuation, out: OscTerms | None = None
    ) -> OscTerms:
        """Compute S̄ᵀ, Λ, J̄ᵀ, W, Ĵ⁺, Nᵀ (eq. 4–14) and ẍ_u2 for ``state``.

        :param out: a workspace from :meth:`OscTerms.allocate` for the same actuation, filled
            in place and returned (the 1 kHz path); None allocates a fresh one.
        """
        if actuation.k != state.nv:
            raise MalformedInputError(
                f'actuation is for {actuation.k} joints, state has {state.nv}'
            )
        if out is None or out.actuation is not actuation:
            out = OscTerms.allocate(actuation, state.J.shape[0])
        lam_cond, task_cond, damped = _kernels.osc_terms(
            state.A,
            state.J,
            state.h,
            actuation.actuated_idx,
            actuation.unactuated_idx,
            self.rcond,
            out.a_inv_jt,
            out.a_inv_h,
            out.lam,
            out.jbar,
            out.w_inv,
            out.jhat,
            out.jhat_pinv,
            out.null_proj,
            out.task_map,
            out.bias_torque,
            out.x_u2,
            out.m_a,
            out.m_u,
        )
        out.lambda_condition = float(lam_cond)
        out.task_condition = float(task_cond)
        out.damped = bool(damped)
        return out

    @staticmethod
    def null_space_torque(terms: OscTerms, q_dd_null: np.ndarray) -> np.ndarray:
        """Sᵀ Nᵀ Γ_a,0 with Γ_a,0 = S̄ᵀ A q̈₀ = W⁻¹ q̈₀[actuated] (k,)."""
        return _kernels.null_space_torque(
            terms.null_proj,
            terms.w_inv,
            terms.actuation.actuated_idx,
            np.ascontiguousarray(q_dd_null, dtype=float),
            terms.actuation.k,
        )

    @staticmethod
    def torque(
        terms: OscTerms,
        x_dd_ref: np.ndarray,
        q_dd_null: np.ndarray,
        out: np.ndarray | None = None,
    ) -> np.ndarray:
        """Γ of eq. 16: Sᵀ{Ĵ⁺ Λ ẍ* + Nᵀ Γ_a,0 + S̄ᵀ(b + g)}, zero on un-actuated joints."""
        tau = np.empty(terms.actuation.k) if out is None else out
        _kernels.osc_torque(
            terms.task_map,
            terms.null_proj,
            terms.w_inv,
            terms.actuation.actuated_idx,
            terms.bias_torque,
            np.ascontiguousarray(x_dd_ref, dtype=float),
            np.ascontiguousarray(q_dd_null, dtype=float),
            tau,
        )
        return tau

    @staticmethod
    def decompose(
        state: RobotState, terms: OscTerms, x_dd_ref: np.ndarray, tau: np.ndarray
    ) -> Decomposition:
        """The terms of eq. 25 for reference ẍ*, and the prediction for torque ``tau``."""
        rows = np.empty((6, state.J.shape[0]))
        _kernels.decompose(
            terms.m_a,
            terms.m_u,
            terms.x_u2,
            state.jdot_qdot,
            terms.a_inv_jt,
            state.h,
            np.ascontiguousarray(x_dd_ref, dtype=float),
            np.ascontiguousarray(tau, dtype=float),
            rows,
        )
        return Decomposition(*rows)


def predict_task_acceleration(state: RobotState, terms: OscTerms, tau: np.ndarray) -> np.ndarray:
    """ẍ = J A⁻¹ (Γ − b − g) + J̇q̇, the model's task acceleration under torque Γ."""
    return terms.a_inv_jt.T @ (tau - state.h) + state.jdot_qdot


def task_reference(
    kp: np.ndarray | float,
    kv: np.ndarray | float,
    x: np.ndarray,
    xd: np.ndarray,
    x_des: np.ndarray,
    xd_des: np.ndarray,
    xdd_des: np.ndarray,
) -> np.ndarray:
    """ẍ* = k_p (x_d − x) + k_v (ẋ_d − ẋ) + ẍ_d, eq. 11."""
    return kp * (x_des - x) + kv * (xd_des - xd) + xdd_des


def null_space_acceleration(
    kpj: float, kvj: float, q: np.ndarray, v: np.ndarray, q_posture: np.ndarray
) -> np.ndarray:
    """q̈₀ = k_pj (q_posture − q) − k_vj q̇, the lower-priority joint-space reference."""
    return kpj * (q_posture - q) - kvj * v
