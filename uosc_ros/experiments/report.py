"""Markdown reports: one table set per experiment, and the summary beside the paper's numbers."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from uosc_ros.experiments.metrics import ResidualStats, RunMetrics
from uosc_ros.experiments.runner import RunLog
from uosc_ros.experiments.scenarios import Scenario

CM = 100.0


@dataclass
class ExperimentResult:
    """What one scenario produced."""

    scenario: Scenario
    logs: list[RunLog]
    metrics: dict[str, RunMetrics]  # by run name
    windows: dict[str, dict[str, RunMetrics]] = field(default_factory=dict)  # extra windows
    figures: list[Path] = field(default_factory=list)
    csvs: list[Path] = field(default_factory=list)
    recordings: list[Path] = field(default_factory=list)  # MCAP files (--mcap)
    markdown: Path | None = None
    wall_time: float = 0.0  # [s]

    @property
    def simulated_time(self) -> float:
        """Simulated seconds over all runs."""
        return float(sum(log.t[-1] + log.dt for log in self.logs))


def _cm(value: float) -> str:
    return f'{CM * value:.2f}'


def _sci(value: float) -> str:
    return f'{value:.2e}'


def _model(run_name: str) -> str:
    """'mismatch' or 'perfect' from a run name (``<label>[-mismatch]``)."""
    return 'mismatch' if run_name.endswith('-mismatch') else 'perfect'


MODELS = (('', 'perfect'), ('-mismatch', 'mismatch'))  # run-name suffix, model


def error_table(metrics: Sequence[RunMetrics]) -> list[str]:
    """RMS and peak error per axis [cm] over the window after the failure."""
    lines = [
        '| run | model | RMS x | RMS y | RMS z | RMS ‖e‖ | peak x | peak y | peak z '
        '| peak ‖e‖ | t of peak [s] | final ‖e‖ |',
        '| --- | --- |' + ' ---: |' * 10,
    ]
    for m in metrics:
        label = m.name.removesuffix('-mismatch')
        lines.append(
            f'| {label} | {_model(m.name)} | '
            + ' | '.join(_cm(v) for v in m.rms)
            + f' | {_cm(m.rms_norm)} | '
            + ' | '.join(_cm(v) for v in m.peak)
            + f' | {_cm(m.peak_norm)} | {m.t_peak:.3f} | {_cm(m.final_error)} |'
        )
    return lines


def _res_cells(r: ResidualStats | None) -> str:
    if r is None:
        return '– | – | – | – | –'
    cells = (r.ticks, _sci(r.median), _sci(r.p99), _sci(r.rel_median), _sci(r.rel_p99))
    return ' | '.join(str(c) for c in cells)


def residual_table(metrics: Sequence[RunMetrics], swing: bool = False) -> list[str]:
    """Prediction residual ‖ẍ_meas − ẍ_pred‖ [m/s²] and relative, median and p99."""
    lines = [
        '| run | model | prediction | ticks | median [m/s²] | p99 [m/s²] | rel. median '
        '| rel. p99 |',
        '| --- | --- | --- | ---: | ---: | ---: | ---: | ---: |',
    ]
    for m in metrics:
        label = m.name.removesuffix('-mismatch')
        rows = [
            ('J A⁻¹(Γ − b − g) + J̇q̇', m.residual),
            ('eq. 25 (ẍ_a + ẍ_u1 + ẍ_u2 + J̇q̇)', m.residual_eq25),
        ]
        if swing:
            rows.append(('ẍ_u2 + J̇q̇', m.residual_swing))
        for what, r in rows:
            lines.append(f'| {label} | {_model(m.name)} | {what} | {_res_cells(r)} |')
    return lines


def torque_table(metrics: Sequence[RunMetrics], joints: Sequence[str]) -> list[str]:
    """Peak |Γ| per joint against its limit [N·m], saturation, position limits reached."""
    lines = [
        '| run | model | ' + ' | '.join(joints) + ' | ticks saturated | position limits reached |',
        '| --- | --- |' + ' ---: |' * len(joints) + ' ---: | --- |',
    ]
    for m in metrics:
        label = m.name.removesuffix('-mismatch')
        cells = ' | '.join(
            f'{p:.1f}/{lim:.0f}' for p, lim in zip(m.torque_peak, m.torque_limit, strict=True)
        )
        limits = ', '.join(f'{j} at {t:.3f} s' for j, t in m.limit_first.items()) or 'none'
        sat = f'{100 * m.saturated_share:.1f} %'
        lines.append(f'| {label} | {_model(m.name)} | {cells} | {sat} | {limits} |')
    return lines


def cost_table(metrics: Sequence[RunMetrics]) -> list[str]:
    """Eq. 28 at the commanded reference over the window, and fallback share."""
    lines = [
        '| run | model | cost mean | cost median | cost max | ticks not ok | statuses |',
        '| --- | --- | ---: | ---: | ---: | ---: | --- |',
    ]
    for m in metrics:
        label = m.name.removesuffix('-mismatch')
        statuses = ', '.join(f'{s}: {c}' for s, c in m.status_counts.items())
        lines.append(
            f'| {label} | {_model(m.name)} | {m.cost_mean:.3g} | {m.cost_median:.3g} '
            f'| {m.cost_max:.3g} | {100 * m.fallback_share:.1f} % | {statuses} |'
        )
    return lines


def experiment_markdown(result: ExperimentResult, out_dir: Path) -> Path:
    """Write ``<out>/<name>/<name>.md`` with settings, figures and tables."""
    sc = result.scenario
    log0 = result.logs[0]
    cfg = log0.config
    metrics = list(result.metrics.values())
    fail = (
        f'{sc.failure_text} fails at t = {sc.fail_time:.2f} s'
        if sc.fail_joints
        else 'no joint fails'
    )
    lines = [
        f'# {sc.title} ({sc.figure})',
        '',
        sc.description,
        '',
        f'- Scenario file: `{Path(sc.source).name}`; {fail}; {sc.duration:.2f} s simulated at '
        f'dt = {1e3 * sc.dt:.1f} ms.',
        f'- Start posture q₀ = {list(sc.start_q)} rad ({", ".join(log0.joints)}).',
        f'- Gains k_p = {cfg.osc.kp:g}, k_v = {cfg.osc.kv:g}, k_vj = {cfg.osc.kvj:g} '
        f'(acceleration level), k_pj = {cfg.osc.kpj:g}; runs: '
        + ', '.join(f'`{r.label}` ({r.mode}, {dict(r.controller) or "-"})' for r in sc.runs)
        + '.',
        f'- Model: perfect and/or mismatch ({dict(sc.mismatch)}); the window of the error '
        f'tables is t_f … t_f + {sc.metrics_window:g} s.',
        f'- Wall time {result.wall_time:.1f} s for {result.simulated_time:.1f} simulated s '
        f'({result.simulated_time / max(result.wall_time, 1e-9):.2f}× real time).',
        '',
    ]
    for fig in result.figures:
        lines += [f'![{fig.stem}]({fig.name})', '']
    lines += [f'## Position error, t_f … t_f + {sc.metrics_window:g} s [cm]', '']
    lines += error_table(metrics) + ['']
    for title, extra in result.windows.items():
        lines += [f'## Position error, {title} [cm]', ''] + error_table(list(extra.values()))
        lines += ['']
    lines += [
        '## Prediction residual ‖ẍ_meas − ẍ_pred‖',
        '',
        'After the failure, before the first joint-limit contact, outside pushes; relative = '
        'residual / max(‖ẍ_meas‖, 0.01 m/s²). ẍ_meas = J(q)(q̇ₖ₊₁ − q̇ₖ)/dt + J̇q̇ from the '
        'true joint state.',
        '',
    ]
    lines += residual_table(metrics, swing=sc.plot == 'free_swing') + ['']
    lines += ['## Torque peaks |Γ| / limit [N·m] and position limits', '']
    lines += torque_table(metrics, log0.joints) + ['']
    lines += [
        '## Cost of eq. 28 at the commanded reference, over the window',
        '',
        "χ_a = ẍ* − ẍ′_a − J̇q̇, χ_u = ẍ′_u1 + ẍ_u2 with the run's H_a, H_u; without the QP "
        'ẍ′ = ẍ*.',
        '',
    ]
    lines += cost_table(metrics) + ['']
    path = out_dir / sc.name / f'{sc.name}.md'
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text('\n'.join(lines))
    return path


# --------------------------------------------------------------------------- summary


def _get(results: dict[str, ExperimentResult], name: str) -> ExperimentResult | None:
    return results.get(name)


def _verdict(ok: bool) -> str:
    return 'reproduced' if ok else 'not reproduced'


def summary_markdown(results: dict[str, ExperimentResult], path: Path, total_wall: float) -> Path:
    """``summary.md``: timing, and each of the paper's claims beside our numbers."""
    lines = [
        "# Offline reproduction of the paper's experiments — summary",
        '',
        "Generated by `uosc-experiments all`: ControllerCore (the node's core) driving "
        "ArmEmulator (pybullet, the emulator node's physics) in-process at 1 kHz. "
        '"perfect" = emulator and controller share the URDF; "mismatch" = the emulator\'s '
        'ModelMismatch as stated in each experiment file.',
        '',
        '## Timing',
        '',
        '| experiment | runs | simulated [s] | wall [s] | simulated s / wall s |',
        '| --- | ---: | ---: | ---: | ---: |',
    ]
    for name, r in results.items():
        lines.append(
            f'| [{name}]({name}/{name}.md) | {len(r.logs)} | {r.simulated_time:.1f} | '
            f'{r.wall_time:.1f} | {r.simulated_time / max(r.wall_time, 1e-9):.2f} |'
        )
    sim = sum(r.simulated_time for r in results.values())
    rate = sim / max(total_wall, 1e-9)
    lines += [f'| total | | {sim:.1f} | {total_wall:.1f} | {rate:.2f} |', '']
    lines += _settings(results)
    lines += ["## The paper's claims beside ours", '']
    lines += ['| claim (paper) | paper | here | verdict |', '| --- | --- | --- | --- |']
    lines += _claims(results)
    lines += ['']
    path.write_text('\n'.join(lines))
    return path


def _settings(results: dict[str, ExperimentResult]) -> list[str]:
    """How the numbers were obtained: posture, mismatch, windows, definitions."""
    any_result = next(iter(results.values()))
    mismatch = next(
        (dict(r.scenario.mismatch) for r in results.values() if r.scenario.mismatch), {}
    )
    lines = [
        '## Settings and definitions',
        '',
        f'- Start posture q₀ = {list(any_result.scenario.start_q)} rad (default of every '
        'scenario but `regulation-unrecoverable`): about 0.15 rad from the configuration '
        'whose gravity torque on the passive RShSag vanishes, so the arm can find a nearby '
        "equilibrium — the paper's picture. `regulation-unrecoverable` starts at "
        '(−0.5, −0.3, 0, −1.3, 0, 0, 0), forearm far forward, as the counter-example.',
        f'- Model mismatch ("mismatch" rows): {mismatch}: link masses and inertias scaled by '
        'U(1 − s, 1 + s), Coulomb friction [N·m] and viscous friction [N·m·s/rad] on every '
        'joint, encoder noise [rad] and velocity noise [rad/s] (std). The controller keeps '
        'the nominal URDF.',
        '- Errors use the true hand position; "RMS ‖e‖" is the RMS of the Euclidean error '
        '(our reading of the paper\'s "rms of the average control error"); windows start at '
        'the failure and last 1.3 s (tracking: also the whole 3 s triangle).',
        '- Prediction residuals are taken after the failure and before the first '
        "joint-limit contact, outside pushes; ẍ_meas comes from pybullet's integration, "
        'the prediction from Pinocchio.',
        '- The §3 simulations (free swing, regulation) fail ShP at t = 0.3 s; the §4.2 '
        'experiments (tracking, weightings, robustness) at t = 0, as in the paper.',
        '',
    ]
    return lines


RECOVERED = 0.02  # [m] error that counts as back at the target between pushes


def _errors_before_pushes(log: RunLog) -> list[float]:
    """‖e‖ just before each push after the first (one entry per push, the last at the end)."""
    pushed = np.any(log.force != 0.0, axis=1).astype(int)
    starts = np.flatnonzero(np.diff(pushed) == 1) + 1
    err = np.linalg.norm(log.x - log.x_des, axis=1)
    ends = list(starts[1:] - 1) + [err.shape[0] - 1]
    return [float(err[i]) for i in ends] if starts.size else []


def _claims(results: dict[str, ExperimentResult]) -> list[str]:
    rows: list[str] = []
    fs = _get(results, 'free-swing')
    if fs:
        m = fs.metrics.get('gravity')
        if m and m.residual_swing:
            r = m.residual_swing
            rows.append(
                f'| Fig. 2: ẍ_u2 + J̇q̇ "almost identical" to the measured ẍ | visual match '
                f'| residual median {_sci(r.median)}, p99 {_sci(r.p99)} m/s² (rel. p99 '
                f'{_sci(r.rel_p99)}) over {r.ticks} ticks before any limit | '
                f'{_verdict(r.rel_p99 < 1e-6)} |'
            )
    for name in ('regulation', 'regulation-unrecoverable'):
        reg = _get(results, name)
        if not reg:
            continue
        m = reg.metrics.get('osc')
        if not m:
            continue
        if m.residual_eq25 and m.residual:
            r, rp = m.residual_eq25, m.residual
            note = ''
            if r.rel_p99 >= 1e-6 and rp.rel_p99 < 1e-6:
                note = (
                    f'; torques saturated on {100 * m.saturated_share:.0f} % of the ticks, and '
                    f'eq. 25 is for the unclipped torque: with the applied torque '
                    f'J A⁻¹(Γ − b − g) + J̇q̇ matches to rel. p99 {_sci(rp.rel_p99)}'
                )
            rows.append(
                f'| Fig. 3 ({name}): eq. 25 "almost identical" to the measured ẍ | visual match '
                f'| residual p99 {_sci(r.p99)} m/s² (rel. p99 {_sci(r.rel_p99)}) over {r.ticks} '
                f'ticks after the failure, before any limit{note} | '
                f'{_verdict(r.rel_p99 < 1e-6)} |'
            )
        log = next(lg for lg in reg.logs if lg.name == 'osc')
        t_f = log.t_fail or 0.0
        i15 = min(int(round((t_f + 1.2) / log.dt)), log.t.shape[0] - 1)
        e15 = float(np.linalg.norm(log.x[i15] - log.x_des[i15]))
        limits = ', '.join(f'{j} at {t:.2f} s' for j, t in m.limit_first.items()) or 'no'
        ok = m.error_rises_then_falls and not m.limit_first and 0.3 <= m.t_peak <= 0.9
        rows.append(
            f'| Fig. 3 ({name}): error grows over t ≈ 0.3–0.7 s, hand back near start by '
            f't ≈ 1.5 s | drift then return | peak ‖e‖ {_cm(m.peak_norm)} cm at t = '
            f'{m.t_peak:.2f} s, ‖e‖ {_cm(e15)} cm at t = {log.t[i15]:.2f} s, RMS '
            f'{_cm(m.rms_norm)} cm; limits reached: {limits} | {_verdict(ok)} |'
        )
    tr = _get(results, 'tracking')
    if tr:
        for suffix, model in MODELS:
            osc = tr.windows.get('whole triangle', {}).get('osc' + suffix)
            qp = tr.windows.get('whole triangle', {}).get('qp' + suffix)
            if not (osc and qp):
                continue
            yz_lower = bool(np.hypot(qp.rms[1], qp.rms[2]) < np.hypot(osc.rms[1], osc.rms[2]))
            x_higher = bool(qp.rms[0] > osc.rms[0])
            rows.append(
                f'| Fig. 5 ({model}): the QP lowers the y–z error and raises '
                f'the x error | qualitative | RMS x/y/z over the triangle: osc '
                + '/'.join(_cm(v) for v in osc.rms)
                + ' cm, qp '
                + '/'.join(_cm(v) for v in qp.rms)
                + f' cm | y–z lower: {_verdict(yz_lower)}; x higher: {_verdict(x_higher)} |'
            )
    wt = _get(results, 'weightings')
    if wt:
        for suffix, model in MODELS:
            ms = {k.removesuffix(suffix): v for k, v in wt.metrics.items() if _model(k) == model}
            if len(ms) < 4:
                continue
            best = min(ms, key=lambda k: ms[k].rms_norm)
            rows.append(
                f'| Fig. 7 ({model}): diag(100,100,100) has the smallest RMS '
                f'‖e‖ over 0–1.3 s | 0.6 cm vs 1.2–1.4 cm | '
                + ', '.join(f'{k}: {_cm(v.rms_norm)} cm' for k, v in ms.items())
                + f' | {_verdict(best == "w100-100-100")} |'
            )
            zbest = min(ms, key=lambda k: ms[k].rms[2])
            a, b = ms.get('w100-1-100'), ms.get('w100-100-100')
            if a and b:
                rows.append(
                    f'| Fig. 7 ({model}): diag(100,1,100) gives the smallest z '
                    f'error | z RMS/peak 0.3/0.6 cm vs 0.5/1.6 cm for diag(100,100,100) | '
                    f'z RMS/peak {_cm(a.rms[2])}/{_cm(a.peak[2])} cm vs '
                    f'{_cm(b.rms[2])}/{_cm(b.peak[2])} cm; smallest z RMS: {zbest} | '
                    f'{_verdict(zbest == "w100-1-100")} |'
                )
    rb = _get(results, 'robustness')
    if rb:
        for name, m in rb.metrics.items():
            log = next(lg for lg in rb.logs if lg.name == name)
            before = _errors_before_pushes(log)
            e_max = float(np.max(np.linalg.norm(log.x - log.x_des, axis=1)))
            limits = ', '.join(m.limit_first) or 'none'
            worst = max(before + [m.final_error])
            if worst < RECOVERED and m.fallback_share < 0.01:
                verdict = 'reproduced'
            elif m.final_error < RECOVERED:
                verdict = 'partly: recovers, but not always before the next push'
            else:
                verdict = 'not reproduced'
            rows.append(
                f'| Fig. 4c ({_model(name)}): the QP controller copes with random pushes | '
                f'video | {len(before)} pushes; max ‖e‖ {_cm(e_max)} cm; ‖e‖ before each next '
                f'push and at the end: {", ".join(_cm(e) for e in before)} cm (recovered: < '
                f'{_cm(RECOVERED)} cm); position limits touched: {limits}; QP not ok: '
                f'{100 * m.fallback_share:.1f} % | {verdict} |'
            )
    return rows
