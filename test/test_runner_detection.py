"""The offline runner with the failure detector (``runner.run(detection=...)``): the same
loop (experiments.simulate) and core as every experiment, with the detector the node's
supervisor runs (experiments.controllers.DetectingController).

Independent side: the emulator fails the joint; the commanded torque in the log shows when
the core took the joint as un-actuated (the core gives such a joint exactly 0 N·m).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from uosc_ros.experiments import runner
from uosc_ros.experiments.scenarios import load_scenario

FAIL_TIME = 0.3  # [s] the regulation has settled, the filters are warm


@pytest.fixture(scope='module')
def scenario() -> runner.Scenario:
    sc = load_scenario('regulation').with_overrides(duration=0.5)
    return dataclasses.replace(sc, fail_time=FAIL_TIME, snapshots=())


def _zero_from(log: runner.RunLog, joint: int) -> float:
    """The first time from which the failed joint's command stays exactly 0 [s]."""
    nonzero = np.flatnonzero(log.tau[:, joint] != 0.0)
    return float(log.t[nonzero[-1] + 1]) if nonzero.size else 0.0


def test_silent_failure_is_found_by_the_detector_in_the_runner(
    scenario: runner.Scenario,
) -> None:
    """``silent``: the core is not told of RShSag's failure, yet its command to RShSag is
    exactly 0 from at most 50 ms after the failure (the detector latched it), and not
    before the failure; ``off`` zeroes it at the failure's own tick; ``announced`` (detector
    beside the announced mask) commands exactly what ``off`` commands: no false alarm
    changed anything."""
    spec = scenario.runs[0]
    joint = list(runner.load_controller_config().joints).index('RShSag')
    off = runner.run(scenario, spec, progress=False, snapshots=False)
    silent = runner.run(scenario, spec, progress=False, snapshots=False, detection='silent')
    announced = runner.run(scenario, spec, progress=False, snapshots=False, detection='announced')
    assert _zero_from(off, joint) == pytest.approx(FAIL_TIME)
    t_silent = _zero_from(silent, joint)
    assert FAIL_TIME < t_silent <= FAIL_TIME + 0.05, t_silent
    np.testing.assert_array_equal(announced.tau, off.tau)
    with pytest.raises(ValueError, match='detection'):
        runner.run(scenario, spec, progress=False, snapshots=False, detection='loud')  # type: ignore[arg-type]
