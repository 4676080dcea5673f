"""uosc_ros.jit.warm_up reports, per kernel, signatures compiled, loaded from numba's on-disk
cache, or already in memory, as numba really did it.

Each case runs in a fresh interpreter with its own ``NUMBA_CACHE_DIR`` (a temporary
directory), so the first run really compiles and the second really loads; the cache's index
files on disk and the dispatchers' signature lists are the independent evidence.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

from uosc_ros.jit import KernelWarmUp, WarmUpOutcome, WarmUpReport

ROOT = Path(__file__).resolve().parent.parent

KERNELS = """
from uosc_ros.jit import kernel


@kernel(example=lambda: (1.0, 2.0))
def add(a, b):
    return a + b


@kernel(example=lambda: (2, 3))
def mul(a, b):
    return a * b
"""

CHILD = """
import json, sys
import numpy as np
sys.path.insert(0, sys.argv[1])
from uosc_ros import jit
import kernels_mod as km


def entry(report):
    return {'outcome': report.outcome.value, 'seconds': report.seconds,
            'kernels': [[k.name, k.compiled, k.loaded] for k in report.entries],
            'signatures': [len(km.add.signatures), len(km.mul.signatures)],
            'cache_dir': report.cache_dir, 'summary': report.summary}


out = {'first': entry(jit.warm_up())}
km.add(1, 2)  # a second signature of add, compiled outside the warm-up
out['again'] = entry(jit.warm_up())
from uosc_ros.osc import kernels  # the package's own kernels, in the same registry
real = jit.warm_up()
out['real'] = {e.name: [e.compiled, e.loaded] for e in real.entries}
print(json.dumps(out))
"""


def run_child(module_dir: Path, cache_dir: Path) -> dict[str, dict[str, object]]:
    env = dict(os.environ)
    env['PYTHONPATH'] = os.pathsep.join([str(ROOT), env.get('PYTHONPATH', '')])
    env['NUMBA_CACHE_DIR'] = str(cache_dir)
    result = subprocess.run(
        [sys.executable, '-c', CHILD, str(module_dir)],
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
    )
    assert result.returncode == 0, result.stderr
    return json.loads(result.stdout.splitlines()[-1])


def index_files(cache_dir: Path, stem: str) -> list[Path]:
    """numba's cache index files (``<module>.<function>-<line>.pyXY.nbi``) for ``stem``."""
    return sorted(p for p in cache_dir.rglob('*.nbi') if stem in p.name)


def test_first_start_compiles_second_loads_from_cache(tmp_path: Path) -> None:
    """First interpreter: both registered kernels are compiled (and written to the cache:
    index files appear); a second warm-up in the same process is 'in memory'; the package's
    osc kernels join the same registry and compile. Second interpreter, same cache: every
    kernel is loaded, none compiled. Counts equal the dispatchers' own signature lists."""
    module_dir = tmp_path / 'mod'
    module_dir.mkdir()
    (module_dir / 'kernels_mod.py').write_text(KERNELS)
    cache_dir = tmp_path / 'cache'
    assert index_files(cache_dir, 'kernels_mod.add') == []

    first = run_child(module_dir, cache_dir)
    assert first['first']['outcome'] == 'compiled'
    assert first['first']['kernels'] == [['kernels_mod.add', 1, 0], ['kernels_mod.mul', 1, 0]]
    assert first['first']['signatures'] == [1, 1]
    assert index_files(cache_dir, 'kernels_mod.add'), 'compiling wrote no cache index'
    assert first['first']['cache_dir'] == str(cache_dir)
    assert first['again']['outcome'] == 'in memory'
    assert first['again']['kernels'] == [['kernels_mod.add', 0, 0], ['kernels_mod.mul', 0, 0]]
    assert first['again']['signatures'] == [2, 1]  # the int signature, outside the warm-up
    real = first['real']
    assert real['kernels_mod.add'] == [0, 0]
    osc = {name: counts for name, counts in real.items() if name.startswith('uosc_ros.osc.')}
    assert len(osc) >= 4 and all(compiled >= 1 for compiled, _ in osc.values()), osc

    second = run_child(module_dir, cache_dir)
    assert second['first']['outcome'] == 'loaded'
    assert second['first']['kernels'] == [['kernels_mod.add', 0, 1], ['kernels_mod.mul', 0, 1]]
    assert all(c == 0 and h >= 1 for name, (c, h) in second['real'].items() if name in osc)
    for run in (first, second):
        assert float(run['first']['seconds']) > 0.0  # type: ignore[arg-type]
    assert str(second['first']['summary']).startswith('2 numba kernels loaded from the cache')
    assert str(first['first']['summary']).startswith('2 numba kernels compiled in ')


def test_overall_outcome_and_summary() -> None:
    """The report's outcome is COMPILED when any kernel compiled, LOADED when none did and
    one loaded, IN_MEMORY otherwise; the summary names the counts and the cache."""
    compiled = KernelWarmUp('m.a', compiled=1, loaded=0)
    loaded = KernelWarmUp('m.b', compiled=0, loaded=3)
    idle = KernelWarmUp('m.c', compiled=0, loaded=0)
    mixed = WarmUpReport(19.84, (compiled, loaded, idle), '/cache')
    assert mixed.outcome is WarmUpOutcome.COMPILED
    assert (mixed.kernels, mixed.compiled, mixed.loaded) == (3, 1, 1)
    assert mixed.summary == (
        '3 numba kernels compiled in 19.8 s (first start or changed code: 1 compiled, '
        '1 loaded from the cache in /cache, 1 already in memory)'
    )
    assert WarmUpReport(0.2, (loaded, idle), '/c').outcome is WarmUpOutcome.LOADED
    assert WarmUpReport(0.0, (idle,), '/c').outcome is WarmUpOutcome.IN_MEMORY
    assert WarmUpReport(0.0, (), '/c').summary == '0 numba kernels already in memory (0.0 s)'
