"""A limit-aware controller for an arm with un-actuated joints: one QP over q̈ per tick.

Beyond the paper (``mode: dynamics_qp``). Eq. 16 fixes the torque through Ĵ⁺ and leaves
the drift ẍ_u2 + J̇q̇ of eq. 25 in the task; the QP of eq. 28–31 trades it off over ẍ′.
This package instead chooses the joint acceleration directly, with the rigid-body
dynamics of eq. 1 and the under-actuation of eq. 2 as constraints, so that whatever the
arm can do in task space it is asked to do, inside its torque and joint limits.

The QP (over q̈, with the slacks s_p, s_v of its soft limit rows)
-----------------------------------------------------------------
::

    min  ‖H^{1/2}(J q̈ + J̇q̇ − ẍ*)‖² + w_p ‖q̈ − q̈₀‖² + w_r ‖q̈‖² + w_s (‖s_p‖² + ‖s_v‖²)
    s.t. (A q̈ + b + g)_i = 0                            i un-actuated   (eq. 1, 2)
         τ_lb − (b + g) ≤ (A q̈)_i ≤ τ_ub − (b + g)      i actuated
         q̈_lb,p ≤ q̈ − s_p ≤ q̈_ub,p,   q̈_lb,v ≤ q̈ − s_v ≤ q̈_ub,v

with H = diag(``task_weight``), q̈₀ = the null-space reference k_pj(q_posture − q) − k_vj q̇
(or a fault plan's, see :mod:`uosc_ros.reactions`), w_p = the posture weight of the tick,
w_r = ``regularisation``, w_s = ``slack_weight``. The torque is Γ = A q̈ + b + g (eq. 1), so
the un-actuated rows are zero by construction; the residual they have after the solve
(solver accuracy, ≲ 1e-9 N·m) is reported as ``equality_residual`` and those entries are set
to exactly 0.

Rows, one module each (:mod:`~uosc_ros.dynamics_qp.costs`, ``limits``, ``stops``), assembled
by :mod:`~uosc_ros.dynamics_qp.problem` and solved by :mod:`~uosc_ros.dynamics_qp.solver`:

- task and posture cost (``costs``);
- position rows over the horizon h: q + h q̇ + ½h² q̈ within the limits less a margin,
  tightened by a braking (viability) bound √(2 a d) on the speed towards a limit at
  distance d (a re-solved horizon bound alone behaves like an under-damped spring);
- velocity rows |q̇ + h_v q̈| ≤ q̇_max over their own, shorter horizon h_v;
- a failed joint's speed cap instead of its URDF velocity limit: the hand motion J_i q̇_i it
  causes must stay compensable by the actuated joints within their velocity limits, with
  the least-squares compensation q̇_a = −J_a⁺ J_i q̇_i, so |q̇_i| ≤ β·min_j q̇_max,j/|(J_a⁺ J_i)_j|;
- a failed joint's position rows at its hard stops without margin and with the low slack
  weight ``passive_limit_weight`` (its stop enforces them anyway);
- torque rows, and the under-actuation as equalities;
- a failed joint resting on its hard stop that the solution drives further in is held by
  the stop: its equality becomes q̈_i = 0 and its torque row one-sided, so the stop only
  pushes (``stops``). Holding one can drive another in, so contacts are added until none
  is (one more solve per failed joint at most); a contact held on the previous tick is
  tried first and let go when the stop would have to pull.

The slacks are free in sign, so the problem is feasible in every state (τ = 0 satisfies the
torque rows and the equality with q̈ = −A⁻¹(b + g), the slacks absorb any limit row). A
soft row of :class:`~uosc_ros.qp.problem.QpProblem` is such a slack without its variable:
the penalty ½·soft·dist(q̈_i, [lo, hi])², soft = 2·cost_scale·w_s, has the same minimiser.
DAQP takes soft rows natively; other backends get the slack variables back
(:class:`~uosc_ros.qp.soft_rows.SoftRowsExpansion`). The objective handed to the solver is
the cost times ``cost_scale`` (default 1/max(H)); ``cost`` is reported unscaled.

Convention of the task acceleration (compare :mod:`uosc_ros.osc`): the QP targets the full
task acceleration, J q̈ + J̇q̇ = ẍ*, so J̇q̇ and the drift ẍ_u2 are compensated.
``x_dd_predicted`` = J A⁻¹(Γ − b − g) + J̇q̇ for the returned Γ, what Pinocchio's ABA gives
for Γ to round-off whatever the active set; the real arm follows it until a hard stop acts.

Fallback (``status`` FALLBACK): malformed or non-finite input or a solver failure give the
package's safe torque (:func:`uosc_ros.safe.safe_torque`; zero if even that is not finite).
Nothing returned is ever NaN. Measured effects of these choices: docs/compare/compare.md;
speed: docs/performance.md.
"""
