"""Tests of the offline experiment runner (uosc_ros.experiments): short, real, deterministic.

Every run here is a real ControllerCore driving a real pybullet ArmEmulator for 0.1–0.3 s.
The measured acceleration comes from pybullet's integration (independent of Pinocchio), so
the prediction checks compare two different dynamics implementations.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import matplotlib.image
import numpy as np
import pytest

from uosc_ros.config import COMAN_JOINTS
from uosc_ros.core.controller import ControllerCore
from uosc_ros.errors import ConfigError
from uosc_ros.experiments import metrics, runner
from uosc_ros.experiments.__main__ import main
from uosc_ros.experiments.csvio import columns, read_csv, write_csv
from uosc_ros.experiments.pushes import push_schedule
from uosc_ros.experiments.scenarios import (
    PushSpec,
    load_scenario,
    resolve_joint,
    scenario_dir,
    scenario_from_mapping,
)
from uosc_ros.experiments.suite import ALL_SCENARIOS, run_experiment
from uosc_ros.types import TaskTarget

PREDICTION_RTOL = 1e-6  # relative residual allowed before any joint-limit contact
ACC_FLOOR = 1e-2  # [m/s²] denominator floor of the relative residual


def short(name: str, duration: float = 0.3, fail_time: float = 0.05, **changes: object):
    """A scenario file shortened for tests (failure early so the run sees it)."""
    sc = load_scenario(name).with_overrides(duration=duration)
    return dataclasses.replace(sc, fail_time=fail_time, snapshots=(), **changes)


def relative_residual(log: runner.RunLog, predicted: np.ndarray) -> np.ndarray:
    mask = metrics.prediction_mask(log)
    assert mask.sum() > 0.5 * mask.shape[0], 'too few ticks before a limit contact'
    r = np.linalg.norm(log.x_dd_meas[mask] - predicted[mask], axis=1)
    return r / np.maximum(np.linalg.norm(log.x_dd_meas[mask], axis=1), ACC_FLOOR)


def after_failure(log: runner.RunLog) -> np.ndarray:
    assert log.t_fail is not None
    return log.t >= log.t_fail - 0.5 * log.dt


def test_every_scenario_file_loads() -> None:
    """Each packaged scenario parses, names a real joint, and `all` covers them all."""
    # compare.yaml and recovery*.yaml are the rows x cases files of `uosc-experiments compare`
    # and `uosc-experiments recovery`, not scenarios.
    grids = ('compare', 'recovery', 'recovery-moving')
    names = sorted(p.stem for p in scenario_dir().glob('*.yaml') if p.stem not in grids)
    assert sorted(ALL_SCENARIOS) == names
    for name in names:
        sc = load_scenario(name)
        assert sc.fail_joint in COMAN_JOINTS
        assert len(sc.start_q) == len(COMAN_JOINTS)
        assert sc.runs


def test_scenario_validation_and_joint_names() -> None:
    """Paper joint names map to URDF names; unknown keys, modes and joints are rejected."""
    assert resolve_joint('ShP') == 'RShSag'
    assert resolve_joint('shr') == 'RShLat'
    assert resolve_joint('ShY') == 'RShYaw'
    assert resolve_joint('RElbj') == 'RElbj'
    with pytest.raises(ConfigError):
        resolve_joint('knee')
    with pytest.raises(ConfigError):
        scenario_from_mapping({'name': 'x', 'runs': [{'mode': 'osc'}], 'durration': 1.0})
    with pytest.raises(ConfigError):
        scenario_from_mapping({'name': 'x', 'runs': [{'mode': 'pid'}]})


def test_free_swing_matches_xu2_plus_jdot_qdot() -> None:
    """Fig. 2: with Γ = SᵀS̄ᵀ(b+g), the measured ẍ equals ẍ_u2 + J̇q̇ to < 1e-6 relative,
    the failed joint gets exactly 0 N·m, and the arm really swings (ẍ is not ~0)."""
    sc = short('free-swing')
    log = runner.run(sc, sc.runs[0], progress=False)
    post = after_failure(log)
    assert np.all(log.tau[post, 0] == 0.0)
    assert np.any(log.tau[~post, 0] != 0.0)  # it was actuated before
    assert np.max(np.linalg.norm(log.x_dd_meas[post], axis=1)) > 0.5  # [m/s²]
    assert relative_residual(log, log.x_u2 + log.jdot_qdot).max() < PREDICTION_RTOL


def test_regulation_matches_eq25_prediction() -> None:
    """Fig. 3: under eq. 16 the measured ẍ equals eq. 25 (ẍ_a + ẍ_u1 + ẍ_u2 + J̇q̇) and the
    model prediction J A⁻¹(Γ − h) + J̇q̇ to < 1e-6 relative; τ_ShP is exactly 0 after the
    failure; and the task terms are not trivially zero (ẍ_a carries the regulation)."""
    sc = short('regulation')
    log = runner.run(sc, sc.runs[0], progress=False)
    post = after_failure(log)
    assert np.all(log.tau[post, 0] == 0.0)
    assert relative_residual(log, log.x_dd_eq25).max() < PREDICTION_RTOL
    assert relative_residual(log, log.x_dd_pred).max() < PREDICTION_RTOL
    assert np.max(np.abs(log.x_a[post])) > 0.1


def test_qp_run_prediction_and_failed_joint_torque() -> None:
    """The QP mode (eq. 28–31) keeps the prediction exact and τ on the failed joint 0; a
    ShR failure (--fail-joint) zeroes RShLat instead of RShSag."""
    sc = short('tracking', duration=0.2, fail_time=0.0).with_overrides(fail_joint='ShR')
    qp = next(r for r in sc.runs if r.mode == 'qp')
    log = runner.run(sc, qp, progress=False)
    assert np.all(log.tau[:, 1] == 0.0)
    assert np.any(log.tau[:, 0] != 0.0)
    assert relative_residual(log, log.x_dd_pred).max() < PREDICTION_RTOL


def test_eq28_cost_agrees_with_the_task_qp() -> None:
    """The logged cost (eq. 28 from the decomposition) equals TaskQp's own cost at its
    optimum, to 1e-9 relative, on an under-actuated state with motion."""
    sc = load_scenario('tracking')
    cfg = runner.controller_config(sc, next(r for r in sc.runs if r.mode == 'qp'))
    core = ControllerCore(cfg)
    q = np.array(sc.start_q)
    v = np.array([0.3, -0.2, 0.1, 0.4, -0.3, 0.2, 0.1])
    core.set_fault_mask([1, 0, 0, 0, 0, 0, 0])
    x0 = core.model.ee_position(q)
    out = core.step(q, v, TaskTarget(x0 + [0.01, -0.02, 0.01]))
    d = out.decomposition
    cost = runner.eq28_cost(
        np.array(cfg.task_qp.h_a),
        np.array(cfg.task_qp.h_u),
        out.x_dd_ref,
        d.x_a,
        d.x_u1,
        d.x_u2,
        d.jdot_qdot,
    )
    assert out.solution is not None and out.solution.found
    assert cost == pytest.approx(out.solution.cost, rel=1e-9)


def test_push_residual_is_task_space_compliance_times_force() -> None:
    """During a push F at the hand, ẍ_meas − ẍ_pred = J A⁻¹ Jᵀ F (the model does not know
    F): checks that the force is applied at the controlled point, to 1e-6 relative."""
    pushes = PushSpec(seed=3, magnitude=(30.0, 30.0), duration=0.05, period=0.05, start=0.02)
    sc = short('robustness', duration=0.15, fail_time=0.0, pushes=pushes)
    log = runner.run(sc, sc.runs[0], progress=False)
    pushed = np.flatnonzero(np.any(log.force != 0.0, axis=1))
    assert pushed.size > 20
    assert np.allclose(np.linalg.norm(log.force[pushed], axis=1), 30.0)
    model = ControllerCore(runner.controller_config(sc, sc.runs[0])).model
    state = model.new_state()
    for i in pushed:
        model.update(state, log.q[i], log.v[i])
        a_inv_jt = np.linalg.solve(state.A, state.J.T)
        expected = state.J @ a_inv_jt @ log.force[i]
        got = log.x_dd_meas[i] - log.x_dd_pred[i]
        assert np.linalg.norm(got - expected) < PREDICTION_RTOL * np.linalg.norm(expected)


def test_push_schedule_is_seeded_and_in_range() -> None:
    """Same seed, same pushes; magnitudes inside the range; none before start, the last
    one ending a period before the end."""
    spec = PushSpec(seed=5, magnitude=(20.0, 40.0), duration=0.2, period=1.0, start=0.5)
    a = push_schedule(spec, 0.3, 6.0)
    b = push_schedule(spec, 0.3, 6.0)
    assert len(a) >= 4
    for p, p2 in zip(a, b, strict=True):
        assert p.t_on == p2.t_on and np.array_equal(p.force, p2.force)
        assert 20.0 <= np.linalg.norm(p.force) <= 40.0
        assert p.t_on >= 0.8 - 1e-12
        assert p.t_off - p.t_on == pytest.approx(0.2)
    assert a[-1].t_off <= 6.0 - spec.period  # time to recover after the last one


def test_outputs_exist_and_parse(tmp_path: Path) -> None:
    """run_experiment writes a CSV per run with the documented columns and one row per
    tick, a PNG matplotlib can read, and a Markdown file holding the error table."""
    sc = dataclasses.replace(short('tracking', duration=0.1, fail_time=0.0), snapshots=(0.05,))
    result = run_experiment(sc, tmp_path, mismatch='off', progress=False)
    assert len(result.csvs) == len(sc.runs)
    for path, log in zip(result.csvs, result.logs, strict=True):
        header, numeric, text = read_csv(path)
        assert header == columns(COMAN_JOINTS)
        assert numeric.shape == (100, len(header) - 3)
        assert np.all(np.isfinite(numeric))
        assert np.allclose(numeric[:, 0], log.t)
        col = header.index('tau_RShSag')
        assert np.all(numeric[:, col] == 0.0)
        assert {row[1] for row in text} <= {'ok'} | {s for s in log.status}
    for fig in result.figures:
        image = matplotlib.image.imread(fig)
        assert image.ndim == 3 and image.shape[0] > 200 and image.shape[1] > 200
    assert result.markdown is not None
    md = result.markdown.read_text()
    assert '| run | model | RMS x | RMS y | RMS z |' in md
    assert md.count('| osc |') >= 1 and md.count('| qp |') >= 1


def test_same_run_twice_gives_identical_csv(tmp_path: Path) -> None:
    """Determinism: two runs with model mismatch (masses, friction, encoder noise) write
    byte-identical CSVs; a different mismatch seed changes them."""
    sc = short('regulation', duration=0.15, fail_time=0.02)
    paths = []
    for i, seed in enumerate((0, 0, 1)):
        mm = {**sc.mismatch, 'seed': seed}
        log = runner.run(dataclasses.replace(sc, mismatch=mm), sc.runs[0], True, progress=False)
        paths.append(write_csv(log, tmp_path / f'run{i}.csv'))
    assert paths[0].read_bytes() == paths[1].read_bytes()
    assert paths[0].read_bytes() != paths[2].read_bytes()


def test_cli_runs_a_short_regulation(tmp_path: Path) -> None:
    """`uosc-experiments regulation --fail-joint ShY --duration 0.4` exits 0, writes the
    Markdown and CSV, and RShYaw carries torque before its failure at t = 0.3 s and
    exactly none after; an unknown joint name exits 2."""
    code = main(
        ['regulation', '--out', str(tmp_path), '--duration', '0.4', '--fail-joint', 'ShY',
         '--no-progress', '--no-snapshots']
    )  # fmt: skip
    assert code == 0
    assert (tmp_path / 'regulation' / 'regulation.md').is_file()
    header, numeric, _ = read_csv(tmp_path / 'regulation' / 'osc.csv')
    assert numeric.shape[0] == 400
    t, tau = numeric[:, 0], numeric[:, header.index('tau_RShYaw')]
    assert np.any(tau[t < 0.3 - 1e-9] != 0.0)
    assert np.all(tau[t >= 0.3 - 1e-9] == 0.0)
    assert main(['regulation', '--out', str(tmp_path), '--fail-joint', 'knee']) == 2
