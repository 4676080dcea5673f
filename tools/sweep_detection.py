"""How the detector's settings trade detection delay against false alarms (replayed offline).

Until the detector latches, the closed loop does not depend on it: the silent runs are
recorded once with the core never told (``osc``, every joint × posture × fraction of
``evaluate_detection.grid_cases``, 0.25 s after the failure, with and without the robustness
mismatch), plus a 3-minute calibration run without failures (pushes, mismatch and noise,
mode switches, triangles; seeds other than the 10-minute run's), and, with the mismatch, the
aftermath of each failure: the core told 20 ms after it (the detector's typical delay),
1.5 s recorded. Each setting is then replayed on the recorded states: first-latch delay over
the cases whose missing torque exceeds the threshold, wrong isolations, latches of other
joints in the aftermath, and false alarms of the calibration run.

    nice -n 15 python tools/sweep_detection.py [--cache /tmp/detection-sweep]
        [--workers N | --scheduler tcp://HOST:PORT]     # the recordings as tasks
"""

from __future__ import annotations

import argparse
import pickle
import sys
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

if __package__ in (None, ''):  # run as a script from a source checkout
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    sys.path.insert(0, str(Path(__file__).resolve().parent))

from uosc_ros.experiments.threads import pin_thread_environment

pin_thread_environment()  # before numpy loads (uosc_ros/experiments/threads.py)

from detection_runs import (
    DT,
    NAMED_POSTURES,
    ROBUSTNESS,
    TRIANGLE_START,
    Case,
    RepeatingTriangle,
    grid_cases,
    make_core,
    random_pushes,
)

from uosc_ros.config import COMAN_JOINTS
from uosc_ros.detection import DetectionConfig, FaultDetector
from uosc_ros.emulator.arm import ArmEmulator
from uosc_ros.emulator.config import EmulatorConfig, ModelMismatch
from uosc_ros.experiments.execution import GridTask, run_tasks
from uosc_ros.experiments.execution_cli import add_execution_arguments, execution_options
from uosc_ros.model import RobotModel
from uosc_ros.trajectory import HoldPosition, Trajectory, TriangleTrajectory

POST = 0.25  # [s] recorded after the failure
TOLD_AFTER = 0.02  # [s] the aftermath runs: the core learns of the failure this late
CALIBRATION_MINUTES, CALIBRATION_SEED = 3.0, 1
SETTINGS: list[dict[str, Any]] = [
    {},
    {'relative_threshold': 0.0, 'viscous_threshold': 0.0},
    {'relative_threshold': 0.0},
    {'relative_threshold': 0.1},
    {'viscous_threshold': 0.0},
    {'viscous_threshold': 0.2},
    {'speed_limit_scale': 1.0},
    {'observer_gain': 70.0, 'smoothing_gain': 70.0},
    {'observer_gain': 150.0, 'smoothing_gain': 150.0},
    {'observer_gain': 200.0, 'smoothing_gain': 200.0},
    {'noise_sigmas': 4.0},
    {'noise_sigmas': 5.0},
    {'threshold_floor': (0.2,)},
    {'persistence': 2},
    {'persistence': 6},
    {'isolation_margin': 0.0},
    {'isolation_margin': 0.3},
    {'combined_margin': 0.3},
    {'max_hand_force': 30.0},
    {'max_hand_force': 45.0},
]
HEADER = """# Settings sweep (replayed)

Command: `nice -n 15 python tools/sweep_detection.py` (the recordings are cached in
`--cache`; recording them takes about 10 minutes here). Each row changes the defaults of
`DetectionConfig` as listed. "missing > θ": silent failures whose missing torque at the
failure tick exceeds the failed joint's threshold (the delays are over these); "missed": of
these, not latched within 0.25 s; "wrong": first latch on another joint or before the
failure; "aftermath": latches of other joints in the 1.5 s after the core learned of the
failure (20 ms after it; with the mismatch only); "calibration alarms": latches in a
3-minute run without failures (pushes, mismatch and noise, mode switches, triangles; seeds
1 and 2, not those of the 10-minute run).
"""

SWEPT = sorted({key for overrides in SETTINGS for key in overrides})
Recording = dict[str, Any]


def record_case(case: Case, told: bool = False) -> Recording:
    """q, v (measured) and the command of a silent run whose core is never told (``told``:
    told ``TOLD_AFTER`` after the failure, run 1.5 s)."""
    core = make_core(case.mode)
    q0 = np.array(case.q0)
    emu = ArmEmulator(
        EmulatorConfig(
            initial_q=case.q0, mismatch=ROBUSTNESS if case.mismatch else ModelMismatch()
        )
    )
    emu.reset(q0)
    x0 = core.model.ee_position(q0)
    traj: Trajectory = (
        TriangleTrajectory(x0, t_start=TRIANGLE_START) if case.triangle else HoldPosition(x0)
    )
    n = int(round((case.t_fail + (1.5 if told else POST)) / DT))
    i_fail, i_told = int(round(case.t_fail / DT)), int(round((case.t_fail + TOLD_AFTER) / DT))
    q, v, tau = np.zeros((n, 7)), np.zeros((n, 7)), np.zeros((n, 7))
    missing = 0.0
    try:
        for i in range(n):
            if i == i_fail:
                emu.fail_joint(COMAN_JOINTS[case.joint], torque_fraction=case.fraction)
            if told and i == i_told:
                core.set_fault_mask(np.eye(core.model.nv)[case.joint])
            m = emu.measure() if emu.has_sensor_noise else None
            q[i], v[i] = (m.q, m.v) if m is not None else emu.true_q_v()
            out = core.step(q[i], v[i], traj.sample(i * DT), stamp=i * DT)
            tau[i] = out.tau
            if i == i_fail:
                missing = (1.0 - case.fraction) * abs(float(out.tau[case.joint]))
            emu.set_command(out.tau)
            emu.step() if m is not None else emu.advance()
    finally:
        emu.close()
    return {'case': case, 'q': q, 'v': v, 'tau': tau, 'missing': missing}


def record_calibration() -> Recording:
    """The false-alarm scenario of ``evaluate_detection.false_alarm_run``, recorded."""
    core = make_core('osc')
    q0 = np.array(NAMED_POSTURES['q0'])
    mismatch = replace(ROBUSTNESS, seed=CALIBRATION_SEED)
    emu = ArmEmulator(EmulatorConfig(initial_q=tuple(q0), mismatch=mismatch))
    emu.reset(q0)
    traj = RepeatingTriangle(core.model.ee_position(q0))
    duration = 60.0 * CALIBRATION_MINUTES
    pushes = random_pushes(duration, CALIBRATION_SEED + 1)
    n = int(round(duration / DT))
    q, v, tau = np.zeros((n, 7)), np.zeros((n, 7)), np.zeros((n, 7))
    k = 0
    try:
        for i in tqdm(range(n), desc='calibration', unit='tick', unit_scale=True, mininterval=5):
            t = i * DT
            core.set_mode(('osc', 'dynamics_qp')[int(t // 20.0) % 2])
            while k < len(pushes) and t >= pushes[k].t_off:
                k += 1
            active = k < len(pushes) and pushes[k].t_on <= t
            emu.set_external_force(pushes[k].force if active else np.zeros(3))
            m = emu.measure()
            q[i], v[i] = m.q, m.v
            out = core.step(m.q, m.v, traj.sample(t), stamp=t)
            tau[i] = out.tau
            emu.set_command(out.tau)
            emu.step()
    finally:
        emu.close()
    return {'q': q, 'v': v, 'tau': tau}


def replay(
    model: RobotModel, rec: Recording, config: DetectionConfig, stop: bool = True
) -> list[Any]:
    """Latches (time [s], joint) of the detector on a recording (``stop``: until the first
    of a failure case), and the failed joint's threshold at the failure."""
    detector = FaultDetector(model.nv, model.limits, config)
    state, tau_prev, latches = model.new_state(), np.zeros(model.nv), []
    threshold = 0.0
    case: Case | None = rec.get('case')
    for i in range(rec['q'].shape[0]):
        model.update(state, rec['q'][i], rec['v'][i])
        result = detector.step(state, tau_prev, i * DT)
        tau_prev = rec['tau'][i]
        if case is not None and i == int(round(case.t_fail / DT)):
            threshold = float(detector.isolator.threshold[case.joint])
        if result.new_failure is not None:
            latches.append((result.new_failure.time, result.new_failure.joint))
            if case is not None and stop:
                break
            if case is None:
                detector.reset()
    return [latches, threshold]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--cache', type=Path, default=Path('/tmp/detection-sweep'))
    parser.add_argument('--out', type=Path, default=Path('docs/fault-detection/sweep.md'))
    add_execution_arguments(parser, timing=False)
    args = parser.parse_args(argv)
    args.cache.mkdir(parents=True, exist_ok=True)
    path = args.cache / 'recordings.pkl'
    recordings = pickle.loads(path.read_bytes()) if path.exists() else {}
    options = execution_options(args, 'record')

    def record_all(mismatch: bool, told: bool = False) -> list[Recording]:
        cases = grid_cases(['osc'], mismatch)
        tasks = [GridTask(c.name, record_case, (c, told)) for c in cases]
        run = run_tasks(tasks, options)
        if not run.ok:
            raise RuntimeError('sweep recordings: ' + '; '.join(run.failures()))
        return run.values()

    makers = {
        False: lambda: record_all(False),
        True: lambda: record_all(True),
        'aftermath': lambda: record_all(True, told=True),
        'calibration': record_calibration,
    }
    for key, make in makers.items():
        if key not in recordings:
            recordings[key] = make()
            path.write_bytes(pickle.dumps(recordings))
    model = make_core('osc').model
    defaults = DetectionConfig()
    lines = [
        HEADER,
        'Defaults: ' + ', '.join(f'{k}={getattr(defaults, k)}' for k in SWEPT) + '.',
        '',
        '| setting | grid | missing > θ | delay p50 / p99 / max [ms] | missed | wrong '
        '| aftermath | calibration alarms |',
        '| --- | --- | --- | --- | --- | --- | --- | --- |',
    ]
    print('\n'.join(lines), flush=True)
    for overrides in SETTINGS:
        config = replace(DetectionConfig(), **overrides)
        alarms = len(replay(model, recordings['calibration'], config)[0])
        others = sum(
            sum(joint != rec['case'].joint for _, joint in replay(model, rec, config, False)[0])
            for rec in recordings['aftermath']
        )
        for mismatch in (False, True):
            delays, missed, wrong, eligible = [], 0, 0, 0
            for rec in recordings[mismatch]:
                case = rec['case']
                latches, threshold = replay(model, rec, config)
                ok = rec['missing'] > threshold
                eligible += ok
                if latches and (latches[0][1] != case.joint or latches[0][0] < case.t_fail):
                    wrong += 1
                elif latches and ok:
                    delays.append(1e3 * (latches[0][0] - case.t_fail))
                elif ok:
                    missed += 1
            p50, p99 = np.percentile(delays, [50, 99]) if delays else (np.nan, np.nan)
            label = ', '.join(f'{k}={v}' for k, v in overrides.items()) or 'defaults'
            grid = 'mismatch' if mismatch else 'perfect model'
            lines.append(
                f'| {label} | {grid} | {eligible} | {p50:.0f} / {p99:.0f} / '
                f'{max(delays, default=np.nan):.0f} | {missed} | {wrong} | '
                f'{others if mismatch else "–"} | {alarms} |'
            )
            print(lines[-1], flush=True)
    args.out.write_text('\n'.join([*lines, '']))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
