"""Run a scenario end to end: simulate its runs, write CSV, figures, Markdown."""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

from uosc_ros.experiments import metrics as metrics_mod
from uosc_ros.experiments.csvio import write_csv
from uosc_ros.experiments.mcap_export import write_run_mcap
from uosc_ros.experiments.plots import plot_scenario
from uosc_ros.experiments.report import ExperimentResult, experiment_markdown, summary_markdown
from uosc_ros.experiments.runner import Detection, run_scenario
from uosc_ros.experiments.scenarios import Scenario, load_scenario

# What `all` runs, in order (config/scenarios/<name>.yaml).
ALL_SCENARIOS: tuple[str, ...] = (
    'free-swing',
    'regulation',
    'regulation-unrecoverable',
    'tracking',
    'weightings',
    'robustness',
)


def run_experiment(
    scenario: Scenario,
    out_dir: Path,
    mismatch: str | None = None,
    progress: bool = True,
    snapshots: bool = True,
    csv: bool = True,
    mcap: bool = False,
    detection: Detection = 'off',
) -> ExperimentResult:
    """Simulate every run of ``scenario``; write CSVs, PNGs, ``<name>.md`` to ``<out>/<name>/``
    (and with ``mcap`` each run as an MCAP recording, :mod:`uosc_ros.experiments.mcap_export`)."""
    t0 = time.perf_counter()
    logs = list(
        run_scenario(
            scenario, mismatch, progress=progress, snapshots=snapshots, detection=detection
        )
    )
    result = ExperimentResult(
        scenario=scenario,
        logs=logs,
        metrics={log.name: metrics_mod.compute(log, scenario.metrics_window) for log in logs},
    )
    if scenario.trajectory.kind == 'triangle':
        # Fig. 5 compares the whole drawing, not only the first 1.3 s.
        t_traj = scenario.trajectory.duration
        result.windows['whole triangle'] = {
            log.name: metrics_mod.compute(log, t_traj) for log in logs
        }
    exp_dir = out_dir / scenario.name
    exp_dir.mkdir(parents=True, exist_ok=True)
    if csv:
        result.csvs = [write_csv(log, exp_dir / f'{log.name}.csv') for log in logs]
    if mcap:
        result.recordings = [write_run_mcap(log, exp_dir / f'{log.name}.mcap') for log in logs]
    result.figures = plot_scenario(scenario, logs, exp_dir)
    result.wall_time = time.perf_counter() - t0
    result.markdown = experiment_markdown(result, out_dir)
    return result


@dataclass(frozen=True)
class ExperimentSettings:
    """What the command line says about every scenario of a run (see :func:`run_experiment`)."""

    out_dir: Path
    duration: float | None = None  # simulated seconds per run; None: the scenario's
    fail_joint: str | None = None  # None: the scenario's
    mismatch: str | None = None
    progress: bool = True
    snapshots: bool = True
    csv: bool = True
    mcap: bool = False
    detection: Detection = 'off'


def experiment_task(name: str, settings: ExperimentSettings) -> ExperimentResult:
    """One scenario (by name or path) as a task of the execution layer."""
    scenario = load_scenario(name).with_overrides(settings.duration, settings.fail_joint)
    return run_experiment(
        scenario, settings.out_dir, mismatch=settings.mismatch, progress=settings.progress,
        snapshots=settings.snapshots, csv=settings.csv, mcap=settings.mcap,
        detection=settings.detection,
    )  # fmt: skip


def write_summary(results: dict[str, ExperimentResult], out_dir: Path, total_wall: float) -> Path:
    """``<out>/summary.md`` (see :func:`uosc_ros.experiments.report.summary_markdown`)."""
    return summary_markdown(results, out_dir / 'summary.md', total_wall)
