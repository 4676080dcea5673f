"""Tables and the residual figure of ``tools/evaluate_detection.py``."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from detection_runs import (
    DT,
    NAMED_POSTURES,
    ROBUSTNESS,
    CaseResult,
    FalseAlarmRun,
    PushPlan,
    make_core,
)

from uosc_ros.config import COMAN_JOINTS
from uosc_ros.detection import DetectionConfig, FaultDetector, ResidualPattern
from uosc_ros.emulator.arm import ArmEmulator
from uosc_ros.emulator.config import EmulatorConfig
from uosc_ros.trajectory import HoldPosition

HELD = 0.02  # [m] announced RMS below which the arm counts as held by the controller


def _pct(values: list[float], q: float) -> float:
    return float(np.percentile(values, q)) if values else float('nan')


def _ms(x: float | None) -> str:
    return f'{1e3 * x:.0f}' if x is not None and np.isfinite(x) else '–'


def grid_summary(results: list[CaseResult]) -> list[str]:
    """Markdown: per mode, delays, misses, wrong isolations, α̂ errors, hand errors."""
    lines = [
        '| mode | cases | missing > θ | detected | delay p50 / p90 / p99 / max [ms] '
        '| same, missing > 2θ | detected, all cases | wrong isolations | later latches '
        '| α̂ error (30 %): median / max | RMS silent / announced, arm held: median, max, '
        '> 1.5, > 1.5 and > 1 mm worse | same, all cases: > 1.5 and > 1 mm worse |',
        '| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |',
    ]
    for mode in dict.fromkeys(r.case.mode for r in results):
        rs = [r for r in results if r.case.mode == mode]
        eligible = [r for r in rs if r.silent.missing > r.silent.threshold]
        delays = [r.delay for r in eligible if r.delay is not None]
        strong = [
            r.delay
            for r in eligible
            if r.delay is not None and r.silent.missing > 2 * r.silent.threshold
        ]
        detected = sum(r.delay is not None for r in rs)
        alpha = [
            abs(r.first[3] - r.case.fraction)
            for r in rs
            if r.case.fraction > 0.0 and r.delay is not None and r.first is not None
        ]
        ratios = [r.rms[0] / r.rms[1] for r in rs if r.rms[1] > 1e-4]
        held_cases = [r for r in rs if 1e-4 < r.rms[1] <= HELD]
        held = [r.rms[0] / r.rms[1] for r in held_cases]
        worse = {id(r) for r in rs if r.rms[0] > 1.5 * r.rms[1] and r.rms[0] - r.rms[1] > 1e-3}
        lines.append(
            f'| {mode} | {len(rs)} | {len(eligible)} | {len(delays)} | '
            + ' / '.join(_ms(_pct(delays, q)) for q in (50, 90, 99, 100))
            + f' | {_ms(_pct(strong, 50))} / {_ms(_pct(strong, 99))} ({len(strong)}) | '
            f'{detected} of {len(rs)} | {sum(r.wrong for r in rs)} | '
            f'{sum(max(0, len(r.silent.latches) - 1) for r in rs)} | '
            f'{_pct(alpha, 50):.3f} / {max(alpha, default=np.nan):.3f} | '
            f'{_pct(held, 50):.2f}, {max(held, default=np.nan):.2f}, '
            f'{sum(x > 1.5 for x in held)}, {sum(id(r) in worse for r in held_cases)} '
            f'of {len(held)} | {len(worse)} of {len(ratios)} |'
        )
    return lines


def grid_table(results: list[CaseResult]) -> list[str]:
    """Markdown: one row per case."""
    lines = [
        '| mode | posture | joint | α | missing [N·m] | θ [N·m] | first latch | delay [ms] '
        '| α̂ | later latches | RMS silent [cm] | RMS announced [cm] |',
        '| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |',
    ]
    for r in results:
        c, first = r.case, r.first
        latch = '–' if first is None else COMAN_JOINTS[first[0]]
        delay = '–' if first is None else _ms(first[1] - c.t_fail)
        alpha = '–' if first is None else f'{first[3]:.2f}'
        later = ', '.join(
            f'{COMAN_JOINTS[j]} +{_ms(t - c.t_fail)}' for j, t, *_ in r.silent.latches[1:]
        )
        lines.append(
            f'| {c.mode} | {c.posture} | {COMAN_JOINTS[c.joint]} | {c.fraction:.1f} | '
            f'{r.silent.missing:.2f} | {r.silent.threshold:.2f} | {latch} | {delay} | {alpha} | '
            f'{later or "–"} | {100 * r.rms[0]:.2f} | {100 * r.rms[1]:.2f} |'
        )
    return lines


def false_alarm_lines(run: FalseAlarmRun) -> list[str]:
    """Markdown lines of the long run without failures."""
    alarms = ', '.join(f'{COMAN_JOINTS[j]} at {t:.3f} s ({p})' for t, j, p in run.alarms)
    lines = [
        f'{run.duration:.0f} s simulated, mismatch seed {run.seed}, {run.pushes} pushes '
        f'(2–30 N, {run.push_ticks} ticks), mode switch every 20 s, triangle every 8 s.',
        '',
        f'**False alarms (latched failures): {len(run.alarms)}**'
        + (f': {alarms}' if alarms else ''),
        '',
        '| pattern | ticks without a push | ticks during a push |',
        '| --- | --- | --- |',
    ]
    for p in ResidualPattern:
        lines.append(
            f'| {p.value} | {run.counts.get((p.value, False), 0)} | '
            f'{run.counts.get((p.value, True), 0)} |'
        )
    peaks = ', '.join(f'{n} {x:.2f}' for n, x in zip(COMAN_JOINTS, run.peak_quiet, strict=True))
    err = run.force_error
    return [
        *lines,
        '',
        f'Largest |z_i| / θ_i at least 0.2 s after a push, off the stops: {peaks}.',
        '',
        f'Hand-force estimate during pushes (≥ 50 ms in, pattern external_force): |F̂ − F| '
        f'median {_pct(err, 50):.2f} N, p99 {_pct(err, 99):.2f} N.',
    ]


def trace(
    config: DetectionConfig,
    fail: tuple[int, float, float] | None = None,
    push: PushPlan | None = None,
    duration: float = 0.4,
) -> dict[str, np.ndarray]:
    """z/θ per joint, the force estimate and the latch time of one silent run (``osc``,
    posture "wrist", the robustness mismatch and sensor noise)."""
    q0 = NAMED_POSTURES['wrist']
    core = make_core('osc')
    emu = ArmEmulator(EmulatorConfig(initial_q=q0, mismatch=ROBUSTNESS))
    emu.reset(np.array(q0))
    detector = FaultDetector(core.model.nv, core.model.limits, config)
    target = HoldPosition(core.model.ee_position(np.array(q0))).sample(0.0)
    n = int(round(duration / DT))
    zeta, force, latch = np.zeros((n, core.model.nv)), np.zeros((n, 3)), np.nan
    tau_prev = np.zeros(core.model.nv)
    try:
        for i in range(n):
            t = i * DT
            if fail is not None and i == int(round(fail[1] / DT)):
                emu.fail_joint(COMAN_JOINTS[fail[0]], torque_fraction=fail[2])
            on = push is not None and push.t_on <= t < push.t_off
            emu.set_external_force(push.force if on and push is not None else np.zeros(3))
            m = emu.measure()
            out = core.step(m.q, m.v, target, stamp=t)
            result = detector.step(core.state, tau_prev, t)
            zeta[i] = detector.z / detector.isolator.threshold
            force[i] = result.force
            if result.new_failure is not None and np.isnan(latch):
                latch = t
                core.set_fault_mask(result.mask)
            emu.set_command(out.tau)
            emu.step()
            tau_prev = out.tau
    finally:
        emu.close()
    return {'t': np.arange(n) * DT, 'zeta': zeta, 'force': force, 'latch': np.array(latch)}


def plot_residuals(config: DetectionConfig, path: Path) -> Path:
    """Normalised residuals z_i/θ_i around a silent failure and around a push."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(12, 8), dpi=110)
    axes = fig.subplots(3, 1)
    push = PushPlan(0.1, 0.3, np.array([0.0, 15.0, -20.0]))
    failure = trace(config, fail=(1, 0.1, 0.0), duration=0.25)
    pushed = trace(config, push=push, duration=0.4)
    for ax, data, title in (
        (axes[0], failure, 'RShLat fails silently at 0.1 s (free swing)'),
        (axes[1], pushed, '25 N push at the hand from 0.1 to 0.3 s, no failure'),
    ):
        for j, name in enumerate(COMAN_JOINTS):
            ax.plot(data['t'], data['zeta'][:, j], lw=1.0, label=name)
        for level in (1.0, -1.0):
            ax.axhline(level, color='k', lw=0.6, ls='--')
        ax.axvline(0.1, color='grey', lw=0.8, ls=':')
        if np.isfinite(data['latch']):
            ax.axvline(float(data['latch']), color='red', lw=1.0, label='latched')
        ax.set_ylabel('z_i / θ_i')
        ax.set_title(f'{title}; posture "wrist", robustness mismatch and noise', fontsize=9)
        ax.legend(fontsize=7, ncol=8, loc='lower left')
    ax = axes[2]
    for a, axis in enumerate('xyz'):
        ax.plot(pushed['t'], pushed['force'][:, a], lw=1.0, color=f'C{a}', label=f'F̂_{axis}')
        ax.plot([push.t_on, push.t_off], [push.force[a]] * 2, lw=3.0, alpha=0.35, color=f'C{a}')
    ax.set_xlabel('t [s]')
    ax.set_ylabel('hand force [N]')
    ax.set_title("the push: the isolation's force estimate (thick: applied)", fontsize=9)
    ax.legend(fontsize=7, ncol=3)
    fig.tight_layout()
    fig.savefig(path)
    return path
