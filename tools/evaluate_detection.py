"""Offline evaluation of the silent-failure detector (uosc_ros.detection) in closed loop.

The controller core (``ControllerCore``) drives the pybullet arm (``ArmEmulator``) at 1 kHz; a
joint fails silently (the core is not told) and the detector, fed the core's own
``RobotState`` and the previous command, tells it when it latches (``core.set_fault_mask``,
applied from the next tick). Each case also runs announced (the core and the detector are
told at the failure) for the hand-error comparison. Modes: ``osc``, ``dynamics_qp`` (both
with ``fault_plan`` off) and ``dynamics_qp+plan`` (the fault plan on, solved inline when the
core learns of the failure; slow, so only on q0 and the triangle).

    nice -n 15 python tools/evaluate_detection.py grid [--mismatch] [--modes osc ...]
        [--workers N | --scheduler tcp://HOST:PORT]     # the grid's cases as tasks
    nice -n 15 python tools/evaluate_detection.py false-alarms [--minutes 10]
    nice -n 15 python tools/evaluate_detection.py plot
    nice -n 15 python tools/evaluate_detection.py all      # everything in the docs

Tables (markdown) and the figure go to ``docs/fault-detection/`` (``--out``).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

if __package__ in (None, ''):  # run as a script from a source checkout
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    sys.path.insert(0, str(Path(__file__).resolve().parent))

from uosc_ros.experiments.threads import pin_thread_environment

pin_thread_environment()  # before numpy loads (uosc_ros/experiments/threads.py)

from detection_report import false_alarm_lines, grid_summary, grid_table, plot_residuals
from detection_runs import MODES, false_alarm_run, grid_cases, run_grid

from uosc_ros.detection import DetectionConfig
from uosc_ros.experiments.execution_cli import add_execution_arguments, execution_options


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('what', choices=('grid', 'false-alarms', 'plot', 'all'))
    parser.add_argument('--out', type=Path, default=Path('docs/fault-detection'))
    parser.add_argument('--modes', nargs='+', default=list(MODES), choices=MODES)
    parser.add_argument('--mismatch', action='store_true', help='grid with the mismatch')
    parser.add_argument('--minutes', type=float, default=10.0)
    parser.add_argument('--seed', type=int, default=0)
    add_execution_arguments(parser, timing=False)
    args = parser.parse_args(argv)
    config = DetectionConfig()
    args.out.mkdir(parents=True, exist_ok=True)
    if args.what in ('grid', 'all'):
        for mismatch in (False, True) if args.what == 'all' else (args.mismatch,):
            options = execution_options(args, 'grid')
            results = run_grid(grid_cases(args.modes, mismatch), config, options)
            tag = 'grid-mismatch' if mismatch else 'grid'
            title = '# Detection grid' + (' with the robustness mismatch' if mismatch else '')
            summary = grid_summary(results)
            lines = [title, '', *summary, '', *grid_table(results), '']
            (args.out / f'{tag}.md').write_text('\n'.join(lines))
            print('\n'.join(summary))
    if args.what in ('false-alarms', 'all'):
        lines = false_alarm_lines(false_alarm_run(args.minutes, config, args.seed))
        (args.out / 'false-alarms.md').write_text('\n'.join(['# False alarms', '', *lines, '']))
        print('\n'.join(lines))
    if args.what in ('plot', 'all'):
        print(plot_residuals(config, args.out / 'residuals.png'))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
