"""Under-actuated operational space control of the seed paper (eq. 4–16) and eq. 25.

Modules: :mod:`~uosc_ros.osc.spec` (the equations in plain NumPy, the executable
specification), :mod:`~uosc_ros.osc.kernels` (the same compiled, for the 1 kHz path) and
:mod:`~uosc_ros.osc.terms` (the per-tick workspace and the law of eq. 16 on top of them).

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
