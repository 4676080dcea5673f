#!/usr/bin/env python3
"""Write the layer table of ``docs/architecture.md`` from :data:`LAYERS`.

:data:`LAYERS` is the package's layering, bottom first: each layer its modules (a module's
layer is that of its longest listed prefix) with a line on what each holds.
``test/test_architecture.py`` enforces it on the imports (no import goes up a layer) and
fails when the doc's table, between :data:`BEGIN` and :data:`END`, is not what
:func:`table` makes of it. After changing :data:`LAYERS`, run
``python tools/gen_architecture.py`` (``--check``: exit 1 if the doc differs, change
nothing).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGE = ROOT / 'uosc_ros'
DOC = ROOT / 'docs' / 'architecture.md'
BEGIN = '<!-- layers:begin (tools/gen_architecture.py writes this table) -->'
END = '<!-- layers:end -->'

# Bottom first: a module may import its own layer and those below, never above.
# fmt: off
LAYERS: tuple[tuple[tuple[str, str], ...], ...] = (
    (
        ('errors', "the package's exceptions: one base, leaves carrying what went wrong"),
        ('resources', 'the share files (URDF, config) in a source tree or an install'),
        ('jit', 'numba: one decorator, one cache, one warm-up and its report'),
        ('frozen_gc', "the collector's start-up freeze, released at exit"),
    ),
    (
        ('types', '`RobotState`, `Actuation`, `TaskTarget`, `SolveResult`, `ControlOutput`, ...'),
        ('config', 'nested frozen dataclasses, YAML / dotted ROS parameters; the choices '
                   '(mode, fault_source, fault_plan.kind, ...) as enums'),
        ('recording', 'MCAP files (ROS 2 schemas, CDR) without rclpy: writer, reader, samples'),
    ),
    (
        ('model', '`RobotModel`: Pinocchio → `RobotState`'),
        ('task_space', "the hand task's rows (position, pose) and the orientation error log₃"),
        ('safe', "the safe torque (every layer's fallback)"),
        ('trajectory', 'held point, triangle'),
        ('emulator', 'the pybullet arm (ROS-free)'),
    ),
    (
        ('osc', 'eq. 4–16 and 25: spec (the plain NumPy specification), kernels, terms'),
        ('qp', '`QpProblem` / `QpResult`, one module per solver backend, soft rows'),
        ('visualization', "the live view's geometry from forward kinematics (no messages)"),
    ),
    (
        ('task_qp', "the paper's QP (eq. 26–31)"),
        ('dynamics_qp', 'the limit-aware QP over q̈: costs, limit rows, stops, problem, solver'),
    ),
    (
        ('core', '`ControllerCore`: one tick; control laws; torque guard; `ReactionSource`; '
                 'the recovery plan and its tracker'),
    ),
    (
        ('reactions', 'fault reactions: plan (Crocoddyl), rollouts, the choice, recovery to a '
                      'static equilibrium, worker process'),
        ('references', 'the task reference an operator sets (a goal, the Fig. 5 triangle)'),
        ('supervision', 'input checks, staleness, latching safe mode, torque ramps, '
                        'diagnostics, the fault sources (announced mask, detector, or both) '
                        "and the detector's tick; its states typed"),
        ('detection', 'generalized-momentum observer, fault isolation, delivered fraction'),
    ),
    (
        ('factory', 'builds core + reaction source + reference + supervisor; warm-up is '
                    'the next step'),
    ),
    (
        ('experiments', 'the one experiment loop (simulate), runner, comparison, reports; '
                        "the grids' execution layer (serial or Dask) and provenance"),
        ('peers', 'TSID (its own process) and the naive NumPy OSC, as experiment controllers'),
    ),
    (
        ('nodes', 'thin rclpy nodes: messages ⇄ arrays, two calls into the stack per joint '
                  'state (`on_joint_state`, then `detect_pending`); parameters from field '
                  "specs, the live view's timer, the recorder"),
    ),
)
# fmt: on


def prefixes() -> tuple[tuple[str, ...], ...]:
    """:data:`LAYERS` as the import check uses it: the module prefixes of each layer."""
    return tuple(tuple(f'uosc_ros.{name}' for name, _ in layer) for layer in LAYERS)


def shown(name: str) -> str:
    """How the table names a module: ``core/`` for a package, ``factory`` for a module.

    :raises FileNotFoundError: ``uosc_ros`` has no such module.
    """
    if (PACKAGE / name / '__init__.py').is_file():
        return f'`{name}/`'
    if (PACKAGE / f'{name}.py').is_file():
        return f'`{name}`'
    raise FileNotFoundError(f'LAYERS names uosc_ros.{name}, which does not exist')


def table() -> str:
    """The markdown table of :data:`LAYERS`, top layer first, between the markers."""
    rows = [BEGIN, '', '| layer | module | what |', '| ---: | --- | --- |']
    for number in reversed(range(len(LAYERS))):
        for i, (name, what) in enumerate(LAYERS[number]):
            rows.append(f'| {number if i == 0 else ""} | {shown(name)} | {what} |')
    rows += ['', END]
    return '\n'.join(rows)


def render(doc: str) -> str:
    """``doc`` with the text from :data:`BEGIN` to :data:`END` replaced by :func:`table`.

    :raises ValueError: the markers are missing, repeated or out of order.
    """
    if doc.count(BEGIN) != 1 or doc.count(END) != 1:
        raise ValueError(f'the doc needs one {BEGIN!r} and one {END!r}')
    head, rest = doc.split(BEGIN)
    if END not in rest:
        raise ValueError(f'{END!r} comes before {BEGIN!r}')
    _, tail = rest.split(END)
    return head + table() + tail


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--check', action='store_true', help='exit 1 if the doc differs')
    args = parser.parse_args(argv)
    doc = DOC.read_text()
    new = render(doc)
    if new == doc:
        return 0
    if args.check:
        print(f'{DOC.relative_to(ROOT)}: layer table out of date; run {sys.argv[0]}')
        return 1
    DOC.write_text(new)
    print(f'{DOC.relative_to(ROOT)}: layer table written')
    return 0


if __name__ == '__main__':
    sys.exit(main())
