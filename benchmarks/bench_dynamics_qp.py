"""Timing of the dynamics QP (``mode: dynamics_qp``) on random COMAN+ arm states.

Two actuations: all joints actuated, and the shoulder pitch (RShSag) failed. Two sequences
of states for each:

- ``random``: q uniform within the joint limits, q̇ ~ N(0, 1 rad/s), independent from one
  QP to the next (the worst case for the warm start; many states are near a limit);
- ``walk``: a smooth random walk (q̇ changes by N(0, 0.02 rad/s) per 1 ms tick), the way
  states follow each other at 1 kHz.

ẍ* ~ N(0, 5 m/s²) per axis (walk: a slowly varying one), q̈₀ = −k_vj q̇ (the package's
null-space damping). States and OSC terms are computed first; then the same sequence
goes through ``DynamicsQp.solve`` (the default DAQP backend and proxsuite, both warm
started, and optionally other solvers). Reported [µs]: build (the QP into matrices), solve (the
backend's update + solve), build+solve, total (the whole ``DynamicsQp.solve``: build,
backend call with its result processing, torque, prediction) as wall and CPU (thread)
time, p50/p99/max; the solver's iterations; the fraction solved; how many needed slack
(some |s_i| > SLACK_TOL).

    python benchmarks/bench_dynamics_qp.py [--n 5000] [--solvers daqp proxsuite osqp ...]
    python benchmarks/bench_dynamics_qp.py --closed-loop   # osc / qp / dynamics_qp runs
    python benchmarks/bench_dynamics_qp.py --closed-loop --q0 -0.5 -0.3 0 -1.3 0 0 0

``--closed-loop`` runs the regulation experiment on the pybullet emulator instead: start
q0 = (0.56, −0.2, 0, −1.0, 0, 0, 0), hold the start point, RShSag fails at t = 0.3 s, 1.5 s
after the failure; RMS and peak end-effector error, joint-limit contact, saturation and
compute time per mode.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

if __package__ in (None, ''):  # run as a script from a source checkout
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from uosc_ros.config import load_controller_config
from uosc_ros.dynamics_qp.problem import SLACK_TOL
from uosc_ros.dynamics_qp.solver import DynamicsQp, DynamicsQpSolution
from uosc_ros.factory import build_core
from uosc_ros.model import RobotModel, RobotState
from uosc_ros.osc.spec import null_space_acceleration
from uosc_ros.osc.terms import OscTerms, UnderactuatedOsc
from uosc_ros.types import Actuation, TaskTarget

Q0 = (0.56, -0.2, 0.0, -1.0, 0.0, 0.0, 0.0)  # [rad] paper-notes' recoverable start
T_FAIL = 0.3  # [s]
T_AFTER = 1.5  # [s] simulated after the failure


@dataclass
class Sample:
    state: RobotState
    terms: OscTerms
    x_dd_ref: np.ndarray
    q_dd_null: np.ndarray


def make_samples(
    model: RobotModel, actuation: Actuation, n: int, seed: int, walk: bool
) -> list[Sample]:
    """n states (independent, or a 1 kHz random walk) and their OSC terms."""
    cfg = load_controller_config()
    osc = UnderactuatedOsc(cfg.osc.rcond)
    rng = np.random.default_rng(seed)
    lo, hi = model.limits.lower, model.limits.upper
    q = np.array(Q0)
    v = np.zeros(model.nv)
    x_dd = np.zeros(3)
    samples = []
    for _ in range(n):
        if walk:
            v = 0.999 * v + rng.normal(0.0, 0.02, model.nv)
            q = np.clip(q + 1e-3 * v, lo + 0.05, hi - 0.05)
            x_dd = 0.99 * x_dd + rng.normal(0.0, 0.5, 3)
        else:
            q = rng.uniform(lo, hi)
            v = rng.normal(0.0, 1.0, model.nv)
            x_dd = rng.normal(0.0, 5.0, 3)
        state = model.new_state()
        model.update(state, q, v)
        samples.append(
            Sample(
                state,
                osc.terms(state, actuation),
                x_dd.copy(),
                null_space_acceleration(cfg.osc.kpj, cfg.osc.kvj, q, v, q),
            )
        )
    return samples


def percentiles(values: np.ndarray) -> tuple[float, float, float]:
    """p50, p99, max in µs."""
    us = values * 1e6
    return float(np.percentile(us, 50)), float(np.percentile(us, 99)), float(us.max())


def run(name: str, dqp: DynamicsQp, samples: list[Sample]) -> dict[str, Any]:
    """Solve every sample once; per-QP times [s] and outcome counts."""
    m = len(samples)
    build, solve, total, cpu = np.empty(m), np.empty(m), np.empty(m), np.empty(m)
    iterations = np.empty(m)
    statuses: Counter[str] = Counter()
    found = slack = 0
    for i, s in enumerate(samples):
        c0 = time.thread_time()
        t0 = time.perf_counter()
        sol = dqp.solve(s.state, s.terms, s.x_dd_ref, s.q_dd_null)
        total[i] = time.perf_counter() - t0
        cpu[i] = time.thread_time() - c0
        iterations[i] = sol.iterations
        build[i] = sol.build_time
        solve[i] = sol.solve_time
        found += sol.found
        slack += bool(np.any(np.abs(sol.slack) > SLACK_TOL))
        statuses[sol.detail.split(':')[0] if sol.found else 'fallback'] += 1
    return {
        'name': name,
        'build': percentiles(build),
        'solve': percentiles(solve),
        'build_solve': percentiles(build + solve),
        'total': percentiles(total),
        'cpu': percentiles(cpu),
        'iterations': np.percentile(iterations, [50, 99, 100]),
        'found': found / m,
        'slack': slack / m,
        'statuses': dict(statuses),
    }


def timing(args: argparse.Namespace) -> int:
    cfg = load_controller_config(mode='dynamics_qp')
    model = RobotModel(cfg.resolved_urdf(), cfg.ee_frame, list(cfg.joints))
    k = model.nv
    effort = model.limits.effort
    shp = np.zeros(k)
    shp[list(cfg.joints).index('RShSag')] = 1.0
    rows = []
    for act_name, actuation in (('none', Actuation.full(k)), ('ShP', Actuation.from_mask(shp, k))):
        for walk in (False, True):
            samples = make_samples(model, actuation, args.n, args.seed, walk)
            seq = 'walk' if walk else 'random'
            for solver in args.solvers:
                c = load_controller_config(mode='dynamics_qp', dynamics_qp={'solver': solver})
                dqp = DynamicsQp(c.dynamics_qp, model, -effort, effort)
                dqp.warm_up()
                dqp.solve(
                    samples[0].state, samples[0].terms, samples[0].x_dd_ref, samples[0].q_dd_null
                )
                rows.append(run(f'{solver} | {act_name} | {seq}', dqp, samples))
    print(f'{args.n} states per row, k = {k} variables (soft limit rows; + 2k slacks but DAQP)\n')
    print(
        '| solver | failed | states | build p50 / p99 / max [µs] | solve p50 / p99 / max [µs] '
        '| build+solve p99 [µs] | total p50 / p99 / max [µs] | total CPU p50 / p99 / max [µs] '
        '| iterations p50 / p99 / max '
        '| solved | slack > 0 |'
    )
    print('| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |')
    for r in rows:
        b, s, t, c, it = r['build'], r['solve'], r['total'], r['cpu'], r['iterations']
        bs = r['build_solve']
        print(
            f'| {r["name"]} | {b[0]:.1f} / {b[1]:.1f} / {b[2]:.0f} '
            f'| {s[0]:.1f} / {s[1]:.1f} / {s[2]:.0f} | {bs[1]:.1f} '
            f'| {t[0]:.1f} / {t[1]:.1f} / {t[2]:.0f} '
            f'| {c[0]:.1f} / {c[1]:.1f} / {c[2]:.0f} '
            f'| {it[0]:.0f} / {it[1]:.0f} / {it[2]:.0f} '
            f'| {100 * r["found"]:.1f} % | {100 * r["slack"]:.1f} % |'
        )
    print()
    for r in rows:
        print(f'{r["name"]}: {r["statuses"]}')
    return 0


def closed_loop(
    mode: str, q0: tuple[float, ...] = Q0, t_after: float = T_AFTER, **overrides: Any
) -> dict[str, Any]:
    """Regulation at the start point on the emulator, RShSag failed at T_FAIL.

    Compute times leave out tick 0 (numba compilation in a fresh process).
    """
    from uosc_ros.emulator.arm import ArmEmulator
    from uosc_ros.emulator.config import EmulatorConfig

    core = build_core(load_controller_config(mode=mode, **overrides))
    k = core.model.nv
    mask = np.zeros(k)
    mask[0] = 1.0
    x0 = core.model.ee_position(np.array(q0))
    target = TaskTarget(x0)
    n = int(round((T_FAIL + t_after) / 1e-3))
    i_fail = int(round(T_FAIL / 1e-3))
    err = np.zeros((n, 3))
    contacts = np.zeros(k, dtype=bool)
    slack_ticks = saturated = fallbacks = 0
    compute = np.zeros(n)
    with ArmEmulator(EmulatorConfig(initial_q=tuple(q0))) as emu:
        for i in range(n):
            if i == i_fail:
                emu.fail_joint('RShSag')
                core.set_fault_mask(mask)
            m = emu.measure()
            out = core.step(m.q, m.v, target, stamp=m.time)
            compute[i] = out.compute_time
            err[i] = out.x - x0
            saturated += out.saturated
            fallbacks += out.status_text != 'ok'
            sol = out.solution
            if isinstance(sol, DynamicsQpSolution) and np.any(np.abs(sol.slack) > SLACK_TOL):
                slack_ticks += 1
            emu.set_command(out.tau)
            emu.step()
            contacts |= emu.joint_limit_contacts()
    after = err[i_fail:]
    norm = np.linalg.norm(after, axis=1)
    return {
        'mode': mode,
        'rms': float(np.sqrt(np.mean(norm**2))),
        'peak': float(norm.max()),
        'rms_xyz': np.sqrt(np.mean(after**2, axis=0)),
        'final': float(norm[-1]),
        'contacts': [core.model.joint_names[j] for j in np.flatnonzero(contacts)],
        'saturated_ticks': saturated,
        'slack_ticks': slack_ticks,
        'fallback_ticks': fallbacks,
        'compute': percentiles(compute[1:]),
    }


def closed_loops(args: argparse.Namespace) -> int:
    q0 = tuple(args.q0)
    print(
        f'regulation from q0 = {q0}, RShSag failed at {T_FAIL} s, {T_AFTER} s after it; '
        'errors over the time after the failure\n'
    )
    print(
        '| mode | RMS [cm] | peak [cm] | RMS x / y / z [cm] | final [cm] | limit contact '
        '| saturated ticks | slack ticks | fallbacks | step p50 / p99 / max [µs] |'
    )
    print('| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |')
    runs: list[tuple[str, dict[str, Any]]] = [
        ('osc', {}),
        ('qp', {}),
        ('dynamics_qp', {}),
        ('dynamics_qp', {'dynamics_qp': {'posture_weight': 1e-4}}),
        ('dynamics_qp', {'dynamics_qp': {'task_weight': (100.0, 100.0, 100.0)}}),
    ]
    for mode, overrides in runs:
        r = closed_loop(mode, q0, **overrides)
        label = mode + ''.join(f' {k}={v}' for k, v in overrides.items())
        xyz = ' / '.join(f'{100 * e:.2f}' for e in r['rms_xyz'])
        print(
            f'| {label} | {100 * r["rms"]:.2f} | {100 * r["peak"]:.2f} | {xyz} '
            f'| {100 * r["final"]:.2f} | {", ".join(r["contacts"]) or "none"} '
            f'| {r["saturated_ticks"]} | {r["slack_ticks"]} | {r["fallback_ticks"]} '
            f'| {r["compute"][0]:.0f} / {r["compute"][1]:.0f} / {r["compute"][2]:.0f} |'
        )
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--n', type=int, default=5000, help='QPs per row')
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--solvers', nargs='+', default=['daqp', 'proxsuite'])
    parser.add_argument('--closed-loop', action='store_true', help='osc / qp / dynamics_qp runs')
    parser.add_argument(
        '--q0', nargs=7, type=float, default=list(Q0), help='closed-loop start posture [rad]'
    )
    args = parser.parse_args(argv)
    return closed_loops(args) if args.closed_loop else timing(args)


if __name__ == '__main__':
    sys.exit(main())
