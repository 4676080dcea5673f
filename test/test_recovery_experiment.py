"""Tests of the recovery grid experiment (uosc_ros.experiments.recovery, .recovery_report)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from uosc_ros.emulator.arm import ArmEmulator
from uosc_ros.emulator.config import EmulatorConfig
from uosc_ros.errors import ConfigError
from uosc_ros.experiments.__main__ import main
from uosc_ros.experiments.recovery import (
    LIVE_ANNOUNCE_DELAY,
    _run_core,
    load_recovery_spec,
    run,
)
from uosc_ros.experiments.robots import PANDA_JOINTS, panda_urdf, robot_description
from uosc_ros.experiments.scenarios import scenario_from_mapping
from uosc_ros.model import RobotModel
from uosc_ros.reactions.plan_clock import FixedLatency
from uosc_ros.resources import urdf_path


def test_grid_is_every_joint_at_every_posture() -> None:
    """recovery.yaml expands to the COMAN+ arm's 7 joints × 6 postures regulation cases
    (failure at 0.3 s, 3 s after it), the two triangle cases (failure at 1.5 s), the three
    two-joint cases and the Panda's 7 joints at its start posture; every start posture keeps
    0.1 rad from every limit of its own arm (checked against each URDF's limits, read by
    Pinocchio)."""
    spec = load_recovery_spec()
    names = [c.name for c in spec.cases]
    assert len(names) == 54 and len(set(names)) == 54
    coman = [c for c in spec.cases if c.scenario.robot == 'coman']
    panda = [c for c in spec.cases if c.scenario.robot == 'panda']
    assert len(coman) == 47 and len(panda) == 7
    several = [c for c in coman if len(c.scenario.fail_joints) > 1]
    assert [len(c.scenario.fail_joints) for c in several] == [2, 2, 2]
    regulation = [c for c in coman if not c.name.startswith('triangle') and c not in several]
    assert {c.scenario.fail_joint for c in regulation} == set(
        RobotModel(urdf_path(), 'RBall').joint_names
    )
    assert {c.scenario.fail_joint for c in panda} == set(PANDA_JOINTS)
    assert all(
        c.scenario.fail_time == 0.3 and c.scenario.duration == 3.3
        for c in regulation + panda + several
    )
    tri = [c for c in coman if c.name.startswith('triangle')]
    assert [c.scenario.fail_time for c in tri] == [1.5, 1.5]
    limits = {
        'coman': RobotModel(urdf_path(), 'RBall').limits,
        'panda': RobotModel(panda_urdf(), 'panda_hand', list(PANDA_JOINTS)).limits,
    }
    for case in spec.cases:
        lim = limits[case.scenario.robot]
        q = np.array(case.scenario.start_q)
        assert np.all(np.minimum(q - lim.lower, lim.upper - q) >= 0.1)


def test_panda_rigid_hand_copy_is_the_locked_arm() -> None:
    """The Panda's URDF the experiments load (fingers fixed, no meshes) is the arm
    example-robot-data's panda.urdf describes with the fingers locked at 0: at the grid's
    start posture and a second one, Pinocchio's hand position and gravity torques on the
    copy equal those of the original with the fingers locked (to 1e-12), and pybullet's hand
    position on the copy (the emulator's ``ee_position``) equals Pinocchio's to 1e-6 m."""
    arm = robot_description('panda')
    copy = arm.model()
    original = RobotModel(panda_urdf(), 'panda_hand', list(PANDA_JOINTS))
    start = next(c.scenario for c in load_recovery_spec().cases if c.scenario.robot == 'panda')
    for q in (np.array(start.start_q), np.array([0.5, 0.3, -0.4, -1.5, 0.6, 1.2, -0.3])):
        np.testing.assert_allclose(copy.ee_position(q), original.ee_position(q), atol=1e-12)
        np.testing.assert_allclose(copy.gravity_torque(q), original.gravity_torque(q), atol=1e-12)
        config = EmulatorConfig(
            urdf=str(arm.urdf()), joints=arm.joints, ee_link=arm.hand_frame,
            initial_q=tuple(q), watchdog_steps=0,
        )  # fmt: skip
        with ArmEmulator(config) as emu:
            emu.reset(q)
            np.testing.assert_allclose(emu.ee_position(), copy.ee_position(q), atol=1e-6)


def test_panda_case_runs_through_the_core() -> None:
    """A Panda case of the grid (panda_joint5 failing at the start posture) runs through the
    experiment's core path (the factory's core in dynamics_qp mode, fault_plan.kind recovery,
    its InlineRecovery, the pybullet Panda) for 0.5 s after the failure: every command sent
    to the failed joint after the failure is exactly 0 N·m, the hand stays within 5 cm of its
    target (the QP alone lets it fall about 50 cm in that time), no actuated joint reaches a
    stop, and the recovery re-plans (its equilibrium reaches the target: e* < 1 mm)."""
    spec = load_recovery_spec().shortened(0.5, ['panda-panda_joint5'])
    case = spec.cases[0]
    row = next(r for r in spec.rows if r.label == 'recovery')
    result = run(case, row, robot_description('panda').model(), FixedLatency(0.05))
    assert result.failed_torque == 0.0
    assert result.peak < 0.05 and result.contact_actuated == 0
    assert result.e_star < 1e-3 and result.replans >= 3


def test_two_joint_case_runs_through_the_core() -> None:
    """A two-joint case of the grid (RElbj and RWrj1 failing together at q0) runs through the
    recovery row's core path (the factory's core, fault_plan.kind recovery, its
    InlineRecovery, the pybullet arm) for 0.3 s after the failure: the log's failed set is
    exactly those two joints, the controller was given both in its mask from the failure on
    (and neither before), every command sent to either after the failure is exactly 0 N·m,
    and the commands are finite."""
    spec = load_recovery_spec().shortened(0.3, ['q0-RElbj+RWrj1'])
    case = spec.cases[0]
    row = next(r for r in spec.rows if r.label == 'recovery')
    model = RobotModel(urdf_path(), 'RBall')
    log, source = _run_core(case, row, model, FixedLatency(0.05), None)
    assert source is not None
    both = [model.joint_names.index('RElbj'), model.joint_names.index('RWrj1')]
    assert sorted(np.flatnonzero(log.failed).tolist()) == sorted(both)
    after = log.t >= case.scenario.fail_time - 0.5 * log.dt
    assert after.any() and (~after).any()
    assert np.all(log.tau[after][:, both] == 0.0)
    assert np.any(log.tau[~after][:, both] != 0.0)  # they were driven before the failure
    assert np.all(np.isfinite(log.tau))


def test_failure_joints_are_validated() -> None:
    """``failure: {joints: [...]}`` resolves paper names to URDF names and keeps the order;
    ``joint`` and ``joints`` together, an empty list, a bare string, an unknown joint and a
    joint named twice (also as URDF and paper name) are each a ``ConfigError``."""
    base = {'name': 's', 'runs': [{'mode': 'osc'}]}
    sc = scenario_from_mapping({**base, 'failure': {'joints': ['WrP', 'RElbj'], 'time': 0.1}})
    assert sc.fail_joints == ('RWrj1', 'RElbj') and sc.fail_joint is None
    assert scenario_from_mapping({**base, 'failure': {'joint': 'ElP'}}).fail_joint == 'RElbj'
    bad = [
        ({'joint': 'RElbj', 'joints': ['RWrj1']}, 'not both'),
        ({'joints': []}, 'non-empty list'),
        ({'joints': 'RElbj'}, 'non-empty list'),
        ({'joints': ['RElbj', 'LElbj']}, 'unknown joint'),
        ({'joints': ['RElbj', 'ElP']}, r"\['RElbj'\] more than once"),
    ]
    for failure, message in bad:
        with pytest.raises(ConfigError, match=message):
            scenario_from_mapping({**base, 'failure': failure})


def test_recovery_command_writes_the_table(tmp_path: Path) -> None:
    """``uosc-experiments recovery`` on one case, the recovery and the QP alone, 1 s after
    the elbow's failure: the table has both rows, e* = 0.00 cm, and the recovery's final
    error (read back from the results file) is below the QP alone's."""
    import json

    code = main([
        'recovery', '--rows', 'recovery', 'dynamics_qp-1step', '--cases', 'q0-RElbj',
        '--after', '1.0', '--latency', '0.05', '--out', str(tmp_path), '--no-progress',
        '--workers', '1',
    ])  # fmt: skip
    assert code == 0
    text = (tmp_path / 'table-grid.md').read_text()
    assert '| q0-RElbj | recovery | 0.00 |' in text and '| q0-RElbj | dynamics_qp-1step |' in text
    data = json.loads((tmp_path / 'results-grid.json').read_text())
    results = {r['row']: r for r in data['results']}
    assert data['provenance']['timing'] == {'mode': 'fixed', 'seconds': 0.05, 'name': 'fixed',
                                            'announce_delay': LIVE_ANNOUNCE_DELAY}  # fmt: skip
    assert data['provenance']['executor'] == 'serial' and data['tasks'] == []
    assert results['recovery']['final'] < results['dynamics_qp-1step']['final']
    assert results['recovery']['replans'] >= 5


def test_a_scenario_names_a_known_arm_and_its_joints() -> None:
    """A scenario's ``robot`` selects the arm whose joint names its failure may use: the
    Panda's joint is accepted on the Panda and rejected on the default COMAN+ arm (and the
    reverse), and an unknown arm is a ``ConfigError`` naming the known ones."""
    base = {'name': 's', 'runs': [{'mode': 'osc'}]}
    panda = scenario_from_mapping({**base, 'robot': 'panda',
                                   'failure': {'joint': 'panda_joint4', 'time': 0.1}})  # fmt: skip
    assert panda.robot == 'panda' and panda.fail_joint == 'panda_joint4'
    with pytest.raises(ConfigError, match='unknown joint'):
        scenario_from_mapping({**base, 'failure': {'joint': 'panda_joint4'}})
    with pytest.raises(ConfigError, match='unknown joint'):
        scenario_from_mapping({**base, 'robot': 'panda', 'failure': {'joint': 'RElbj'}})
    with pytest.raises(ConfigError, match=r"unknown robot 'ur5'.*coman.*panda"):
        scenario_from_mapping({**base, 'robot': 'ur5'})


def test_the_grid_tells_the_controller_of_the_failure_announce_delay_late() -> None:
    """``announce_delay`` (the CLI's ``--announce-delay``, default the live nodes' 1 ms):
    the elbow's command is the law's own (not 0) for the 30 ms after the failure in which
    the controller does not know of it yet, and exactly 0 N·m from the tick it is told on;
    told on time (0), it is 0 from the failure's tick. (The emulator applies nothing on the
    failed joint either way.)"""
    spec = load_recovery_spec().shortened(0.2, ['q0-RElbj'])
    case = spec.cases[0]
    row = next(r for r in spec.rows if r.label == 'recovery')
    model = RobotModel(urdf_path(), 'RBall')
    for delay in (0.03, 0.0):
        log, _ = _run_core(case, row, model, FixedLatency(0.05), None, delay)
        k = int(np.flatnonzero(log.failed)[0])
        after = log.t >= log.t_fail - 0.5 * log.dt
        told = log.t >= log.t_fail + delay - 0.5 * log.dt
        assert np.all(log.tau[told, k] == 0.0)
        unknown = after & ~told  # the failure happened, the controller not told yet
        assert np.count_nonzero(unknown) == round(delay / log.dt)
        assert np.all(log.tau[unknown, k] != 0.0)
