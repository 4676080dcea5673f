"""The plan clock's cost model, measured once on a machine and stored with the results.

:func:`calibrate` runs a few cases of the recovery grid whose plans are delayed (a failure
mid-way through the triangle, two joints failing together, single-joint failures with their
re-plans) with the wall clock, and records for every delayed plan its wall time and its
work (:class:`~uosc_ros.reactions.plan_clock.Work`). The coefficients of
:class:`~uosc_ros.reactions.plan_clock.ModelledLatency` are the non-negative least-squares
fit of ``took ≈ c₀ + c_ddp·n_ddp + c_eval·n_eval + c_roll·n_roll``. They are stored per
machine (``$XDG_CACHE_HOME/uosc_ros/plan-timing.json``); a grid in ``modelled`` timing
loads them (or calibrates first, once), and its results carry them, so a grid repeats
bit for bit on any number of workers and reports what its clock assumed.
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from scipy.optimize import nnls

from uosc_ros.experiments.provenance import code_version, machine
from uosc_ros.experiments.recovery import load_recovery_spec, run
from uosc_ros.experiments.robots import arm_model
from uosc_ros.reactions.plan_clock import ModelledLatency, WallClock, Work

CASES = ('triangle-RElbj', 'q0-RElbj+RWrj1', 'q0-RShYaw+RWrj1', 'q0-RShSag', 'q0-RElbj',
         'panda-panda_joint4')  # fmt: skip
AFTER = 1.0  # [s] simulated after each failure


@dataclass
class RecordingClock:
    """The wall clock, keeping every delayed plan's (wall time, work)."""

    name: str = 'wall'
    samples: list[tuple[float, Work]] = field(default_factory=list)

    def delay(self, took: float, work: Work) -> float:
        self.samples.append((took, work))
        return WallClock().delay(took, work)


@dataclass(frozen=True)
class Calibration:
    """A fitted cost model and how well it fits."""

    model: ModelledLatency
    machine: str
    code_version: str
    samples: int
    median_relative_error: float
    date: str

    def as_dict(self) -> dict[str, object]:
        return {**asdict(self), 'model': asdict(self.model)}


def fit(samples: list[tuple[float, Work]]) -> tuple[ModelledLatency, float]:
    """Non-negative least squares of the wall times on the work (relative residuals weighted
    alike: each row divided by its time); the model and its median relative error."""
    took = np.array([s[0] for s in samples])
    a = np.array([[1.0, w.ddp, w.evaluations, w.rollout] for _, w in samples])
    scale = np.maximum(a.max(axis=0), 1.0)  # columns of one size for the solver
    weight = 1.0 / np.maximum(took, 1e-4)
    c, _ = nnls((a / scale) * weight[:, None], took * weight)
    c = c / scale
    predicted = a @ c
    error = float(np.median(np.abs(predicted - took) / np.maximum(took, 1e-9)))
    return ModelledLatency(float(c[0]), float(c[1]), float(c[2]), float(c[3])), error


def calibrate(progress: bool = True) -> Calibration:
    """Run :data:`CASES` with a recording wall clock and fit the model (~1 min)."""
    spec = load_recovery_spec().shortened(AFTER, list(CASES))
    row = next(r for r in spec.rows if r.label == 'recovery')
    clock = RecordingClock()
    for case in spec.cases:
        if progress:
            print(f'plan timing: calibrating on {case.name}', flush=True)
        run(case, row, arm_model(case.scenario.robot), clock)
    model, error = fit(clock.samples)
    return Calibration(model, machine(), code_version(), len(clock.samples), error,
                       time.strftime('%Y-%m-%d %H:%M:%S'))  # fmt: skip


def calibration_path() -> Path:
    """Where this user's calibrations are stored (one per machine)."""
    root = Path(os.environ.get('XDG_CACHE_HOME', Path.home() / '.cache'))
    return root / 'uosc_ros' / 'plan-timing.json'


def stored_calibration(path: Path | None = None, progress: bool = True) -> Calibration:
    """This machine's stored calibration, calibrating and storing it first if there is none."""
    path = path or calibration_path()
    here = machine()
    stored: dict[str, dict[str, object]] = {}
    if path.is_file():
        stored = json.loads(path.read_text())
        entry = stored.get(here)
        if entry is not None:
            m = dict(entry['model'])  # type: ignore[call-overload]
            m.pop('name', None)
            rest = {k: v for k, v in entry.items() if k != 'model'}
            return Calibration(ModelledLatency(**m), **rest)  # type: ignore[arg-type]
    if progress:
        print(f'plan timing: no calibration for this machine in {path}; measuring it once '
              '(keep the machine idle)', flush=True)  # fmt: skip
    calibration = calibrate(progress)
    stored[here] = calibration.as_dict()
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(stored, indent=1))
    return calibration
