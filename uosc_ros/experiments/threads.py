"""One thread for BLAS and OpenMP in the experiments' processes (imports nothing).

Their thread counts change the order of floating-point sums (OpenBLAS splits products over
threads), and the recovery's re-plans turn a difference in the last bit into a different
run: a grid gives the same numbers on one worker or many only with the counts fixed. The
libraries read these variables when they load, so :func:`pin_thread_environment` runs
before numpy is imported (first in ``uosc-experiments`` and the grid scripts); Dask's nanny
sets the same in the workers it starts. (numba's thread count matters only to parallel
kernels, and the package compiles none.)
"""

from __future__ import annotations

import os
import sys

THREAD_VARIABLES = ('OMP_NUM_THREADS', 'OPENBLAS_NUM_THREADS', 'MKL_NUM_THREADS')


def pin_thread_environment() -> bool:
    """Set :data:`THREAD_VARIABLES` to 1; False when numpy was loaded already (too late for
    this process: its thread counts are what they were)."""
    for name in THREAD_VARIABLES:
        os.environ[name] = '1'
    return 'numpy' not in sys.modules


def thread_environment() -> dict[str, str]:
    """The thread variables of this process ('' where unset)."""
    return {name: os.environ.get(name, '') for name in THREAD_VARIABLES}


def threads_pinned() -> bool:
    """Whether every thread variable is 1 in this process."""
    return all(v == '1' for v in thread_environment().values())
