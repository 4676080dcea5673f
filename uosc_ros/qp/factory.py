"""Choose a QP backend by name (see :mod:`uosc_ros.qp`).

DAQP is optional at run time (it has no rosdep key): when ``daqp`` is not importable,
:func:`resolve_solver` and :func:`make_backend` take ``proxsuite`` instead and log one
warning per process, so a slower solver is never taken silently.
"""

from __future__ import annotations

import importlib
import logging
from typing import Any

from uosc_ros.qp.backend import QpSolverBackend
from uosc_ros.qp.daqp_backend import DaqpBackend
from uosc_ros.qp.proxsuite_backend import ProxsuiteBackend
from uosc_ros.qp.qpsolvers_backend import QpsolversBackend
from uosc_ros.qp.soft_rows import SoftRowsExpansion

_log = logging.getLogger(__name__)
FALLBACKS = {'daqp': 'proxsuite'}  # optional solver -> the one taken when it is missing
_warned: set[str] = set()


def solver_available(name: str) -> bool:
    """Whether the Python package of the optional solver ``name`` imports.

    Only the optional solvers (``daqp``) are looked up; every other name counts as available
    (proxsuite is a hard dependency; qpsolvers reports its own missing solvers).
    """
    if name not in FALLBACKS:
        return True
    try:
        importlib.import_module(name)
    except ImportError:
        return False
    return True


def resolve_solver(name: str) -> str:
    """``name``, or its fallback (``daqp`` -> ``proxsuite``) when it is not installed.

    The first fallback of each name logs a warning on this module's logger (stderr when
    logging is not configured).
    """
    if solver_available(name):
        return name
    fallback = FALLBACKS[name]
    if name not in _warned:
        _warned.add(name)
        _log.warning(
            'QP solver %r is not installed (pip install %s); using %r instead, which is '
            'slower (docs/performance.md)',
            name,
            name,
            fallback,
        )
    return fallback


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
        qpsolvers solver name. ``'daqp'`` when DAQP is not installed gives ``'proxsuite'``
        (:func:`resolve_solver`) with proxsuite's default settings: ``options`` were
        DAQP's and are dropped (a caller with tuned proxsuite settings resolves the name
        first, as :class:`~uosc_ros.dynamics_qp.solver.DynamicsQp` does).
    :param soft_rows: indices of the rows of C that the problems will have soft (DAQP takes
        them natively; other solvers are wrapped in :class:`SoftRowsExpansion`).
    :param options: passed to the backend (solver settings).
    :raises ConfigError: unknown solver.
    """
    resolved = resolve_solver(name)
    if resolved != name:
        name, options = resolved, {}
    if name == 'daqp':
        return DaqpBackend(n, n_eq, n_in, **options)
    ns = 0 if soft_rows is None else len(soft_rows)
    if name == 'proxsuite':
        inner: QpSolverBackend = ProxsuiteBackend(n + ns, n_eq, n_in, **options)
    else:
        inner = QpsolversBackend(name, n + ns, n_eq, n_in, **options)
    return inner if not ns else SoftRowsExpansion(inner, n, n_eq, n_in, soft_rows)
