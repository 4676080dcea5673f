"""Command line ``uosc-experiments``: the paper's experiments offline, one sub-command each.

Sub-commands: free-swing, regulation, tracking, weightings, robustness, all, run, compare,
recovery, pose.

Examples::

    uosc-experiments all --out docs/experiments
    uosc-experiments regulation --posture both --duration 1.5
    uosc-experiments tracking --mismatch on --fail-joint ShR
    uosc-experiments regulation --mcap             # also <out>/regulation/<run>.mcap
    uosc-experiments run my-scenario.yaml          # a copied and edited scenario file
    uosc-experiments compare --out docs/compare    # osc / qp / dynamics_qp / TSID
    uosc-experiments pose --out docs/pose          # the 6-D pose task beside TSID's SE3
"""

from __future__ import annotations

from uosc_ros.experiments.threads import pin_thread_environment

pin_thread_environment()  # before numpy loads: the grids repeat bit for bit (threads.py)

import argparse
import sys
import time
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

from uosc_ros.errors import UoscError
from uosc_ros.experiments.execution import GridTask, TaskOutcome, run_tasks
from uosc_ros.experiments.execution_cli import add_execution_arguments, execution_options
from uosc_ros.experiments.recovery import LIVE_ANNOUNCE_DELAY
from uosc_ros.experiments.report import ExperimentResult
from uosc_ros.experiments.runner import DETECTIONS
from uosc_ros.experiments.scenarios import MISMATCH_CHOICES, PAPER_JOINT_NAMES
from uosc_ros.experiments.suite import (
    ALL_SCENARIOS,
    ExperimentSettings,
    experiment_task,
    write_summary,
)

SINGLE = ('free-swing', 'regulation', 'tracking', 'weightings', 'robustness')
POSTURES = {
    'paper': ('regulation',),
    'unrecoverable': ('regulation-unrecoverable',),
    'both': ('regulation', 'regulation-unrecoverable'),
}


def build_parser() -> argparse.ArgumentParser:
    """The argument parser (sub-command first, options after it)."""
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument('--out', type=Path, default=Path('out/experiments'), help='output dir')
    common.add_argument(
        '--fail-joint',
        default=None,
        help='joint that fails (URDF or paper name: '
        + ', '.join(f'{k}={v}' for k, v in list(PAPER_JOINT_NAMES.items())[:3])
        + "); default: the scenario's (ShP = RShSag)",
    )
    common.add_argument(
        '--mismatch',
        choices=MISMATCH_CHOICES,
        default=None,
        help="model mismatch: off, on or both; default: the scenario's (off for the "
        'simulations of §3, both for the experiments of §4.2)',
    )
    common.add_argument(
        '--detection',
        choices=DETECTIONS,
        default='off',
        help='off: the core is told of the failure; announced: the failure detector runs '
        'beside it (fault_source union); silent: the failure is not announced, only the '
        'detector finds it',
    )
    common.add_argument('--duration', type=float, default=None, help='simulated seconds per run')
    common.add_argument('--no-progress', action='store_true', help='no progress bar')
    add_execution_arguments(common, timing=False)  # one task per scenario
    common.add_argument('--no-snapshots', action='store_true', help='skip the arm pictures')
    common.add_argument('--no-csv', action='store_true', help='skip the CSV time series')
    common.add_argument(
        '--mcap',
        action='store_true',
        help="also write each run as an MCAP recording of the nodes' topics, simulated stamps",
    )
    parser = argparse.ArgumentParser(
        prog='uosc-experiments', description=__doc__.split('\n')[0] if __doc__ else None
    )
    sub = parser.add_subparsers(dest='command', required=True)
    for name in SINGLE:
        p = sub.add_parser(name, parents=[common], help=f'config/scenarios/{name}.yaml')
        if name == 'regulation':
            p.add_argument(
                '--posture',
                choices=tuple(POSTURES),
                default='paper',
                help='paper: q0 = (0.56, -0.2, 0, -1, 0, 0, 0), near the ShP gravity '
                "equilibrium (default, the paper's picture); unrecoverable: "
                '(-0.5, -0.3, 0, -1.3, 0, 0, 0); both',
            )
    sub.add_parser('all', parents=[common], help='every experiment and summary.md')
    p = sub.add_parser('run', parents=[common], help='scenario files or names')
    p.add_argument('scenarios', nargs='+', help='paths of scenario YAML files, or names')
    p = sub.add_parser('compare', help='config/scenarios/compare.yaml: osc, qp, dynamics_qp, TSID')
    p.add_argument('--out', type=Path, default=Path('out/compare'), help='output dir')
    p.add_argument('--spec', default=None, help='comparison file (default: compare.yaml)')
    p.add_argument('--no-tsid', action='store_true', help='skip the TSID row')
    p.add_argument('--after', type=float, default=None, help='at most this long after failures')
    p.add_argument('--cases', nargs='+', default=None, help='only these cases')
    p.add_argument('--no-progress', action='store_true', help='no progress bar')
    p.add_argument(
        '--timing-repeats',
        type=int,
        default=3,
        help='replays of dynamics_qp and TSID for the compute times (0: none; on several '
        'workers they share the cores: take compute times from --workers 1)',
    )
    add_execution_arguments(p)
    p = sub.add_parser('recovery', help='config/scenarios/recovery.yaml: the recovery grid')
    p.add_argument('--out', type=Path, default=Path('out/recovery'), help='output dir')
    p.add_argument('--spec', default=None, help='grid file (default: recovery.yaml)')
    p.add_argument('--rows', nargs='+', default=None, help='only these rows (labels)')
    p.add_argument('--cases', nargs='+', default=None, help='only these cases')
    p.add_argument('--after', type=float, default=None, help='at most this long after failures')
    p.add_argument('--tag', default='grid', help='name of the results and table files')
    p.add_argument(
        '--random',
        type=int,
        default=None,
        metavar='N',
        help='N single-joint cases at random postures (COMAN+ and Panda in turn) instead of '
        "the file's postures and cases",
    )
    p.add_argument('--seed', type=int, default=0, help='seed of --random')
    p.add_argument(
        '--announce-delay',
        type=float,
        default=LIVE_ANNOUNCE_DELAY,
        metavar='S',
        help="[s] from a failure to the controller's fault mask, as on the live nodes "
        f'(default {LIVE_ANNOUNCE_DELAY:g} s, measured there; 0: told on the same tick). '
        'The TSID row is told on time',
    )
    add_execution_arguments(p)
    p.add_argument(
        '--mismatch',
        type=int,
        default=None,
        help="seed of the robustness experiment's model mismatch in the emulated arm",
    )
    p.add_argument('--no-progress', action='store_true', help='no progress bar')
    p = sub.add_parser('pose', help='the pose task, all joints actuated, beside TSID (SE3)')
    p.add_argument('--out', type=Path, default=Path('out/pose'), help='output dir')
    p.add_argument('--no-tsid', action='store_true', help='skip the TSID row')
    p.add_argument(
        '--failures', type=int, default=None, metavar='N',
        help='instead: N random single-joint failures, in the pose and the position task',
    )  # fmt: skip
    p.add_argument('--seed', type=int, default=0, help='seed of --failures')
    return parser


def scenario_names(args: argparse.Namespace) -> tuple[str, ...]:
    """The scenarios a parsed command line asks for."""
    if args.command == 'all':
        return ALL_SCENARIOS
    if args.command == 'run':
        return tuple(args.scenarios)
    if args.command == 'regulation':
        return POSTURES[args.posture]
    return (args.command,)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``uosc-experiments``; returns the process exit code (130 after
    Ctrl-C, once the tasks are cancelled and the local cluster is closed)."""
    try:
        return _main(build_parser().parse_args(argv))
    except KeyboardInterrupt:
        print('uosc-experiments: interrupted; tasks cancelled, cluster closed', file=sys.stderr)
        return 130


def _main(args: argparse.Namespace) -> int:
    if args.command == 'pose':
        try:
            print('pose -> ' + ', '.join(map(str, _pose(args))))
        except UoscError as exc:
            print(f'uosc-experiments: {exc}', file=sys.stderr)
            return 2
        return 0
    if args.command in ('compare', 'recovery'):
        from uosc_ros.experiments.compare_report import compare_command
        from uosc_ros.experiments.recovery_report import recovery_command

        try:
            return (compare_command if args.command == 'compare' else recovery_command)(args)
        except UoscError as exc:
            print(f'uosc-experiments: {exc}', file=sys.stderr)
            return 2
    t0 = time.perf_counter()
    options = execution_options(args, 'experiments')
    settings = ExperimentSettings(
        args.out, args.duration, args.fail_joint, args.mismatch,
        progress=not args.no_progress and options.serial, snapshots=not args.no_snapshots,
        csv=not args.no_csv, mcap=args.mcap, detection=args.detection,
    )  # fmt: skip
    tasks = [GridTask(name, experiment_task, (name, settings)) for name in scenario_names(args)]
    try:
        # serial: each run's own progress bar; on a cluster: one bar over the scenarios
        bar = replace(options, progress=options.progress and not options.serial)
        run = run_tasks(tasks, bar, _print_experiment)
    except UoscError as exc:
        print(f'uosc-experiments: {exc}', file=sys.stderr)
        return 2
    results = {o.value.scenario.name: o.value for o in run.outcomes if o.value is not None}
    total = time.perf_counter() - t0
    if args.command == 'all':
        print(f'summary -> {write_summary(results, args.out, total)} ({total:.1f} s, '
              f'{options.executor})')  # fmt: skip
    for problem in run.problems():
        print(f'uosc-experiments: {problem}', file=sys.stderr)
    return 0 if run.ok else 2


def _pose(args: argparse.Namespace) -> tuple[Path, ...]:
    """``uosc-experiments pose``: the all-actuated cases, or ``--failures`` N random ones."""
    from uosc_ros.experiments import pose, pose_failures

    if args.failures is None:
        rows = [r for r in pose.ROWS if not (args.no_tsid and r == 'tsid')]
        return pose.write(pose.run_all(rows=rows), args.out)
    from uosc_ros.experiments.timing_calibration import stored_calibration

    clock = stored_calibration(progress=True).model
    results = pose_failures.run_grid(args.failures, args.seed, clock)
    return pose_failures.write(results, args.out, f'pose-failures-seed{args.seed}')


def _print_experiment(outcome: TaskOutcome[ExperimentResult]) -> None:
    result = outcome.value
    if result is None:
        return
    print(
        f'{result.scenario.name}: {result.simulated_time:.1f} simulated s in '
        f'{result.wall_time:.1f} s ({result.simulated_time / result.wall_time:.2f}x) '
        f'-> {result.markdown}' + ''.join(f'\n  {path}' for path in result.recordings),
        flush=True,
    )


if __name__ == '__main__':
    sys.exit(main())
