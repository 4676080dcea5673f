"""Timing of the task QP (eq. 28–31) per solver on random COMAN+ arm states.

Random q uniform within the joint limits, random q̇ ~ N(0, 1 rad/s), the shoulder pitch
(RShSag) failed, ẍ* ~ N(0, 5 m/s²) per axis and the null-space damping of the package
(q̈₀ = −k_vj q̇). The states and their OSC terms are computed first; then, for each solver,
the same sequence of QPs goes through ``TaskQp.solve``. Reported per solver [µs]: build
(eq. 28–31 into matrices), solve (backend call), total (the whole ``TaskQp.solve``: build,
solve, torque and residuals), with p50/p99/max, and the fraction of QPs solved.

    python benchmarks/bench_qp.py [--n 10000] [--solvers proxsuite osqp ...]
"""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
import time
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

if __package__ in (None, ''):  # run as a script from a source checkout
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from uosc_ros.config import load_controller_config
from uosc_ros.model import RobotModel, RobotState
from uosc_ros.osc.spec import null_space_acceleration
from uosc_ros.osc.terms import OscTerms, UnderactuatedOsc
from uosc_ros.qp.proxsuite_backend import ProxsuiteBackend
from uosc_ros.task_qp.solver import TaskQp
from uosc_ros.types import Actuation

SOLVERS = ('proxsuite', 'osqp', 'quadprog', 'daqp', 'clarabel')


@dataclass
class Sample:
    state: RobotState
    terms: OscTerms
    x_dd_ref: np.ndarray
    q_dd_null: np.ndarray


def make_samples(n: int, seed: int) -> tuple[list[Sample], RobotModel]:
    """n random states with the shoulder pitch failed, and their OSC terms."""
    cfg = load_controller_config()
    model = RobotModel(cfg.resolved_urdf(), cfg.ee_frame, list(cfg.joints))
    osc = UnderactuatedOsc(cfg.osc.rcond)
    mask = np.zeros(model.nv)
    mask[list(cfg.joints).index('RShSag')] = 1.0
    actuation = Actuation.from_mask(mask, model.nv)
    rng = np.random.default_rng(seed)
    lo, hi = model.limits.lower, model.limits.upper
    samples = []
    for _ in range(n):
        q = rng.uniform(lo, hi)
        v = rng.normal(0.0, 1.0, model.nv)
        state = model.new_state()
        model.update(state, q, v)
        samples.append(
            Sample(
                state,
                osc.terms(state, actuation),
                rng.normal(0.0, 5.0, 3),
                null_space_acceleration(cfg.osc.kpj, cfg.osc.kvj, q, v, q),
            )
        )
    return samples, model


def make_sequence(ticks: int) -> list[Sample]:
    """A closed loop at 1 kHz: regulation with RShSag failed at t = 0 (the Fig. 7 scenario).

    The arm starts at q₀ = (0.56, −0.2, 0, −1.0, 0, 0, 0) (paper-notes: near the passive
    equilibrium), the task QP (proxsuite) holds the start point, and the model's forward
    dynamics is integrated with semi-implicit Euler. Each tick's inputs are recorded.
    """
    from uosc_ros.core.controller import ControllerCore
    from uosc_ros.types import TaskTarget

    cfg = load_controller_config(mode='qp')
    core = ControllerCore(cfg)
    core.warm_up()
    model, osc = core.model, core.osc
    mask = np.zeros(model.nv)
    mask[list(cfg.joints).index('RShSag')] = 1.0
    core.set_fault_mask(mask)
    q = np.array([0.56, -0.2, 0.0, -1.0, 0.0, 0.0, 0.0])
    v = np.zeros(model.nv)
    target = TaskTarget(model.ee_position(q))
    dt = 1e-3
    samples = []
    for _ in range(ticks):
        out = core.step(q, v, target)
        assert core.posture is not None
        state = model.new_state()
        model.update(state, q, v)
        samples.append(
            Sample(
                state,
                osc.terms(state, core.actuation),
                out.x_dd_ref.copy(),
                null_space_acceleration(cfg.osc.kpj, cfg.osc.kvj, q, v, core.posture),
            )
        )
        v = v + dt * model.forward_dynamics(q, v, out.tau)
        q = q + dt * v
    return samples


@contextlib.contextmanager
def quiet_stdout() -> Iterator[None]:
    """Silence C-level stdout (OSQP prints 'Polishing not needed' whatever its verbosity)."""
    sys.stdout.flush()
    saved = os.dup(1)
    with open(os.devnull, 'w') as devnull:
        os.dup2(devnull.fileno(), 1)
        try:
            yield
        finally:
            os.dup2(saved, 1)
            os.close(saved)


def percentiles(values: np.ndarray) -> tuple[float, float, float]:
    """p50, p99, max in µs."""
    us = values * 1e6
    return float(np.percentile(us, 50)), float(np.percentile(us, 99)), float(us.max())


def run(name: str, qp: TaskQp, samples: list[Sample]) -> dict[str, Any]:
    """Solve every sample once with ``qp``; per-QP times [s] and outcome counts."""
    build = np.empty(len(samples))
    solve = np.empty(len(samples))
    total = np.empty(len(samples))
    statuses: Counter[str] = Counter()
    found = 0
    for i, s in enumerate(samples):
        t0 = time.perf_counter()
        sol = qp.solve(s.state, s.terms, s.x_dd_ref, s.q_dd_null)
        total[i] = time.perf_counter() - t0
        build[i] = sol.build_time
        solve[i] = sol.solve_time
        found += sol.found
        statuses[sol.detail.split(':')[0] if sol.found else 'fallback'] += 1
    return {
        'name': name,
        'build': percentiles(build),
        'solve': percentiles(solve),
        'build_solve': percentiles(build + solve),
        'total': percentiles(total),
        'found': found / len(samples),
        'statuses': dict(statuses),
    }


def table(title: str, rows: list[dict[str, Any]]) -> None:
    """Print one markdown table of :func:`run` results."""
    print(f'### {title}\n')
    print(
        '| solver | build p50 / p99 / max [µs] | solve p50 / p99 / max [µs] '
        '| build+solve p99 [µs] | total p50 / p99 / max [µs] | solved | outcomes |'
    )
    print('| --- | --- | --- | --- | --- | --- | --- |')
    for r in rows:
        b, s, bs, t = r['build'], r['solve'], r['build_solve'], r['total']
        outcomes = ', '.join(f'{k} {v}' for k, v in sorted(r['statuses'].items()))
        print(
            f'| {r["name"]} | {b[0]:.1f} / {b[1]:.1f} / {b[2]:.0f} '
            f'| {s[0]:.1f} / {s[1]:.1f} / {s[2]:.0f} | {bs[1]:.1f} '
            f'| {t[0]:.1f} / {t[1]:.1f} / {t[2]:.0f} | {100 * r["found"]:.1f} % | {outcomes} |'
        )
    print()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--n', type=int, default=10000, help='random QPs per solver')
    parser.add_argument('--ticks', type=int, default=2000, help='closed-loop ticks per solver')
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--solvers', nargs='+', default=list(SOLVERS))
    args = parser.parse_args(argv)
    t0 = time.perf_counter()
    samples, model = make_samples(args.n, args.seed)
    sequence = make_sequence(args.ticks) if args.ticks else []
    print(
        f'{args.n} random states and {args.ticks} closed-loop ticks (RShSag failed) '
        f'prepared in {time.perf_counter() - t0:.1f} s\n'
    )
    effort = model.limits.effort
    for title, data in (('random states', samples), ('closed loop, 1 kHz', sequence)):
        if not data:
            continue
        rows = []
        for name in args.solvers:
            cfg = load_controller_config(mode='qp', task_qp={'solver': name}).task_qp
            variants: list[tuple[str, TaskQp]] = [(name, TaskQp(cfg, -effort, effort))]
            if name == 'proxsuite':
                for guess in ('cold_previous', 'none'):
                    backend = ProxsuiteBackend(3, 0, model.nv, initial_guess=guess)
                    variants.append(
                        (f'proxsuite ({guess})', TaskQp(cfg, -effort, effort, backend))
                    )
            for label, qp in variants:
                with quiet_stdout():
                    rows.append(run(label, qp, data))
        table(f'{len(data)} QPs, {title}', rows)
    return 0


if __name__ == '__main__':
    sys.exit(main())
