"""CSV of a run's time series: one row per tick, SI units, columns named in the header."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from uosc_ros.experiments.runner import RunLog

VECTORS3 = (
    'x',
    'x_des',
    'x_dd_meas',
    'x_dd_pred',
    'x_dd_eq25',
    'x_u2',
    'jdot_qdot',
    'x_a',
    'x_u1',
    'x_dd_ref',
    'x_dd_cmd',
    'force',
)
JOINT_VECTORS = ('q', 'v', 'tau')
NUMBER_FORMAT = '%.10g'


def columns(joints: tuple[str, ...]) -> list[str]:
    """Header: t, q_/v_/tau_<joint>, <vector>_x/_y/_z, qp_cost, saturated, status, limits."""
    cols = ['t']
    for name in JOINT_VECTORS:
        cols += [f'{name}_{j}' for j in joints]
    for name in VECTORS3:
        cols += [f'{name}_{a}' for a in 'xyz']
    return cols + ['qp_cost', 'saturated', 'status', 'limit_contacts']


def write_csv(log: RunLog, path: Path) -> Path:
    """Write the run to ``path`` (deterministic text: same run, same bytes)."""
    numeric = np.column_stack(
        [log.t]
        + [getattr(log, name) for name in JOINT_VECTORS]
        + [getattr(log, name) for name in VECTORS3]
        + [log.qp_cost]
    )
    joints = np.array(log.joints)
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open('w', newline='') as fh:
        writer = csv.writer(fh, lineterminator='\n')
        writer.writerow(columns(log.joints))
        for i in range(numeric.shape[0]):
            row = [NUMBER_FORMAT % value for value in numeric[i]]
            row += [str(int(log.saturated[i])), log.status[i], '|'.join(joints[log.limits[i]])]
            writer.writerow(row)
    return path


def read_csv(path: Path) -> tuple[list[str], np.ndarray, list[list[str]]]:
    """Header, numeric columns (all but the last three) and the text columns of a run CSV."""
    with path.open(newline='') as fh:
        rows = list(csv.reader(fh))
    header, body = rows[0], rows[1:]
    numeric = np.array([[float(v) for v in row[:-3]] for row in body])
    text = [row[-3:] for row in body]
    return header, numeric, text
