"""The detection grid of tools/evaluate_detection.py through the execution layer: the same
case results serially and on a two-worker Dask cluster (the tools' grids are tasks too)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip('distributed')
TOOLS = Path(__file__).resolve().parents[1] / 'tools'
sys.path.insert(0, str(TOOLS))  # the workers inherit sys.path (multiprocessing's spawn)

from detection_runs import grid_cases, run_grid  # noqa: E402

from uosc_ros.detection import DetectionConfig  # noqa: E402
from uosc_ros.experiments.execution import ExecutionOptions  # noqa: E402

pytestmark = pytest.mark.timeout(600)


def test_the_detection_grid_is_the_same_on_two_workers() -> None:
    """Three cases of the grid (two joints of q0 and the triangle): every silent run's
    first latch, delay and both hand RMS equal to the last bit on one worker and on two,
    in the cases' order."""
    cases = grid_cases(['osc'], False)
    picked = [cases[0], cases[len(cases) // 2], cases[-1]]
    config = DetectionConfig()
    one = run_grid(picked, config, ExecutionOptions(workers=1, progress=False))
    two = run_grid(picked, config, ExecutionOptions(workers=2, progress=False))
    assert [r.case for r in one] == [r.case for r in two] == picked
    for a, b in zip(one, two, strict=True):
        assert a.first == b.first and a.delay == b.delay
        np.testing.assert_array_equal(a.rms, b.rms)
    assert any(r.first is not None for r in one)  # a latch happened: the runs did detect
