"""Freeze the start-up objects out of the garbage collector's reach, and free them at exit.

The nodes call :func:`gc.freeze` after start-up so that a full collection of the ~10⁵
long-lived objects (numba, Pinocchio, SciPy) never stalls a 1 kHz tick. Frozen objects sit
in a permanent generation that no collection visits, *including the one at interpreter
shutdown*. A node is a reference cycle (its subscriptions hold bound methods of the node),
so it is only ever freed by the collector; frozen, it outlives the interpreter, and with it
every solver it holds. nanobind (proxsuite's and Pinocchio's bindings) checks after
shutdown that none of its instances is still alive and prints "nanobind: leaked N
instances/types/functions" for each one that is — dozens of lines that hide real errors.
nanobind's documentation says such objects "should have been automatically deleted by
Python's garbage collector": the fix is to let the collector see them again before the
interpreter finalises, not to silence the check.

:func:`freeze_startup_objects` freezes and registers :func:`release_frozen_objects` with
:mod:`atexit`, which runs after ``main()`` has returned (the node is unreachable garbage by
then) and before the modules are torn down: it unfreezes and collects, so the solvers are
destroyed while their modules still exist.
"""

from __future__ import annotations

import atexit
import gc

_registered = False


def release_frozen_objects() -> int:
    """Move the frozen objects back into the collected generations and collect.

    Returns how many unreachable objects the collection found. Safe to call at any time;
    a live object is not freed, only garbage is.
    """
    gc.unfreeze()
    return gc.collect()


def release_frozen_at_exit() -> None:
    """Register :func:`release_frozen_objects` to run at interpreter exit (once)."""
    global _registered
    if not _registered:
        atexit.register(release_frozen_objects)
        _registered = True


def freeze_startup_objects() -> None:
    """Collect, freeze everything alive (:func:`gc.freeze`), and release it at exit.

    Call once start-up is done (models built, kernels compiled), before the first tick.
    """
    gc.collect()
    gc.freeze()
    release_frozen_at_exit()
