"""Tests of the recovery grid experiment (uosc_ros.experiments.recovery, .recovery_report)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from uosc_ros.experiments.__main__ import main
from uosc_ros.experiments.recovery import load_recovery_spec
from uosc_ros.model import RobotModel
from uosc_ros.resources import urdf_path


def test_grid_is_every_joint_at_every_posture() -> None:
    """recovery.yaml expands to 7 joints × 6 postures regulation cases (failure at 0.3 s, 3 s
    after it) and the two triangle cases (failure at 1.5 s); every start posture keeps
    0.1 rad from every limit (checked against the URDF's limits)."""
    spec = load_recovery_spec()
    names = [c.name for c in spec.cases]
    assert len(names) == 44 and len(set(names)) == 44
    regulation = [c for c in spec.cases if not c.name.startswith('triangle')]
    assert {c.scenario.fail_joint for c in regulation} == set(
        RobotModel(urdf_path(), 'RBall').joint_names
    )
    assert all(c.scenario.fail_time == 0.3 and c.scenario.duration == 3.3 for c in regulation)
    tri = [c for c in spec.cases if c.name.startswith('triangle')]
    assert [c.scenario.fail_time for c in tri] == [1.5, 1.5]
    lim = RobotModel(urdf_path(), 'RBall').limits
    for case in spec.cases:
        q = np.array(case.scenario.start_q)
        assert np.all(np.minimum(q - lim.lower, lim.upper - q) >= 0.1)


def test_recovery_command_writes_the_table(tmp_path: Path) -> None:
    """``uosc-experiments recovery`` on one case, the recovery and the QP alone, 1 s after
    the elbow's failure: the table has both rows, e* = 0.00 cm, and the recovery's final
    error (read back from the results file) is below the QP alone's."""
    import json

    code = main([
        'recovery', '--rows', 'recovery', 'dynamics_qp-1step', '--cases', 'q0-RElbj',
        '--after', '1.0', '--latency', '0.05', '--out', str(tmp_path), '--no-progress',
    ])  # fmt: skip
    assert code == 0
    text = (tmp_path / 'table-grid.md').read_text()
    assert '| q0-RElbj | recovery | 0.00 |' in text and '| q0-RElbj | dynamics_qp-1step |' in text
    results = {r['row']: r for r in json.loads((tmp_path / 'results-grid.json').read_text())}
    assert results['recovery']['final'] < results['dynamics_qp-1step']['final']
    assert results['recovery']['replans'] >= 5
