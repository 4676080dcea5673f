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
from enum import Enum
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


class WarmUpOutcome(Enum):
    """Where a warm-up got the machine code from."""

    COMPILED = 'compiled'  # at least one signature was compiled (no usable cache entry)
    LOADED = 'loaded'  # every new signature came from numba's on-disk cache
    IN_MEMORY = 'in memory'  # nothing new: already compiled or loaded in this process


@dataclass(frozen=True)
class KernelWarmUp:
    """One kernel's signatures obtained by a warm-up (numba's own per-signature counters,
    ``Dispatcher.stats.cache_misses`` / ``cache_hits``)."""

    name: str  # module.qualname
    compiled: int  # signatures compiled now (cache misses)
    loaded: int  # signatures loaded from the on-disk cache (cache hits)

    @property
    def outcome(self) -> WarmUpOutcome:
        if self.compiled:
            return WarmUpOutcome.COMPILED
        return WarmUpOutcome.LOADED if self.loaded else WarmUpOutcome.IN_MEMORY


@dataclass(frozen=True)
class WarmUpReport:
    """What :func:`warm_up` did: per kernel, signatures compiled or loaded, and how long."""

    seconds: float  # [s] wall time of the whole warm-up
    entries: tuple[KernelWarmUp, ...]  # one per kernel called
    cache_dir: str  # numba's on-disk cache directory

    @property
    def kernels(self) -> int:
        """Kernels called."""
        return len(self.entries)

    @property
    def compiled(self) -> int:
        """Kernels that compiled at least one signature now."""
        return sum(e.outcome is WarmUpOutcome.COMPILED for e in self.entries)

    @property
    def loaded(self) -> int:
        """Kernels whose new signatures all came from the on-disk cache."""
        return sum(e.outcome is WarmUpOutcome.LOADED for e in self.entries)

    @property
    def outcome(self) -> WarmUpOutcome:
        """COMPILED if any kernel compiled, else LOADED if any loaded, else IN_MEMORY."""
        if self.compiled:
            return WarmUpOutcome.COMPILED
        return WarmUpOutcome.LOADED if self.loaded else WarmUpOutcome.IN_MEMORY

    @property
    def summary(self) -> str:
        """One log line, e.g. ``32 numba kernels compiled in 19.8 s (first start: 32
        compiled, 0 loaded from the cache in ~/.cache/uosc_ros/numba)``."""
        n, compiled, loaded = self.kernels, self.compiled, self.loaded
        ready = n - compiled - loaded
        if self.outcome is WarmUpOutcome.IN_MEMORY:
            return f'{n} numba kernels already in memory ({self.seconds:.1f} s)'
        verb = 'compiled' if compiled else 'loaded from the cache'
        why = 'first start or changed code: ' if compiled else ''
        return (
            f'{n} numba kernels {verb} in {self.seconds:.1f} s ({why}{compiled} compiled, '
            f'{loaded} loaded from the cache in {self.cache_dir}, {ready} already in memory)'
        )


def _counts(dispatcher: Any) -> tuple[int, int]:
    stats = dispatcher.stats
    return sum(stats.cache_misses.values()), sum(stats.cache_hits.values())


def cache_dir() -> str:
    """numba's on-disk cache directory in use (``NUMBA_CACHE_DIR`` or the default)."""
    return str(_numba_config.CACHE_DIR)  # type: ignore[attr-defined]


def warm_up() -> WarmUpReport:
    """Call every declared kernel once with its example arguments.

    Import the modules whose kernels are needed first (``uosc_ros.core`` imports all of the
    controller's). A kernel already compiled in this process costs a dispatch only, so
    calling this again is cheap. The report reads numba's counters per kernel: a cache miss
    is a signature compiled now, a hit one loaded from the on-disk cache.
    """
    start = time.perf_counter()
    entries = []
    for entry in list(_REGISTRY.values()):
        misses, hits = _counts(entry.dispatcher)
        entry.dispatcher(*entry.example())
        misses_now, hits_now = _counts(entry.dispatcher)
        entries.append(KernelWarmUp(entry.name, misses_now - misses, hits_now - hits))
    return WarmUpReport(time.perf_counter() - start, tuple(entries), cache_dir())
