"""Choose a QP backend by name (see :mod:`uosc_ros.qp`)."""

from __future__ import annotations

from typing import Any

from uosc_ros.qp.backend import QpSolverBackend
from uosc_ros.qp.daqp_backend import DaqpBackend
from uosc_ros.qp.proxsuite_backend import ProxsuiteBackend
from uosc_ros.qp.qpsolvers_backend import QpsolversBackend
from uosc_ros.qp.soft_rows import SoftRowsExpansion


def make_backend(
    name: str,
    n: int,
    n_eq: int = 0,
    n_in: int = 0,
    soft_rows: Any = None,
    **options: Any,
) -> QpSolverBackend:
    """The backend called ``name`` for a problem of the given size.

    :param name: ``'proxsuite'`` or ``'daqp'`` (preallocated, warm started), or another
        qpsolvers solver name.
    :param soft_rows: indices of the rows of C that the problems will have soft (DAQP takes
        them natively; other solvers are wrapped in :class:`SoftRowsExpansion`).
    :param options: passed to the backend (solver settings).
    :raises ConfigError: unknown solver.
    """
    if name == 'daqp':
        return DaqpBackend(n, n_eq, n_in, **options)
    ns = 0 if soft_rows is None else len(soft_rows)
    if name == 'proxsuite':
        inner: QpSolverBackend = ProxsuiteBackend(n + ns, n_eq, n_in, **options)
    else:
        inner = QpsolversBackend(name, n + ns, n_eq, n_in, **options)
    return inner if not ns else SoftRowsExpansion(inner, n, n_eq, n_in, soft_rows)
