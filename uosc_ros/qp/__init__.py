"""A small QP layer shared by the task QP (eq. 28–31) and the dynamics QP.

Modules: :mod:`~uosc_ros.qp.problem` (the problem and result types), one module per
backend, :mod:`~uosc_ros.qp.soft_rows` and :func:`~uosc_ros.qp.backend.make_backend`.

The problem, for a fixed size (n variables, n_eq equalities, n_in two-sided inequalities)::

    min_x  ½ xᵀ P x + qᵀ x
    s.t.   A_eq x = b_eq,   l ≤ C x ≤ u,   lb ≤ x ≤ ub

Bounds may be ±inf. Rows of C may be soft: ``soft[r] > 0`` replaces the hard row r by the
penalty ½·soft[r]·dist(C_r x, [l_r, u_r])² in the objective (a slack of that quadratic
weight, without the slack variable). DAQP handles soft rows natively; for the other
solvers :func:`make_backend` with ``soft_rows`` wraps the backend in
:class:`SoftRowsExpansion`, which adds one slack variable per soft row. A row of C that is
exactly zero is allowed (the task QP keeps a fixed
row per joint and zeroes the rows of failed joints); it is feasible iff l ≤ 0 ≤ u.

Three backends:

- ``proxsuite``: ``proxsuite.proxqp.dense.QP`` allocated once for the size, with native box
  constraints. The first solve calls ``init``, later ones ``update`` + ``solve``, warm
  started from the previous solution (``InitialGuess.WARM_START_WITH_PREVIOUS_RESULT``).
  After a failed solve the next one re-initialises (cold start), so a bad iterate is never
  used as a warm start.
- ``daqp``: DAQP's dual active-set solver through its own ``daqp.Model`` (workspace
  allocated once, data updated in place, the previous working set kept as the warm start);
  for small dense problems whose active set changes little from tick to tick it is the
  fastest here (docs/performance.md) and exact on the active rows.
- any other name: ``qpsolvers.solve_problem`` (osqp, quadprog, daqp, clarabel, proxqp, ...).
  Zero rows and infinite bounds are removed before the call; quadprog needs P positive
  definite.

Active-set flags are computed the same way for every solver, from the primal solution:
a bound counts as active when the constraint value is within ``active_tol`` (absolute,
in the units of the row) of it, or beyond it. Duals are reported where the solver gives
them, in proxsuite's sign convention (> 0: upper bound active, < 0: lower bound active).
No backend raises from :meth:`QpSolverBackend.solve`: failures come back as
``found=False`` with the reason in ``status``.
"""
