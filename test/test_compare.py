"""The comparison of issue 8 (``uosc-experiments compare``), on a short version.

Two cases (the documented regulation and the triangle), 0.4 s after the failure, every row
of ``config/scenarios/compare.yaml``, TSID included: the suite builds ``.venv-tsid`` itself,
so a TSID that does not set up or start fails the tests with its log. The checks use the
logs' raw arrays and the URDF itself, not the metrics code they test.
"""

from __future__ import annotations

import dataclasses
import re
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from uosc_ros.config import COMAN_JOINTS
from uosc_ros.errors import ConfigError
from uosc_ros.experiments import compare_metrics as metrics
from uosc_ros.experiments import compare_report as report
from uosc_ros.experiments.compare import CaseLog, run_case, run_compare
from uosc_ros.experiments.compare_spec import CompareSpec, load_compare_spec
from uosc_ros.peers.tsid_client import TsidUnavailableError, ensure_tsid_env
from uosc_ros.resources import urdf_path

pytestmark = [pytest.mark.slow]

SHORT_CASES = ('reg-q0', 'triangle')
AFTER = 0.4  # [s] simulated after each failure
RAW_TOL = 1e-9  # [N·m] recomputed raw command vs the applied one when nothing was clipped


def urdf_limits() -> dict[str, tuple[float, float, float, float]]:
    """(lower, upper, effort, velocity) per joint, read from the URDF text."""
    root = ET.parse(urdf_path()).getroot()
    out = {}
    for joint in root.iter('joint'):
        lim = joint.find('limit')
        if lim is not None and joint.get('type') == 'revolute':
            out[str(joint.get('name'))] = (
                float(lim.get('lower', 'nan')),
                float(lim.get('upper', 'nan')),
                float(lim.get('effort', 'nan')),
                float(lim.get('velocity', 'nan')),
            )
    return out


@pytest.fixture(scope='module')
def spec() -> CompareSpec:
    """The short comparison with every row; .venv-tsid is built here if it is missing (the
    set-up script's output is in the failure)."""
    try:
        ensure_tsid_env()
    except TsidUnavailableError as exc:
        pytest.fail(f'the TSID row cannot run: {exc}')
    return load_compare_spec().shortened(AFTER, SHORT_CASES)


@pytest.fixture(scope='module')
def logs(spec: CompareSpec) -> dict[tuple[str, str], CaseLog]:
    """Every case and row simulated once; a TSID server that does not start or dies fails
    here with its log."""
    try:
        return run_compare(spec, progress=False, replay=(spec.candidate,), repeats=1)
    except TsidUnavailableError as exc:
        pytest.fail(f'the TSID row failed: {exc}')


def test_spec_cases_and_start_postures() -> None:
    """compare.yaml has the issue's cases (≥ 5 ShP regulations at t = 0.3 s for 1.5 s, ShR
    and ShY failures, the 3 s triangle with ShP failed at 0) and every start posture is at
    least ``start_margin`` inside the URDF's limits; a posture too close is refused."""
    spec = load_compare_spec()
    lim = urdf_limits()
    lower = np.array([lim[j][0] for j in COMAN_JOINTS])
    upper = np.array([lim[j][1] for j in COMAN_JOINTS])
    reg = [c for c in spec.cases if c.group == 'regulation']
    assert len(reg) >= 5
    for c in reg:
        assert c.scenario.fail_joint == 'RShSag'
        assert c.scenario.fail_time == pytest.approx(0.3)
        assert c.scenario.duration == pytest.approx(1.8)
    assert reg[0].scenario.start_q == (0.56, -0.2, 0.0, -1.0, 0.0, 0.0, 0.0)
    assert {c.scenario.fail_joint for c in spec.cases if c.group == 'failure'} == {
        'RShLat',
        'RShYaw',
    }
    (tri,) = [c for c in spec.cases if c.group == 'tracking']
    assert tri.scenario.trajectory.kind == 'triangle' and tri.scenario.fail_time == 0.0
    assert tri.scenario.trajectory.duration == pytest.approx(3.0)
    for c in spec.cases:
        q = np.array(c.scenario.start_q)
        assert np.all(q - lower >= spec.start_margin), c.name
        assert np.all(upper - q >= spec.start_margin), c.name
    labels = {r.label for r in spec.rows}
    assert {'osc', 'qp', 'dynamics_qp', 'tsid'} <= labels
    bad = dataclasses.replace(
        spec.cases[0],
        scenario=dataclasses.replace(spec.cases[0].scenario, start_q=(0.56, -0.05) + (0.0,) * 5),
    )
    with pytest.raises(ConfigError):
        run_compare(dataclasses.replace(spec, cases=(bad,)), progress=False)


def test_failed_joint_torque_is_exactly_zero(
    spec: CompareSpec, logs: dict[tuple[str, str], CaseLog]
) -> None:
    """Every case was run by every row, the TSID peer included; every row sends exactly
    0.0 N·m to the failed joint from the failure tick on (TSID's [0, 0] bound included), and
    something else before it where there is a before."""
    assert set(logs) == {(c, r.label) for c in SHORT_CASES for r in spec.rows}
    assert spec.peer in {r.label for r in spec.rows}
    for (case, row), log in logs.items():
        after = log.t >= log.t_fail - 0.5 * log.dt
        assert np.all(log.tau[after][:, log.failed] == 0.0), (case, row)
        if (~after).any():
            assert np.abs(log.tau[~after][:, log.failed]).max() > 0.0, (case, row)


def test_commands_within_torque_limits(logs: dict[tuple[str, str], CaseLog]) -> None:
    """Every command sent is finite and inside the URDF's effort limits."""
    lim = urdf_limits()
    effort = np.array([lim[j][2] for j in COMAN_JOINTS])
    for key, log in logs.items():
        assert np.all(np.isfinite(log.tau)), key
        assert np.all(np.abs(log.tau) <= effort), key


def test_raw_command_is_the_applied_one_when_inside(logs: dict[tuple[str, str], CaseLog]) -> None:
    """The recomputed raw command (eq. 16 at the used reference; A q̈ + b + g of the dynamics
    QP) equals the applied torque on actuated joints wherever it is inside the limits."""
    for key, log in logs.items():
        act = ~log.failed
        raw, tau = log.raw[:, act], log.tau[:, act]
        inside = np.all((raw >= log.torque_lower[act]) & (raw <= log.torque_upper[act]), axis=1)
        assert inside.sum() > 0.5 * inside.shape[0], key
        np.testing.assert_allclose(raw[inside], tau[inside], rtol=0.0, atol=RAW_TOL)


def test_dynamics_qp_keeps_actuated_joints_off_the_stops(
    spec: CompareSpec, logs: dict[tuple[str, str], CaseLog]
) -> None:
    """In the documented case, dynamics_qp keeps every actuated joint more than 1 mrad from
    its URDF limits (checked on the joint angles), and its metrics say 0 contacts; the raw
    QP torque never leaves the limits."""
    lim = urdf_limits()
    log = logs['reg-q0', spec.candidate]
    for i, joint in enumerate(COMAN_JOINTS):
        if log.failed[i]:
            continue
        lo, hi, effort, _ = lim[joint]
        gap = np.minimum(log.q[:, i] - lo, hi - log.q[:, i])
        assert gap.min() > 1e-3, joint
        assert np.abs(log.raw[:, i]).max() <= effort + 1e-6, joint
    m = metrics.case_metrics(log)
    assert m.contact_actuated == 0 and m.clipped == 0
    assert log.compute_replay is not None and np.all(log.compute_replay > 0.0)


def test_tables_parse_and_match_the_logs(
    spec: CompareSpec, logs: dict[tuple[str, str], CaseLog], tmp_path: Path
) -> None:
    """compare.md and the PNGs are written; each case table has one line per row with 21
    cells (the last the fault reaction, for the rows that plan), its RMS ‖e‖ is the RMS of
    ‖x − x_d‖ from the failure on, to the 0.01 cm printed, and its over-speed count is that
    of the logged actuated velocities against the URDF's velocity limits (read from the
    URDF text)."""
    path = report.write_report(spec, logs, tmp_path, wall_time=1.0)
    text = path.read_text()
    for case in SHORT_CASES:
        assert (tmp_path / f'{case}.png').stat().st_size > 1000
        section = text.split(f'## {case}\n', 1)[1].split('\n## ', 1)[0]
        rows = [ln for ln in section.splitlines() if ln.startswith('| ') and '---' not in ln]
        table = {
            cells[0]: cells
            for cells in ([c.strip() for c in ln.strip('|').split('|')] for ln in rows[1:])
        }
        assert set(table) == {r.label for r in spec.rows}
        for label, cells in table.items():
            assert len(cells) == 21
            log = logs[case, label]
            assert cells[20].split(',')[0] == (log.reaction or '–')
            after = log.t >= log.t_fail - 0.5 * log.dt
            rms = np.sqrt(np.mean(np.sum((log.x - log.x_des)[after] ** 2, axis=1)))
            assert float(cells[4]) == pytest.approx(100 * rms, abs=0.006)
            # Over-speed ticks of actuated joints, from the logged velocities and the URDF.
            v_max = np.array([urdf_limits()[j][3] for j in log.joints])[~log.failed]
            fast = (np.abs(log.v[:, ~log.failed]) > v_max + metrics.SPEED_TOL).any(axis=1)
            assert int(cells[13]) == int(fast.sum())
    assert (tmp_path / 'summary.png').is_file()
    assert re.search(
        r'\| zero actuated-joint limit contacts in every case \| (yes|\*\*no\*\*) \|', text
    )


def test_targets_can_fail(spec: CompareSpec, logs: dict[tuple[str, str], CaseLog]) -> None:
    """The target checks react: one actuated contact, one clipped tick or a slow p99 given to
    the candidate turns the corresponding target to not met."""
    m = metrics.all_metrics(spec, logs)
    key = ('reg-q0', spec.candidate)
    for change, name in (
        ({'contact_actuated': 1}, 'contacts'),
        ({'clipped': 1}, 'outside the limits'),
        ({'compute_p99': 1.0, 'replay_p99': 1.0}, 'compute p99'),
    ):
        changed = {**m, key: dataclasses.replace(m[key], **change)}
        (target,) = [t for t in metrics.targets(spec, changed) if name in t.name]
        assert not target.met


def test_runs_are_deterministic(spec: CompareSpec, logs: dict[tuple[str, str], CaseLog]) -> None:
    """The same case and row simulated again give the same joint angles, torques and hand
    positions, bit for bit (only compute times differ)."""
    case = next(c for c in spec.cases if c.name == 'reg-q0')
    for row in spec.rows:
        if row.label not in (spec.candidate, spec.peer, spec.reference):
            continue
        again = run_case(case, row)
        first = logs['reg-q0', row.label]
        for name in ('q', 'tau', 'raw', 'x', 'contact'):
            assert np.array_equal(getattr(first, name), getattr(again, name)), (row.label, name)
