"""Figures comparable with the paper's (Fig. 2, 3, 5, 6, 7 and 4c), one PNG per set-up.

Matplotlib's object API with the Agg canvas (no pyplot state, no display needed).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from uosc_ros.experiments.runner import RunLog
from uosc_ros.experiments.scenarios import Scenario

AXES = ('x', 'y', 'z')
CM = 100.0  # [cm/m]
DPI = 110


def _mark_failure(ax: Axes, log: RunLog) -> None:
    if log.t_fail is not None and log.t_fail > 0.0:
        ax.axvline(log.t_fail, color='grey', lw=0.8, ls=':')


def _mark_limits(ax: Axes, log: RunLog, color: str = 'red') -> None:
    """A thin line at the first position-limit contact of each joint that reached one."""
    for i in range(log.limits.shape[1]):
        hits = np.flatnonzero(log.limits[:, i])
        if hits.size:
            ax.axvline(log.t[hits[0]], color=color, lw=0.6, ls='--', alpha=0.6)


def _snapshot_strip(fig: Figure, spec: object, log: RunLog) -> None:
    shots = log.snapshots
    if not shots:
        return
    grid = spec.subgridspec(1, len(shots), wspace=0.02)  # type: ignore[attr-defined]
    for i, (t, image) in enumerate(shots):
        ax = fig.add_subplot(grid[0, i])
        ax.imshow(image)
        ax.set_title(f't = {t:.1f} s', fontsize=8)
        ax.set_xticks([])
        ax.set_yticks([])


def _acc_and_position(
    log: RunLog, predicted: np.ndarray, pred_label: str, title: str, path: Path
) -> Path:
    """Rows: task acceleration measured vs predicted, position vs desired, arm snapshots."""
    rows = 3 if log.snapshots else 2
    fig = Figure(figsize=(12, 3.2 * rows), dpi=DPI)
    grid = fig.add_gridspec(rows, 3, height_ratios=[1.0, 1.0, 1.1][:rows], hspace=0.4)
    for a, axis in enumerate(AXES):
        ax = fig.add_subplot(grid[0, a])
        ax.plot(log.t, log.x_dd_meas[:, a], 'b-', lw=1.6, label='measured ẍ')
        ax.plot(log.t, predicted[:, a], 'r--', lw=1.2, label=pred_label)
        ax.plot(log.t, log.x_u2[:, a], 'g-', lw=0.7, alpha=0.7, label='ẍ_u2')
        ax.plot(log.t, log.jdot_qdot[:, a], 'm-', lw=0.7, alpha=0.7, label='J̇q̇')
        _mark_failure(ax, log)
        ax.set_title(f'{axis}-axis acceleration [m/s²]', fontsize=9)
        ax.set_xlabel('t [s]')
        if a == 0:
            ax.legend(fontsize=7)
        ax = fig.add_subplot(grid[1, a])
        ax.plot(log.t, log.x[:, a], 'b-', label='x')
        ax.plot(log.t, log.x_des[:, a], 'r--', label='x_d')
        _mark_failure(ax, log)
        _mark_limits(ax, log)
        ax.set_title(f'{axis} position [m]', fontsize=9)
        ax.set_xlabel('t [s]')
        if a == 0:
            ax.legend(fontsize=7)
    if log.snapshots:
        _snapshot_strip(fig, grid[2, :], log)
    fig.suptitle(title, fontsize=11)
    fig.savefig(path)
    return path


def _error_panels(logs: Sequence[RunLog], title: str, path: Path, force: bool = False) -> Path:
    """Position error per axis [cm] of several runs (Fig. 7 style); force magnitude if asked."""
    cols = 4 if force else 3
    fig = Figure(figsize=(4 * cols, 3.4), dpi=DPI)
    axes = fig.subplots(1, cols)
    for a, axis in enumerate(AXES):
        ax = axes[a]
        for log in logs:
            line = ax.plot(log.t, CM * (log.x[:, a] - log.x_des[:, a]), lw=1.1, label=log.label)
            _mark_limits(ax, log, color=line[0].get_color())
        ax.axhline(0.0, color='k', lw=0.5)
        _mark_failure(ax, logs[0])
        ax.set_title(f'{axis} error [cm]', fontsize=9)
        ax.set_xlabel('t [s]')
    axes[0].legend(fontsize=7)
    if force:
        for log in logs:
            axes[3].plot(log.t, np.linalg.norm(log.force, axis=1), lw=1.0, label=log.label)
        axes[3].set_title('push |F| [N]', fontsize=9)
        axes[3].set_xlabel('t [s]')
    fig.suptitle(title, fontsize=11)
    fig.tight_layout()
    fig.savefig(path)
    return path


def _tracking(logs: Sequence[RunLog], title: str, path: Path) -> Path:
    """Fig. 5 (time responses, y–z and x–z planes) and Fig. 6 (optimised cost)."""
    fig = Figure(figsize=(14, 7.5), dpi=DPI)
    grid = fig.add_gridspec(2, 4, hspace=0.45, wspace=0.35)
    styles = ['b-', 'k-.', 'g-', 'm-']
    ref = logs[0]
    for a, axis in enumerate(AXES):
        ax = fig.add_subplot(grid[0, a])
        ax.plot(ref.t, ref.x_des[:, a], 'r--', label='x_d')
        for log, style in zip(logs, styles, strict=False):
            ax.plot(log.t, log.x[:, a], style, lw=1.1, label=log.label)
        ax.set_title(f'{axis} [m]', fontsize=9)
        ax.set_xlabel('t [s]')
        if a == 0:
            ax.legend(fontsize=7)
    ax = fig.add_subplot(grid[0, 3])
    for log, style in zip(logs, styles, strict=False):
        ax.plot(
            log.t, CM * np.linalg.norm(log.x - log.x_des, axis=1), style, lw=1.0, label=log.label
        )
    for log, style in zip(logs, styles, strict=False):
        _mark_limits(ax, log, color=style[0])
    ax.set_title('‖e‖ [cm]; dashed: first joint-limit contacts', fontsize=9)
    ax.set_xlabel('t [s]')
    for col, (i, j) in enumerate(((1, 2), (0, 2))):
        ax = fig.add_subplot(grid[1, col])
        ax.plot(ref.x_des[:, i], ref.x_des[:, j], 'r--', label='x_d')
        for log, style in zip(logs, styles, strict=False):
            ax.plot(log.x[:, i], log.x[:, j], style, lw=1.0, label=log.label)
        ax.set_xlabel(f'{AXES[i]} [m]')
        ax.set_ylabel(f'{AXES[j]} [m]')
        ax.set_title(f'{AXES[i]}–{AXES[j]} plane', fontsize=9)
        ax.set_aspect('equal', adjustable='datalim')
    ax = fig.add_subplot(grid[1, 2:])
    for log, style in zip(logs, styles, strict=False):
        ax.semilogy(log.t, np.maximum(log.qp_cost, 1e-12), style, lw=1.0, label=log.label)
    ax.set_title('cost of eq. 28 at the commanded reference (Fig. 6)', fontsize=9)
    ax.set_xlabel('t [s]')
    ax.legend(fontsize=7)
    fig.suptitle(title, fontsize=11)
    fig.savefig(path)
    return path


def plot_scenario(scenario: Scenario, logs: Sequence[RunLog], out_dir: Path) -> list[Path]:
    """The scenario's figures, one PNG per mismatch setting (``<name>[-mismatch].png``)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for flag in sorted({log.mismatch for log in logs}):
        group = [log for log in logs if log.mismatch == flag]
        suffix = '-mismatch' if flag else ''
        what = 'model mismatch' if flag else 'perfect model'
        title = f'{scenario.title} ({scenario.figure}; {what})'
        if scenario.plot in ('free_swing', 'regulation'):
            for log in group:
                stem = scenario.name if len(group) == 1 else f'{scenario.name}-{log.label}'
                path = out_dir / f'{stem}{suffix}.png'
                if scenario.plot == 'free_swing':
                    pred, label = log.x_u2 + log.jdot_qdot, 'ẍ_u2 + J̇q̇'
                else:
                    pred, label = log.x_dd_eq25, 'eq. 25'
                paths.append(_acc_and_position(log, pred, label, title, path))
        elif scenario.plot == 'tracking':
            paths.append(_tracking(group, title, out_dir / f'{scenario.name}{suffix}.png'))
        else:
            force = scenario.plot == 'robustness'
            path = out_dir / f'{scenario.name}{suffix}.png'
            paths.append(_error_panels(group, title, path, force=force))
    return paths
