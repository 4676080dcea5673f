"""The paper's task optimisation (eq. 26–31): an amended reference ẍ′ for eq. 16.

:mod:`~uosc_ros.task_qp.problem` builds the QP (compiled), :mod:`~uosc_ros.task_qp.solver`
solves it and turns ẍ′ into the torque of eq. 29.

Convention (the one of ``uosc_ros.osc``: q̈* = J̄ ẍ, no J̇q̇ inside the decomposition)
-----------------------------------------------------------------------------------
The decision variable is ẍ′ ∈ R³. Substituted into eq. 16 it produces

    ẍ′_a  = M_a ẍ′,  M_a = J SᵀS J̄        (``terms.m_a``)
    ẍ′_u1 = M_u ẍ′,  M_u = J (I − SᵀS) J̄  (``terms.m_u``)

and the residuals of the conditions eq. 26 and eq. 27 are

    χ_a = ẍ* − ẍ′_a − J̇q̇ = r_a − M_a ẍ′,   r_a = ẍ* − J̇q̇
    χ_u = ẍ′_u1 + ẍ_u2 = M_u ẍ′ + ẍ_u2     (ẍ_u2 = ``terms.x_u2``, fixed at this instant).

The paper prints J̄(ẍ′ − J̇q̇) inside χ; this package uses J̄ ẍ′ everywhere (see osc.py), so
the closed loop is ẍ = ẍ′ + ẍ_u2 + J̇q̇ while no torque limit is hit.

The QP (3 variables, k two-sided rows, a box)
---------------------------------------------
Eq. 28 with diagonal H_a = diag(``h_a``), H_u = diag(``h_u``):

    ½(χ_aᵀH_aχ_a + χ_uᵀH_uχ_u) = ½ẍ′ᵀPẍ′ + qᵀẍ′ + c,
    P = M_aᵀH_aM_a + M_uᵀH_uM_u,   q = −M_aᵀH_a r_a + M_uᵀH_u ẍ_u2,
    c = ½(r_aᵀH_a r_a + ẍ_u2ᵀH_u ẍ_u2).

P is positive definite whenever M_a + M_u = J J̄ = I (Λ not damped): Pẍ′ = 0 needs
M_aẍ′ = M_uẍ′ = 0. Eq. 29 is substituted, not passed as an equality:
Γ(ẍ′) = T ẍ′ + τ₀, T = ``terms.task_map`` = SᵀĴ⁺Λ, τ₀ = Sᵀ(NᵀΓ_a,0 + S̄ᵀ(b + g)).
Eq. 30 becomes the k rows τ_lb − τ₀ ≤ T ẍ′ ≤ τ_ub − τ₀; the rows of un-actuated joints are
identically zero (T and τ₀ vanish there) and get the bounds [−1, 1], so the problem keeps
its size k and the solver is allocated once. Eq. 31 is the box ẍ_lb ≤ ẍ′ ≤ ẍ_ub.

Fallback (``found=False``)
--------------------------
When the solver fails (infeasible: the torque limits cannot hold the arm; iteration cap;
non-finite input), the command is the plain eq. 16 with ẍ* clipped to the box of eq. 31
(non-finite entries of ẍ* replaced by 0): Γ = clip(T clip(ẍ*) + τ₀, τ_lb, τ_ub), zero on
un-actuated joints. If T or τ₀ is not finite either, Γ is the package's safe torque
(:func:`uosc_ros.safe.safe_torque`), or zero if even that is not finite. Nothing returned
is ever NaN; ``cost`` is inf when it cannot be evaluated.
"""
