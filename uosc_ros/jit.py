"""numba for the package's small dense kernels: one decorator, one cache, one warm-up.

The arm has k ≈ 7 joints and a 3-row task, so every matrix on the 1 kHz path is tiny and
NumPy's per-call overhead (≈ 1 µs) would dominate; those computations are compiled with
numba. Every compiled function of the package is declared with :func:`kernel`, next to the
code that owns it, together with a function that makes example arguments of the types the
1 kHz path passes. :func:`warm_up` then compiles (or loads from the on-disk cache) every
kernel before the first real tick: seconds on a fresh install, which must not fall into
the control loop.

Compiled code is cached on disk. ``NUMBA_CACHE_DIR`` chooses where; otherwise a per-user
directory (a colcon or pip install may sit in a read-only prefix). That choice is made
here, once, before the first kernel is declared.

Kernels keep the GIL (no ``nogil``): each lasts a few µs, and handing the GIL over on entry
and back on return costs a thread switch whenever another Python thread waits for it.
"""

from __future__ import annotations

import os
import tempfile
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar, cast

import numba
from numba.core import config as _numba_config

F = TypeVar('F', bound=Callable[..., Any])


def default_cache_dir() -> Path:
    """Where compiled kernels are cached when ``NUMBA_CACHE_DIR`` is not set."""
    home = Path.home()
    if os.access(home, os.W_OK):
        return Path(os.environ.get('XDG_CACHE_HOME', home / '.cache')) / 'uosc_ros' / 'numba'
    return Path(tempfile.gettempdir()) / 'uosc_ros_numba'


if not os.environ.get('NUMBA_CACHE_DIR'):
    # numba read its environment at import; the locator of cache=True reads this value
    # when a kernel is declared, which happens only after this module is imported.
    _numba_config.CACHE_DIR = str(default_cache_dir())  # type: ignore[attr-defined]


@dataclass(frozen=True)
class Kernel:
    """A compiled function and the example arguments it is warmed up with."""

    name: str  # module.qualname
    dispatcher: Any  # numba's CPUDispatcher
    example: Callable[[], tuple[Any, ...]]


_REGISTRY: dict[str, Kernel] = {}


def kernel(example: Callable[[], tuple[Any, ...]]) -> Callable[[F], F]:
    """Compile the decorated function with numba (cached on disk) and register it.

    :param example: returns arguments of exactly the types (dtypes, dimensions, layout,
        scalar kinds) the 1 kHz path passes; :func:`warm_up` calls the kernel with them, so
        they must be valid input (the result is discarded).
    """

    def register(fn: F) -> F:
        dispatcher = numba.njit(cache=True)(fn)
        name = f'{fn.__module__}.{fn.__qualname__}'
        _REGISTRY[name] = Kernel(name, dispatcher, example)
        return cast(F, dispatcher)

    return register


def kernels() -> Iterator[Kernel]:
    """Every kernel declared so far (those of the modules imported so far)."""
    return iter(list(_REGISTRY.values()))


@dataclass(frozen=True)
class WarmUpReport:
    """What :func:`warm_up` did."""

    kernels: int  # kernels called
    compiled: int  # of them compiled now (not in the on-disk cache yet)
    loaded: int  # of them loaded from the on-disk cache
    seconds: float  # wall time of the whole warm-up

    @property
    def summary(self) -> str:
        """One log line."""
        ready = self.kernels - self.compiled - self.loaded
        return (
            f'{self.kernels} compiled kernels ready in {self.seconds:.1f} s ({self.compiled} '
            f'compiled now, {self.loaded} loaded from the cache, {ready} already loaded)'
        )


def warm_up() -> WarmUpReport:
    """Call every declared kernel once with its example arguments.

    Import the modules whose kernels are needed first (``uosc_ros.core`` imports all of the
    controller's). A kernel already compiled in this process costs a dispatch only, so
    calling this again is cheap.
    """
    start = time.perf_counter()
    compiled = loaded = 0
    entries = list(_REGISTRY.values())
    for entry in entries:
        stats = entry.dispatcher.stats
        misses, hits = sum(stats.cache_misses.values()), sum(stats.cache_hits.values())
        entry.dispatcher(*entry.example())
        stats = entry.dispatcher.stats
        compiled += sum(stats.cache_misses.values()) > misses
        loaded += sum(stats.cache_hits.values()) > hits
    return WarmUpReport(len(entries), compiled, loaded, time.perf_counter() - start)
