"""The command-line options every grid-shaped command shares: where its tasks run and how
its plans are timed (``--workers``, ``--scheduler``, ``--timing``, ``--latency``)."""

from __future__ import annotations

import argparse
from dataclasses import asdict

from uosc_ros.experiments.execution import ExecutionOptions
from uosc_ros.experiments.provenance import Provenance, code_version, git_revision, machine
from uosc_ros.experiments.threads import thread_environment
from uosc_ros.reactions.plan_clock import FixedLatency, PlanClock, WallClock

TIMINGS = ('modelled', 'fixed', 'wall')


def add_execution_arguments(parser: argparse.ArgumentParser, timing: bool = True) -> None:
    """``--workers``, ``--scheduler`` and (``timing``) ``--timing``/``--latency``."""
    parser.add_argument(
        '--workers', type=int, default=None,
        help="worker processes of a local Dask cluster (default: the machine's cores); "
        '1: in this process, without Dask',
    )  # fmt: skip
    parser.add_argument(
        '--scheduler', default=None, metavar='tcp://HOST:PORT',
        help='run the tasks on the running Dask cluster of this scheduler',
    )  # fmt: skip
    if not timing:
        return
    parser.add_argument(
        '--timing', choices=TIMINGS, default='modelled',
        help='when a delayed plan reaches the loop: modelled (default) from its work and a '
        'per-iteration cost measured once on this machine; fixed: --latency after the '
        'request; wall: after its measured solve time (depends on the load: not '
        'reproducible, and different with every worker count)',
    )  # fmt: skip
    parser.add_argument(
        '--latency', type=float, default=None,
        help='[s] with --timing fixed (or alone): every delayed plan arrives this long after '
        'its request',
    )  # fmt: skip


def execution_options(args: argparse.Namespace, label: str) -> ExecutionOptions:
    """The parsed options as the execution layer takes them."""
    return ExecutionOptions(
        workers=args.workers, scheduler=args.scheduler,
        progress=not getattr(args, 'no_progress', False), label=label,
    )  # fmt: skip


def plan_clock(args: argparse.Namespace) -> tuple[PlanClock, dict[str, object]]:
    """The clock the parsed options ask for, and its record for the results (the modelled
    clock's coefficients and calibration included)."""
    mode = 'fixed' if args.latency is not None else args.timing
    if mode == 'fixed':
        if args.latency is None or args.latency < 0.0:
            raise SystemExit('uosc-experiments: --timing fixed needs --latency SECONDS >= 0')
        fixed = FixedLatency(args.latency)
        return fixed, {'mode': 'fixed', **asdict(fixed)}
    if mode == 'wall':
        return WallClock(), {
            'mode': 'wall',
            'note': 'measured solve times: the results depend on the load of the machine',
        }
    from uosc_ros.experiments.timing_calibration import stored_calibration

    calibration = stored_calibration(progress=not getattr(args, 'no_progress', False))
    return calibration.model, {'mode': 'modelled', **calibration.as_dict()}


def provenance(executor: str, timing: dict[str, object], seed: int | None) -> Provenance:
    """What the results of a grid run by ``executor`` were computed with."""
    import sys

    return Provenance(code_version(), git_revision(), machine(), sys.version.split()[0],
                      timing, seed, executor, thread_environment())  # fmt: skip
