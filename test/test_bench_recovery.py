"""Smoke test of ``benchmarks/bench_recovery.py``: its replay compares what it says it does.

The live part (the worker precomputing 7 recoveries) is left to the benchmark and to
``test_recovery_reaction.py``; here the replay runs on a short log at rest with a recovery
started inline (``RecoveryPolicy.start``, as the worker would precompute it) and today's
fault plan solved from the same state.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest

from uosc_ros.core.reaction import ReactionQuery
from uosc_ros.model import RobotModel
from uosc_ros.reactions.recovery_policy import RecoveryPolicy

pytestmark = [pytest.mark.slow]

SCRIPT = Path(__file__).resolve().parents[1] / 'benchmarks' / 'bench_recovery.py'


def load_script() -> ModuleType:
    spec = importlib.util.spec_from_file_location('bench_recovery', SCRIPT)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules['bench_recovery'] = module  # dataclasses look their module up
    spec.loader.exec_module(module)
    return module


def test_replay_tracks_a_plan_only_in_the_plan_variants() -> None:
    """On 0.2 s after an elbow failure (states at rest, 2 rounds): variant (a) never tracks
    a plan, (b) tracks the recovery and (c) today's fault plan on every tick after the
    failure; every variant's per-tick minimum is finite and positive, and no larger than
    the same tick's time in any round (it is a minimum over them)."""
    bench = load_script()
    config = bench.variant_config('b')
    model = RobotModel(config.resolved_urdf(), config.ee_frame, list(config.joints))
    q0 = np.array(bench.Q0)
    una = np.array([name == 'RElbj' for name in config.joints])
    fail = bench.BEFORE * bench.DT
    query = ReactionQuery(q0, np.zeros(7), model.ee_position(q0), q0, una, fail)
    reaction = RecoveryPolicy(config, model).start(query)
    assert reaction.recovery_plan is not None
    run = bench.LiveRun()
    n = bench.BEFORE + 200
    run.q = [q0.copy() for _ in range(n)]
    run.v = [np.zeros(7) for _ in range(n)]
    run.stamps = [i * bench.DT for i in range(n)]
    run.taken = [(fail, reaction)]
    figures = bench.replay_rounds(run, 'RElbj', 2)
    a, b, c = bench.VARIANTS
    assert figures.tracked == {a: 0, b: 200, c: 200}
    for name in bench.VARIANTS:
        best = figures.best[name]
        assert best.shape == (200,) and np.all(np.isfinite(best)) and np.all(best > 0.0)
        assert len(figures.p99s[name]) == 2
        assert np.percentile(best, 99) <= min(figures.p99s[name]) + 1e-12
