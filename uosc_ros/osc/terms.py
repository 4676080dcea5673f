"""The per-tick workspace of eq. 4–14 (:class:`OscTerms`) and the law of eq. 16 on it.

Conventions and numerics: :mod:`uosc_ros.osc`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from uosc_ros.errors import MalformedInputError
from uosc_ros.osc import kernels
from uosc_ros.types import Actuation, Decomposition, RobotState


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
    inverse, condition, damped = kernels.damped_spd_inverse(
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
    kernel_out: tuple[np.ndarray, ...] = field(init=False, repr=False)  # for osc_terms
    kernel_in: tuple[np.ndarray, ...] = field(init=False, repr=False)
    state: RobotState | None = field(init=False, repr=False, default=None)  # of kernel_in

    def __post_init__(self) -> None:
        self.kernel_out = (
            self.a_inv_jt, self.a_inv_h, self.lam, self.jbar, self.w_inv, self.jhat,
            self.jhat_pinv, self.null_proj, self.task_map, self.bias_torque, self.x_u2,
            self.m_a, self.m_u,
        )  # fmt: skip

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
            in place and returned (the 1 kHz path); None, or one of another actuation or
            number of task rows, allocates a fresh one.
        """
        if actuation.k != state.nv:
            raise MalformedInputError(
                f'actuation is for {actuation.k} joints, state has {state.nv}'
            )
        if out is None or out.actuation is not actuation or out.lam.shape[0] != state.J.shape[0]:
            out = OscTerms.allocate(actuation, state.J.shape[0])
        if out.state is not state:  # the state's arrays are filled in place: tuple them once
            out.state = state
            out.kernel_in = (state.A, state.J, state.h, actuation.actuated_idx,
                             actuation.unactuated_idx)  # fmt: skip
        lam_cond, task_cond, damped = kernels.osc_terms(out.kernel_in, self.rcond, out.kernel_out)
        out.lambda_condition = float(lam_cond)
        out.task_condition = float(task_cond)
        out.damped = bool(damped)
        return out

    @staticmethod
    def null_space_torque(terms: OscTerms, q_dd_null: np.ndarray) -> np.ndarray:
        """Sᵀ Nᵀ Γ_a,0 with Γ_a,0 = S̄ᵀ A q̈₀ = W⁻¹ q̈₀[actuated] (k,)."""
        return kernels.null_space_torque(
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
        kernels.osc_torque(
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
        kernels.decompose(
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
