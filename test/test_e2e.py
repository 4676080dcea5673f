"""End to end: emulator and controller as separate processes, this process as the operator.

The pytest process fails RShSag through ``/arm_emulator/fail/RShSag`` and checks what the
paper's section 3.2.2 relies on: the fault mask reaches the controller, the failed joint
gets exactly zero torque, and the controller's ``x_dd_predicted`` (eq. 25 for the torque it
sent) equals the end-effector acceleration measured from consecutive joint states,
ẍ_k = J(q_k)(v_{k+1} − v_k)/dt + J̇q̇(q_k, v_k), computed here with an independent model.
"""

from __future__ import annotations

import os
import signal
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Vector3Stamped
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosproc import spin_until, start_node, stop_node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import SetBool

from uosc_ros.config import COMAN_JOINTS
from uosc_ros.model import RobotModel
from uosc_ros.nodes.ros_util import TRACE_DIR_ENV, TRACE_ROWS_ENV, fault_mask_qos
from uosc_ros.resources import urdf_path

DT = 1e-3  # [s] physics step of the emulator
STEP_NS = 1_000_000  # [ns] the same, between lockstep stamps
LIMIT_MARGIN = 1e-3  # [rad] distance from a joint stop that counts as "no limit active"
# Lockstep: the emulator waits for each command, so a controller paused by a loaded machine is
# not a stale driver. 60 s of missed ticks (beyond any test's timeout) keeps the staleness
# timer's safe command, a command that answers no state, out of every run: with 1000, a
# 0.35 s stall that the loaded machine stretched past 1 s sent one (CI, 2026-12-25).
LOCKSTEP_STALENESS = 'supervisor.stale_ticks:=60000'
TERMS = ('x_a', 'x_u1', 'x_u2', 'jdot_qdot', 'x_dd_predicted')
pytestmark = [pytest.mark.timeout(120), pytest.mark.ros, pytest.mark.slow]


def _ns(stamp: Any) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


class Recorder(Node):
    """Records joint states, the eq. 25 terms and fault masks, keyed by stamp [ns]."""

    def __init__(self) -> None:
        super().__init__('e2e_recorder')
        deep = QoSProfile(depth=1000, reliability=ReliabilityPolicy.BEST_EFFORT)
        self.js: list[tuple[int, float, np.ndarray, np.ndarray, np.ndarray]] = []
        self.terms: dict[str, dict[int, np.ndarray]] = {name: {} for name in TERMS}
        self.masks: list[tuple[float, list[float]]] = []
        self.create_subscription(JointState, '/joint_states', self._on_js, deep)
        for name in TERMS:
            self.create_subscription(
                Vector3Stamped,
                f'/uosc_controller/disturbance/{name}',
                lambda m, n=name: self._on_term(n, m),
                deep,
            )
        self.create_subscription(
            Float64MultiArray,
            '/fault_mask',
            lambda m: self.masks.append((time.monotonic(), list(m.data))),
            fault_mask_qos(),
        )
        self.loop: list[dict[str, str]] = []  # the controller's diagnostics values
        self.arm: list[dict[str, str]] = []  # the emulator's
        self.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag, 10)
        self.fail = self.create_client(SetBool, '/arm_emulator/fail/RShSag')

    def _on_diag(self, m: DiagnosticArray) -> None:
        for status in m.status:
            if status.name.startswith('uosc_controller'):
                self.loop.append({kv.key: kv.value for kv in status.values})
            elif status.name.startswith('arm_emulator'):
                self.arm.append({kv.key: kv.value for kv in status.values})

    def _on_js(self, m: JointState) -> None:
        self.js.append(
            (
                _ns(m.header.stamp),
                time.monotonic(),
                np.array(m.position),
                np.array(m.velocity),
                np.array(m.effort),
            )
        )

    def _on_term(self, name: str, m: Vector3Stamped) -> None:
        assert m.header.frame_id == 'world'
        self.terms[name][_ns(m.header.stamp)] = np.array([m.vector.x, m.vector.y, m.vector.z])


@pytest.fixture
def ros() -> Iterator[tuple[Recorder, SingleThreadedExecutor]]:
    rclpy.init()
    node = Recorder()
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        yield node, executor
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()


def _run_failure_scenario(
    ros: tuple[Recorder, SingleThreadedExecutor],
    tmp_path: Path,
    clock_mode: str,
    controller_args: tuple[str, ...],
    hold: float,
    after: float,
    trace_dir: Path | None = None,
    stall: float = 0.0,
) -> tuple[Recorder, float, list[str]]:
    """Start both processes, hold, fail RShSag, record; return the recorder and fail time.
    With ``stall`` the controller is stopped (SIGSTOP) for that long [s] before the failure
    and continued after it: the emulator re-publishes its state meanwhile.
    With ``trace_dir`` both nodes record every tick there (``uosc_ros.nodes.ros_util.
    TickTrace``, written when they stop): the controller the stamp of each state it answered,
    the torque sent and its prediction; the emulator each state it published."""
    node, executor = ros
    if trace_dir is not None:
        os.environ[TRACE_DIR_ENV] = str(trace_dir)  # inherited by both nodes
    try:
        procs = [
            start_node(  # stopped first: it writes its trace
                'uosc_ros.nodes.controller_node', *controller_args, log=tmp_path / 'ctl.log'
            ),
            start_node(
                'uosc_ros.nodes.emulator_node',
                '-p',
                f'clock_mode:={clock_mode}',
                log=tmp_path / 'emulator.log',
            ),
        ]
    finally:
        if trace_dir is not None:
            del os.environ[TRACE_DIR_ENV]
    logs: list[str] = []
    try:
        # Flowing: stamps advance (lockstep: only on commands) and the controller answers.
        def flowing() -> bool:
            advancing = len(node.js) > 50 and node.js[-1][0] - node.js[-50][0] > 0
            return advancing and len(node.terms['x_dd_predicted']) > 50

        assert spin_until(executor, flowing, 40.0), 'joint states / commands do not flow'
        assert node.fail.wait_for_service(timeout_sec=10.0)
        spin_until(executor, lambda: False, hold)
        if stall > 0.0:
            os.kill(procs[0].pid, signal.SIGSTOP)
            spin_until(executor, lambda: False, stall)
        future = node.fail.call_async(SetBool.Request(data=True))
        assert spin_until(executor, future.done, 10.0)
        if stall > 0.0:
            spin_until(executor, lambda: False, 0.05)  # the mask is queued at the controller
            os.kill(procs[0].pid, signal.SIGCONT)
        assert future.result() is not None and future.result().success
        t_fail = time.monotonic()
        failed = [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
        assert spin_until(executor, lambda: any(m[1] == failed for m in node.masks), 5.0)
        spin_until(executor, lambda: False, after)
    finally:
        for proc in procs:
            stop_node(proc)
        for name in ('emulator.log', 'ctl.log'):
            logs.append((tmp_path / name).read_text(errors='replace'))
    return node, t_fail, logs


def _measured_vs_predicted(
    trace_dir: Path,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, int]:
    """Pairs (k, k+1) of consecutive published joint states, 0.5–1.5 ms apart, with no joint
    near a stop and a prediction for state k, all taken from the nodes' own traces (every
    state the emulator published, every prediction the controller made: a best-effort Python
    subscriber on a loaded machine keeps too few consecutive pairs to check).

    Returns stamps [ns], the controller's prediction at k, the measured acceleration, the
    acceleration the applied torque gives in this test's own model,
    J A⁻¹(τ_applied − b − g) + J̇q̇ with τ_applied the effort reported in state k+1, and the
    number of misaligned pairs (kept): those whose applied torque was not the command
    computed from state k (the prediction and the applied-torque acceleration disagree), as
    when a realtime step applies a command a step late or twice, and at the failure.
    """
    model = RobotModel(urdf_path(), 'RBall', list(COMAN_JOINTS))
    state = model.new_state()
    lower, upper = model.limits.lower + LIMIT_MARGIN, model.limits.upper - LIMIT_MARGIN
    with np.load(trace_dir / 'uosc_controller.npz') as ctl:
        assert int(ctl['dropped']) == 0, 'the controller trace was full'
        predicted = {
            int(k): np.array(x)
            for k, x in zip(ctl['stamp_ns'], ctl['x_dd_predicted'], strict=True)
            if np.all(np.isfinite(x))
        }
    with np.load(trace_dir / 'arm_emulator_steps.npz') as steps:
        assert int(steps['dropped']) == 0, 'the emulator trace was full'
        by_stamp = {
            int(k): (np.array(q), np.array(v), np.array(e))
            for k, q, v, e in zip(
                steps['stamp_ns'], steps['q'], steps['v'], steps['effort'], strict=True
            )
        }
    rows: list[tuple[int, np.ndarray, np.ndarray, np.ndarray]] = []
    misaligned = 0
    ordered = sorted(by_stamp)
    for k0, k1 in zip(ordered[:-1], ordered[1:], strict=True):
        if not 0.5e6 < k1 - k0 < 1.5e6 or k0 not in predicted:
            continue
        (q0, v0, _), (q1, v1, effort1) = by_stamp[k0], by_stamp[k1]
        if np.any(q0 < lower) or np.any(q0 > upper) or np.any(q1 < lower) or np.any(q1 > upper):
            continue
        model.update(state, q0, v0)
        applied = state.J @ np.linalg.solve(state.A, effort1 - state.h) + state.jdot_qdot
        if np.abs(applied - predicted[k0]).max() > 1e-6 * (1.0 + np.abs(applied).max()):
            misaligned += 1
        measured = state.J @ (v1 - v0) / DT + state.jdot_qdot
        rows.append((k0, predicted[k0], measured, applied))
    stamps = np.array([r[0] for r in rows])
    pred, meas, appl = (np.array([r[i] for r in rows]) for i in (1, 2, 3))
    return stamps, pred, meas, appl, misaligned


@dataclass
class Answer:
    """One answer of the controller to a state, from its trace: the torque sent [N·m] and
    the eq. 25 prediction it made for that torque [m/s²]."""

    tau: np.ndarray
    predicted: np.ndarray


@dataclass
class LockstepPairs:
    """Every pair (k, k+1) of consecutive lockstep states (1 ms apart, no joint within
    LIMIT_MARGIN of a stop, state k answered), sorted by what was applied in step k+1."""

    aligned: list[tuple[int, np.ndarray, np.ndarray]]  # (stamp k, ẍ predicted, ẍ measured)
    failure: list[tuple[int, np.ndarray, np.ndarray]]  # the same, prediction corrected
    repeated: list[int]  # stamps k whose step applied an answer to state k - 1
    unexplained: list[int]  # anything else (must be none)
    answered_twice: list[int]  # stamps k the controller answered with two different torques


def _zeroed(effort: np.ndarray, tau: np.ndarray) -> bool:
    """Whether ``effort`` is ``tau`` with RShSag's entry, non-zero in ``tau``, zeroed."""
    return effort[0] == 0.0 and tau[0] != 0.0 and np.array_equal(effort[1:], tau[1:])


def _lockstep_pairs(
    states: list[tuple[int, float, np.ndarray, np.ndarray, np.ndarray]],
    trace: dict[int, list[Answer]],
) -> LockstepPairs:
    """Align every pair exactly, by the torque the emulator applied in step k+1 (the effort of
    state k+1, from the emulator's record of every state it published) against the
    controller's record of each answer it gave to state k (``trace``: the torque sent and the
    prediction it made for that torque), never by the prediction under test:

    - aligned: the effort is the torque of an answer to k, bit for bit; that answer's
      prediction is compared with the measured ẍ_k;
    - the failure: the effort is an answer's torque with RShSag's entry zeroed (the emulator
      zeroed it before the controller heard of the failure); the answer's prediction plus
      J A⁻¹(τ_applied − τ_k) — the prediction of the torque applied — is compared;
    - repeated: the effort is an answer to state k−1, zeroed or not (lockstep: the emulator
      re-publishes a state after 100 ms without a command, a stalled controller answers both
      copies, so a step applies the older answer); not compared, counted;
    - unexplained: anything else.

    A state answered twice can be answered differently (the fault mask arrived between the
    copies: CI, 2026-12-24), which is why the prediction compared is the one the controller
    traced with the torque that was applied.
    """
    model = RobotModel(urdf_path(), 'RBall', list(COMAN_JOINTS))
    state = model.new_state()
    lower, upper = model.limits.lower + LIMIT_MARGIN, model.limits.upper - LIMIT_MARGIN
    by_stamp: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
    for stamp, _, q, v, effort in states:
        by_stamp.setdefault(stamp, (q, v, effort))
    out = LockstepPairs([], [], [], [], [])
    ordered = sorted(by_stamp)
    for k0, k1 in zip(ordered[:-1], ordered[1:], strict=True):
        if k1 - k0 != STEP_NS or k0 not in trace:
            continue  # not consecutive, or a state the controller never answered
        (q0, v0, _), (q1, v1, effort1) = by_stamp[k0], by_stamp[k1]
        if np.any(q0 < lower) or np.any(q0 > upper) or np.any(q1 < lower) or np.any(q1 > upper):
            continue
        answers = trace[k0]
        if any(not np.array_equal(a.tau, answers[0].tau) for a in answers[1:]):
            out.answered_twice.append(k0)
        model.update(state, q0, v0)
        measured = state.J @ (v1 - v0) / DT + state.jdot_qdot
        applied = [a for a in answers if np.array_equal(effort1, a.tau)]
        zeroed = [a for a in answers if _zeroed(effort1, a.tau)]
        if applied:
            out.aligned.append((k0, applied[0].predicted, measured))
        elif zeroed:
            correction = state.J @ np.linalg.solve(state.A, effort1 - zeroed[0].tau)
            out.failure.append((k0, zeroed[0].predicted + correction, measured))
        elif any(
            np.array_equal(effort1, a.tau) or _zeroed(effort1, a.tau)
            for a in trace.get(k0 - STEP_NS, [])
        ):
            out.repeated.append(k0)
        else:
            out.unexplained.append(k0)
    return out


def _read_trace(path: Path) -> dict[int, list[Answer]]:
    """The controller's trace: stamp [ns] of each answered state → its answers, in order."""
    with np.load(path) as data:
        assert int(data['dropped']) == 0, 'the trace was full'
        sent: dict[int, list[Answer]] = {}
        for stamp, tau, pred in zip(
            data['stamp_ns'], data['tau'], data['x_dd_predicted'], strict=True
        ):
            sent.setdefault(int(stamp), []).append(Answer(np.array(tau), np.array(pred)))
    return sent


def _untraced_commands(trace_dir: Path, trace: dict[int, list[Answer]]) -> int:
    """How many commands the emulator took (its record of every command) are none of the
    controller's traced answers, bit for bit: 0 unless the controller sent a command that
    answers no state (its staleness timer's safe command)."""
    sent = {a.tau.tobytes() for answers in trace.values() for a in answers}
    with np.load(trace_dir / 'arm_emulator_commands.npz') as taken:
        assert int(taken['dropped']) == 0, 'the emulator command trace was full'
        return sum(np.asarray(tau, dtype=float).tobytes() not in sent for tau in taken['tau'])


def _published_states(
    trace_dir: Path,
) -> list[tuple[int, float, np.ndarray, np.ndarray, np.ndarray]]:
    """Every joint state the emulator published, from its trace, sorted by stamp, as the
    recorder's rows: (stamp [ns], publication time [s] on the system clock, q, q̇, effort)."""
    with np.load(trace_dir / 'arm_emulator_steps.npz') as steps:
        assert int(steps['dropped']) == 0, 'the emulator trace was full'
        rows = [
            (int(k), 1e-9 * float(p), np.array(q), np.array(v), np.array(e))
            for k, p, q, v, e in zip(
                steps['stamp_ns'], steps['pub_ns'], steps['q'], steps['v'], steps['effort'],
                strict=True,
            )
        ]  # fmt: skip
    return sorted(rows, key=lambda row: row[0])


State = tuple[int, float, np.ndarray, np.ndarray, np.ndarray]  # a _published_states row


@dataclass
class FailureWindow:
    """The emulator's states under control (any effort non-zero) around a joint's failure
    as the arm saw it: its first state with exactly 0 on the joint (after the request)."""

    controlled: list[State]  # every state under control, by stamp
    before: np.ndarray  # q of the last state before the failure [rad]
    after: list[State]  # the states from the failure on, over the window asked for

    def hand_error(self, model: RobotModel) -> np.ndarray:
        """|x(q) − x(q_before)| [m] of each state after, on ``model``."""
        hold = model.ee_position(self.before)
        return np.array([np.linalg.norm(model.ee_position(row[2]) - hold) for row in self.after])


def _failure_window(
    trace_dir: Path, joint: int, seconds: float, requested: float = -np.inf
) -> FailureWindow:
    """The states of the ``seconds`` after ``joint``'s failure, from the emulator's trace in
    ``trace_dir`` (every state, not what the test's best-effort subscription got); the
    failure is the first state published after ``requested`` (system clock [s], the
    service request's time) with 0 N·m on the joint. Asserts they span > seconds − 0.1 s."""
    controlled = [row for row in _published_states(trace_dir) if np.any(row[4] != 0.0)]
    first = next(
        i for i, row in enumerate(controlled) if row[1] >= requested and row[4][joint] == 0.0
    )
    t0 = controlled[first][0]
    after = [row for row in controlled[first:] if row[0] - t0 <= seconds * 1e9]
    assert after[-1][0] - t0 > (seconds - 0.1) * 1e9, f'fewer than {seconds - 0.1} s recorded'
    return FailureWindow(controlled, controlled[first - 1][2], after)


def _check_common(node: Recorder, t_fail: float) -> None:
    """RShSag effort nonzero before the failure and exactly 0 in every later state (by
    stamp: the recorder may process messages late), the transient-local mask before the
    failure, and finite terms."""
    # Rows before the first command carry zero effort on every joint: not yet controlled.
    ordered = [row for row in sorted(node.js, key=lambda row: row[0]) if np.any(row[4] != 0.0)]
    zero = np.array([row[4][0] == 0.0 for row in ordered])
    assert zero.any(), 'RShSag effort never zero'
    first = int(np.argmax(zero))
    assert first > 0 and not zero[:first].any()
    assert zero[first:].all(), 'RShSag effort not exactly zero after the failure'
    assert len(zero) - first > 20
    assert node.masks[0][1] == [0.0] * 7  # transient local: the mask before the failure
    for name in TERMS:
        values = np.array(list(node.terms[name].values()))
        assert len(values) > 20, name
        assert np.all(np.isfinite(values)), name


@pytest.mark.parametrize(('mode', 'stall'), [('osc', 0.0), ('dynamics_qp', 0.0), ('osc', 0.35)])
def test_lockstep_failure_prediction_matches_measurement(
    ros: tuple[Recorder, SingleThreadedExecutor], tmp_path: Path, mode: str, stall: float
) -> None:
    """Lockstep, perfect model, eq. 16 (``osc``) and the dynamics QP: after RShSag fails its
    effort is exactly 0, every eq. 25 term is finite, every effort is inside the URDF's
    limits, and x_dd_predicted(t_k) equals the finite-difference acceleration of states
    k, k+1 to 1e-6 relative (|error| ≤ 1e-6·max|ẍ| + 1e-6 m/s²) on every pair 1 ms apart
    with no joint within 1 mrad of a stop, the failure's steps included (their prediction
    corrected by the torque the emulator zeroed). Pairs are aligned exactly by the torque
    applied against the controller's record of what it sent for each stamp
    (:func:`_lockstep_pairs`); a pair that cannot be aligned fails the test, so does a
    command the emulator took that the controller did not trace as an answer, a repeated
    answer is bounded, and every prediction published is one the controller traced; there
    are pairs both before and after the failure. With ``stall`` the controller is stopped
    for 0.35 s across the failure call (a stalled process on a loaded machine): the mask
    then reaches it late (tens of failure steps to check) and, when the stop caught it
    inside a tick, it answers the re-published state twice, once on each mask (the case
    that failed CI on 2026-12-24 when the recorder kept the second answer's prediction for
    the first answer's torque)."""
    node, t_fail, logs = _run_failure_scenario(
        ros, tmp_path, 'lockstep', ('-p', LOCKSTEP_STALENESS, '-p', f'mode:={mode}'),
        hold=1.0, after=2.0, trace_dir=tmp_path / 'trace', stall=stall,
    )  # fmt: skip
    _check_common(node, t_fail)
    effort_limit = RobotModel(urdf_path(), 'RBall', list(COMAN_JOINTS)).limits.effort
    assert all(np.all(np.abs(row[4]) <= effort_limit) for row in node.js)
    trace = _read_trace(tmp_path / 'trace' / 'uosc_controller.npz')
    states = _published_states(tmp_path / 'trace')
    pairs = _lockstep_pairs(states, trace)
    foreign = _untraced_commands(tmp_path / 'trace', trace)
    assert not foreign, (
        f'the emulator took {foreign} commands the controller never traced as answers',
        logs[1][-3000:],
    )  # fmt: skip
    total = len(pairs.aligned) + len(pairs.failure) + len(pairs.repeated)
    print(f'lockstep {mode}, stall {stall} s: {len(pairs.aligned)} aligned pairs, failure '
          f'{[k for k, *_ in pairs.failure]}, repeated {pairs.repeated}, unexplained '
          f'{pairs.unexplained}, answered twice {pairs.answered_twice}')  # fmt: skip
    assert not pairs.unexplained, pairs.unexplained
    assert len(pairs.aligned) > 100, logs
    # A repeated answer needs 100 ms without a command (a stalled controller): rare, never
    # more than 1 % of the pairs (each is one step, told apart exactly).
    assert len(pairs.repeated) <= max(2, total // 100), pairs.repeated
    # The topic under test carries what the controller traced: each prediction this
    # recorder received for a state is, bit for bit, one the controller made for it. This
    # best-effort Python subscriber, taking six topics at the loop's rate, loses most of
    # them on a loaded machine (a tenth kept with the two cores busy): a hundred must arrive.
    published = node.terms['x_dd_predicted']
    untraced = [
        k for k, p in published.items()
        if not any(np.array_equal(p, a.predicted) for a in trace.get(k, []))
    ]  # fmt: skip
    assert not untraced, untraced
    assert len(published) > 100, (len(published), len(trace))
    # The failure: the steps between the emulator zeroing RShSag (from the step after
    # state first_zero − 1) and the controller hearing of it, contiguous; none once an
    # answer sent after hearing was applied (the first aligned pair from there: the mask
    # stays). None at all if the controller heard before answering first_zero − 1, and
    # some steps there may be repeated answers or states never answered (after a stall).
    first_zero = min(stamp for stamp, _, _, _, e in states if np.any(e != 0.0) and e[0] == 0.0)
    failure_ticks = [k for k, *_ in pairs.failure]
    heard = min(k for k, *_ in pairs.aligned if k >= first_zero - STEP_NS)
    assert all(first_zero - STEP_NS <= k < heard for k in failure_ticks), (
        failure_ticks, first_zero, heard,
    )  # fmt: skip
    assert np.all(np.diff(failure_ticks) == STEP_NS), failure_ticks
    checked = pairs.aligned + pairs.failure
    pred = np.array([p for _, p, _ in checked])
    meas = np.array([m for _, _, m in checked])
    scale = np.abs(meas).max()
    err = np.abs(pred - meas).max(axis=1)
    worst = float(err.max())
    print(f'lockstep {mode}: {len(checked)} pairs (failure included), max |ẍ_pred − ẍ_meas| = '
          f'{worst:.3e} m/s², max |ẍ| = {scale:.3f} m/s²')  # fmt: skip
    worst_k = checked[int(err.argmax())][0]
    where = (worst_k - first_zero) // STEP_NS, worst_k in failure_ticks, len(trace[worst_k])
    assert worst <= 1e-6 * scale + 1e-6, (worst, scale, 'steps after first zero, failure?', where)
    # Pairs from both sides of the failure: the mask-0 and mask-1 laws were both checked.
    stamps = np.array([k for k, *_ in checked])
    assert stamps.min() < first_zero < stamps.max()
    assert np.sum(stamps > first_zero) > 20


@pytest.mark.flaky(reruns=1)  # a time bound on a shared VM: see docs/testing.md
@pytest.mark.parametrize('mode', ['osc', 'dynamics_qp'])
def test_realtime_failure_prediction_and_loop_rate(
    ros: tuple[Recorder, SingleThreadedExecutor], tmp_path: Path, mode: str
) -> None:
    """Realtime (1 kHz wall clock): the failed joint gets exactly 0 N·m, the terms are
    finite, and the prediction agrees with the measured acceleration loosely — a command
    may be applied a step late or twice, so only the median error over all pairs is bounded
    (below 20 % of the RMS acceleration plus 0.05 m/s²). Reports the achieved loop rate and
    the share of steps that used the command computed from their own state."""
    node, t_fail, logs = _run_failure_scenario(
        ros, tmp_path, 'realtime', ('-p', f'mode:={mode}'), hold=1.0, after=2.0,
        trace_dir=tmp_path / 'trace',
    )  # fmt: skip
    _check_common(node, t_fail)
    stamps, pred, meas, appl, misaligned = _measured_vs_predicted(tmp_path / 'trace')
    assert len(stamps) > 100, logs
    # The arm's own consistency: the measured acceleration is the one its reported torque
    # gives, to 1e-6, on at least 99 % of the pairs. In realtime a step can be one whose
    # reported effort is not what acted over it (the watchdog's brakes engaging or
    # releasing when the loaded machine delays commands); lockstep checks every pair.
    off = np.abs(meas - appl).max(axis=1) > 1e-6 * np.abs(meas).max() + 1e-6
    assert off.mean() <= 0.01, (int(off.sum()), len(off))
    err = np.linalg.norm(pred - meas, axis=1)
    rms = float(np.sqrt(np.mean(np.sum(meas**2, axis=1))))
    wall = node.js[-1][1] - node.js[0][1]
    rate_js = len(node.js) / wall
    rate_pred = len(node.terms['x_dd_predicted']) / wall
    loop = node.loop[-1]
    print(f'realtime {mode}: controller loop {loop["rate_hz"]} Hz '
          f'(compute p50 {loop["compute_p50_us"]} µs, p99 {loop["compute_p99_us"]} µs); '
          f'recorder got joint states {rate_js:.0f} Hz, '
          f'predictions {rate_pred:.0f} Hz, '
          f'{len(stamps)} pairs, median error {np.median(err):.3e} m/s², '
          f'RMS ẍ {rms:.3f} m/s², aligned {1 - misaligned / len(stamps):.1%}')  # fmt: skip
    assert np.median(err) < 0.2 * rms + 0.05, (np.median(err), rms)


@pytest.mark.flaky(reruns=1)  # a time bound on a shared VM: see docs/testing.md
@pytest.mark.timeout(300)
def test_realtime_shoulder_yaw_failure_is_held_by_the_fault_reaction(
    ros: tuple[Recorder, SingleThreadedExecutor], tmp_path: Path
) -> None:
    """Realtime, ``dynamics_qp`` with today's fault plan (``fault_plan.kind: plan``; the
    default recovery is the next tests'): the controller's worker precomputes
    the reaction to the yaw's failure while the arm rests (``fault_plan.precompute``: 1/1
    ready); RShYaw then fails and the precomputed plan is tracked at once. The hand, measured from
    the joint states with this test's own model, stays within an RMS error of 1 cm of the
    point held at the failure over the next 1.5 s (the one-step QP alone loses it: 29 cm
    in the offline comparison), the yaw's effort is exactly 0 and every effort is inside
    the URDF's limits."""
    node, executor = ros
    fail = node.create_client(SetBool, '/arm_emulator/fail/RShYaw')
    args = (
        '-p',
        'mode:=dynamics_qp',
        '-p',
        'fault_plan.enabled:=true',
        '-p',
        'fault_plan.kind:=plan',
        '-p',
        "fault_plan.precompute:=['RShYaw']",
        '-p',
        'dynamics_qp.task_weight:=[100.0, 100.0, 100.0]',
    )
    procs = [
        start_node(
            'uosc_ros.nodes.emulator_node',
            log=tmp_path / 'emulator.log',
            env_extra={TRACE_DIR_ENV: str(tmp_path / 'trace')},
        ),
        start_node('uosc_ros.nodes.controller_node', *args, log=tmp_path / 'ctl.log'),
    ]
    try:

        def ready() -> bool:
            return bool(node.loop) and node.loop[-1].get('fault_reactions_ready') == '1/1'

        assert spin_until(executor, ready, 240.0), (
            node.loop[-1:],
            (tmp_path / 'ctl.log').read_text(),
        )
        assert fail.wait_for_service(timeout_sec=10.0)
        future = fail.call_async(SetBool.Request(data=True))
        assert spin_until(executor, future.done, 10.0)
        assert future.result() is not None and future.result().success
        t_fail = time.monotonic()
        # 1.5 s of the arm's own stamps after the first state with the yaw's effort at 0:
        # this process may receive the states late (the nodes' threads run SCHED_FIFO on
        # the two cores) and drop some (best effort), so the wait is on stamps, not time.
        seen = {'next': 0, 'fail': 0}

        def failure_recorded_for(span_ns: float) -> bool:
            for row in node.js[seen['next'] :]:
                if not seen['fail'] and row[4][2] == 0.0 and np.any(row[4] != 0.0):
                    seen['fail'] = row[0]
            seen['next'] = len(node.js)
            return bool(seen['fail']) and node.js[-1][0] - seen['fail'] > span_ns

        assert spin_until(executor, lambda: failure_recorded_for(1.6e9), 120.0), (
            'the failure was not seen with 1.6 s after it in the joint states'
        )
    finally:
        for proc in procs:
            stop_node(proc)
    model = RobotModel(urdf_path(), 'RBall', list(COMAN_JOINTS))
    window = _failure_window(tmp_path / 'trace', 2, 1.5)  # the yaw's first 0 N·m state
    after = window.after
    assert len(after) >= 1000, f'{len(after)} states published in 1.5 s'
    assert all(row[4][2] == 0.0 for row in after)
    assert all(np.all(np.abs(row[4]) <= model.limits.effort) for row in window.controlled)
    err = window.hand_error(model)
    rms = float(np.sqrt(np.mean(err**2)))
    print('error [cm] every 0.1 s:', np.round(100 * err[::100], 2))
    reaction = [d for d in node.loop if 'fault_reaction' in d]
    print(f'realtime fail-ShY with the fault reaction: RMS {100 * rms:.2f} cm, '
          f'peak {100 * err.max():.2f} cm, {len(after)} states, '
          f'reaction {reaction[-1] if reaction else None}, '
          f'wall {time.monotonic() - t_fail:.1f} s')  # fmt: skip
    assert reaction and reaction[-1]['fault_reaction'] == 'plan'
    assert rms < 0.01, rms


def _failed_after_stamp(node: Recorder, announced: bool = True) -> int:
    """The stamp [ns] of the last joint state before RShSag's failure took effect, as the
    emulator reports it on /diagnostics. The recorder cannot find it from its own records:
    its best-effort subscription keeps roughly one state in 10-20 on the loaded machine, so
    the last recorded state before the first recorded zero effort can be tens of ms early.
    Checked against what was recorded: RShSag's effort is nonzero in every recorded
    controlled state up to that stamp and, when the drive announces its failure, exactly 0
    in every one after it (a silent drive reports its command until the controller, having
    detected the failure, commands 0)."""
    reported = [
        d['failed_after_stamp.RShSag'] for d in node.arm if 'failed_after_stamp.RShSag' in d
    ]
    assert reported, node.arm[-1:]
    t_fail = round(float(reported[-1]) * 1e9)
    controlled = [row for row in node.js if np.any(row[4] != 0.0)]
    assert all(row[4][0] != 0.0 for row in controlled if row[0] <= t_fail)
    if announced:
        assert all(row[4][0] == 0.0 for row in controlled if row[0] > t_fail)
    return t_fail


def _hand_error_after_failure(
    rows: list[tuple[Any, ...]], model: RobotModel, t_fail: int, zero_from: int | None = None
) -> float:
    """The RMS distance [m] of the hand, over the 1.5 s of stamps after ``t_fail`` [ns],
    from where it was in the last recorded state at or before ``t_fail``; RShSag's reported
    effort must be exactly 0 in every state stamped after ``zero_from`` (default
    ``t_fail``)."""
    by_stamp = {row[0]: row for row in rows}  # one row per stamp
    controlled = [by_stamp[k] for k in sorted(by_stamp) if np.any(by_stamp[k][4] != 0.0)]
    first = next(i for i, row in enumerate(controlled) if row[0] > t_fail)
    after = [row for row in controlled[first:] if row[0] - t_fail <= 1.5e9]
    assert after[-1][0] - t_fail > 1.4e9, 'fewer than 1.4 s recorded after the failure'
    zero_from = t_fail if zero_from is None else zero_from
    assert all(row[4][0] == 0.0 for row in after if row[0] > zero_from), 'RShSag effort'
    hold = model.ee_position(controlled[first - 1][2])
    err = np.array([np.linalg.norm(model.ee_position(row[2]) - hold) for row in after])
    return float(np.sqrt(np.mean(err**2)))


def _run_rshsag(
    ros: tuple[Recorder, SingleThreadedExecutor], tmp_path: Path, announce: bool
) -> tuple[Recorder, list[tuple[float, list[float]]], list[tuple[float, list[float]]]]:
    """Both nodes (lockstep, osc, fault_source both), hold 0.3 s, fail RShSag with the
    emulator announcing it or not, 2 s more; a recorder of this run only (none of an earlier
    run's queued messages), the detected masks and the commands, each with its monotonic
    reception time."""
    executor = ros[1]
    node = Recorder()
    executor.add_node(node)
    detected: list[tuple[float, list[float]]] = []
    commands: list[tuple[float, list[float]]] = []
    node.create_subscription(
        Float64MultiArray,
        '/uosc_controller/detected_fault_mask',
        lambda m: detected.append((time.monotonic(), list(m.data))),
        fault_mask_qos(),
    )
    node.create_subscription(
        Float64MultiArray,
        '/effort_controller/commands',
        lambda m: commands.append((time.monotonic(), list(m.data))),
        QoSProfile(depth=1000, reliability=ReliabilityPolicy.BEST_EFFORT),
    )
    flag = 'true' if announce else 'false'
    procs = [
        start_node(
            'uosc_ros.nodes.emulator_node',
            '-p',
            f'announce_faults:={flag}',
            '-p',
            'clock_mode:=lockstep',
            log=tmp_path / f'emulator-{flag}.log',
        ),
        start_node(
            'uosc_ros.nodes.controller_node',
            '-p',
            LOCKSTEP_STALENESS,
            log=tmp_path / f'ctl-{flag}.log',
        ),
    ]
    try:
        # 0.3 s of stamps and 300 recorded states (the recorder keeps a fraction of them,
        # so the failure comes a few seconds of stamps in): the filters are warm and the arm
        # is near q0 (the null space drifts under joint damping alone; offline, the delay
        # is the same failing at 0.3, 1 or 2 s, docs/fault-detection.md).
        def settled() -> bool:
            held = len(node.js) > 300 and node.js[-1][0] - node.js[0][0] > 0.3e9
            return held and bool(detected) and len(commands) > 300

        assert spin_until(executor, settled, 120.0), (
            f'{len(node.js)} joint states, {len(detected)} detected masks, {len(commands)} '
            f'commands; ' + (tmp_path / f'ctl-{flag}.log').read_text()
        )
        assert node.fail.wait_for_service(timeout_sec=10.0)
        future = node.fail.call_async(SetBool.Request(data=True))
        assert spin_until(executor, future.done, 10.0)
        assert future.result() is not None and future.result().success
        if not announce:
            assert spin_until(executor, lambda: detected[-1][1][0] == 1.0, 10.0), 'not detected'
        else:
            assert spin_until(executor, lambda: any(m[1][0] == 1.0 for m in node.masks), 10.0)
        # 2 s of stamps after the failure took effect, however far the recorder lags.
        failed_at: list[int] = []

        def recorded_after() -> bool:
            if not failed_at:
                failed_at.extend(r[0] for r in node.js if r[4][0] == 0.0 and np.any(r[4] != 0.0))
            return bool(failed_at) and node.js[-1][0] - min(failed_at) > 2.0e9

        assert spin_until(executor, recorded_after, 60.0), 'fewer than 2 s after the failure'
    finally:
        for proc in procs:
            stop_node(proc)
        executor.remove_node(node)
    return node, detected, commands


@pytest.mark.flaky(reruns=1)  # a time bound on a shared VM: see docs/testing.md
@pytest.mark.timeout(480)
def test_silent_shoulder_failure_is_detected_within_50_ms_and_held(
    ros: tuple[Recorder, SingleThreadedExecutor], tmp_path: Path
) -> None:
    """Lockstep (one physics step per command, so joint-state stamps are simulated time
    however loaded the machine is), ``osc``, ``fault_source`` both, both nodes live. With
    ``announce_faults:=false`` the emulator fails RShSag but ``/fault_mask`` stays all
    zero; the controller's momentum observer latches RShSag alone on
    ``~/detected_fault_mask`` (all zero before: no false alarm while holding), at a
    joint-state stamp (its ``/diagnostics`` detection time) within 50 ms of the last state
    before the failure took effect (the stamp the emulator reports on ``/diagnostics``,
    checked against the recorded efforts: nonzero up to it, exactly 0 after it); the
    controller then reports RShSag
    un-actuated in its core (whose torque for it is exactly 0 N·m), as for an announced
    failure, and the hand, measured with this test's own model, stays as close to where it
    was as when the failure is announced: RMS over 1.5 s ≤ 1.5 × the announced run's +
    1 mm."""
    model = RobotModel(urdf_path(), 'RBall', list(COMAN_JOINTS))
    node, detected, commands = _run_rshsag(ros, tmp_path, announce=False)
    assert all(m[1] == [0.0] * 7 for m in node.masks), 'fault_mask announced the failure'
    first_detected = next(i for i, m in enumerate(detected) if any(m[1]))
    assert detected[first_detected][1] == [1.0] + [0.0] * 6, detected[first_detected]
    assert all(m[1] == [0.0] * 7 for m in detected[:first_detected]), 'false alarm'
    assert all(m[1] == detected[first_detected][1] for m in detected[first_detected:])
    t_fail = _failed_after_stamp(node, announced=False)
    report = [d for d in node.loop if d.get('detection.joint')]
    assert report and report[-1]['detection.joint'] == 'RShSag', node.loop[-1:]
    assert report[-1]['detection.detected_joints'] == 'RShSag'
    t_detected = round(float(report[-1]['detection.time_s']) * 1e9)
    delay = (t_detected - t_fail) * 1e-9
    # The silent drive reports its command. The detector runs after the command answering
    # the detecting state went out, so the next command is the first with RShSag at 0 and
    # the state after it the first to report 0.
    first_zero = min(r[0] for r in node.js if r[0] > t_fail and r[4][0] == 0.0)
    print(
        f'silent RShSag: first 0 effort {(first_zero - t_detected) * 1e-6:.0f} ms after '
        'the detecting state'
    )
    rms_silent = _hand_error_after_failure(node.js, model, t_fail, zero_from=t_detected + STEP_NS)
    fraction = float(report[-1]['detection.torque_fraction'])
    # The core's own mask, as it reports it: RShSag un-actuated (its torque is then exactly
    # 0, the supervisor's guard, as for an announced failure).
    assert report[-1]['failed_joints'] == 'RShSag', report[-1]
    assert any(c[0] != 0.0 for _, c in commands), 'RShSag never commanded'
    silent_js = len(node.js)
    node.destroy_node()
    node, _, _ = _run_rshsag(ros, tmp_path, announce=True)
    rms_announced = _hand_error_after_failure(node.js, model, _failed_after_stamp(node))
    node.destroy_node()
    print(f'silent RShSag: detected {1e3 * delay:.1f} ms after the failure (stamps), '
          f'fraction {fraction:.2f}; hand RMS silent {100 * rms_silent:.2f} cm, announced '
          f'{100 * rms_announced:.2f} cm; {silent_js} states')  # fmt: skip
    assert 0.0 < delay <= 0.05, delay
    assert rms_silent <= 1.5 * rms_announced + 1e-3, (rms_silent, rms_announced)


@pytest.mark.flaky(reruns=1)  # a time bound on a shared VM: see docs/testing.md
@pytest.mark.timeout(420)
@pytest.mark.parametrize(
    ('joint', 'space'), [('RElbj', 'position'), ('RWrj1', 'position'), ('RElbj', 'pose')]
)
def test_realtime_failure_recovers_through_the_recovery_plan(
    ros: tuple[Recorder, SingleThreadedExecutor], tmp_path: Path, joint: str, space: str
) -> None:
    """Realtime, the controller's defaults (``dynamics_qp``, ``fault_plan.kind: recovery``),
    only ``fault_plan.precompute`` naming the failing joint: the worker precomputes a
    recovery for the joint at rest (``fault_plan.precompute``: 1/1 ready); the elbow (or the
    wrist pitch) then fails at q₀ (where the QP alone ends 12.8 cm, or 29.9 cm, away
    offline) and the controller tracks the precomputed plan at once and the re-plans after
    it. 3 s after the failure, by the
    joint states' stamps, the hand measured with this test's own model is within 1 cm of
    the point held at the failure; the failed joint's effort is exactly 0, every effort
    inside the URDF's limits, and the diagnostics report the recovery with e* = 0.00 cm and
    re-plans taken. With ``task.space:=pose`` (the start pose held before the failure) the
    same: after the failure the core and the worker's rollouts run the position task."""
    node, executor = ros
    fail = node.create_client(SetBool, f'/arm_emulator/fail/{joint}')
    # The defaults (dynamics_qp, the recovery), the failing joint alone planned ahead.
    args = ('-p', f"fault_plan.precompute:=['{joint}']", '-p', f'task.space:={space}')
    procs = [
        start_node(
            'uosc_ros.nodes.emulator_node',
            log=tmp_path / 'emulator.log',
            env_extra={TRACE_DIR_ENV: str(tmp_path / 'trace')},
        ),
        start_node('uosc_ros.nodes.controller_node', *args, log=tmp_path / 'ctl.log'),
    ]
    elbow = COMAN_JOINTS.index(joint)  # the failed joint
    try:

        def ready() -> bool:
            return bool(node.loop) and node.loop[-1].get('fault_reactions_ready') == '1/1'

        assert spin_until(executor, ready, 300.0), (
            node.loop[-1:],
            (tmp_path / 'ctl.log').read_text(),
        )
        assert fail.wait_for_service(timeout_sec=10.0)
        t_request = time.monotonic()
        t_request_wall = time.time()  # the emulator trace's publication clock
        future = fail.call_async(SetBool.Request(data=True))
        # (30 s: once, on the loaded machine, the emulator took longer than 10 s to answer)
        assert spin_until(executor, future.done, 30.0)
        assert future.result() is not None and future.result().success

        def failed_for(seconds: float) -> bool:
            zero = [row[0] for row in node.js if row[1] >= t_request and row[4][elbow] == 0.0]
            return bool(zero) and node.js[-1][0] - zero[0] > seconds * 1e9

        assert spin_until(executor, lambda: failed_for(3.2), 60.0), 'no 3 s after the failure'
        spin_until(executor, lambda: False, 1.0)  # one more diagnostics period
    finally:
        for proc in procs:
            stop_node(proc)
    model = RobotModel(urdf_path(), 'RBall', list(COMAN_JOINTS))
    window = _failure_window(tmp_path / 'trace', elbow, 3.0, t_request_wall)
    assert all(row[4][elbow] == 0.0 for row in window.after)
    assert all(np.all(np.abs(row[4]) <= model.limits.effort) for row in window.controlled)
    err = window.hand_error(model)
    recovery = [d for d in node.loop if d.get('fault_reaction') == 'recovery']
    print('error [cm] every 0.1 s:', np.round(100 * err[::100], 2))
    rms = 100 * np.sqrt(np.mean(err**2))
    print(f'realtime fail-{joint} ({space}) with the recovery: RMS {rms:.2f} cm, peak '
          f'{100 * err.max():.2f} cm, final {100 * err[-1]:.2f} cm, '
          f'diagnostics {recovery[-1] if recovery else node.loop[-1:]}')  # fmt: skip
    assert recovery and recovery[-1]['recoverable'] == 'e* = 0.00 cm'
    assert int(recovery[-1]['recovery_replans_taken']) > 0
    assert err[-1] < 0.01


# Three of the nine live cases (elbow, wrist pitch, shoulder pitch × q₀ and two
# other postures), one joint per posture: benchmarks/live_failures.py's postures.
DEFAULT_CASES = (
    ('q0', (0.56, -0.2, 0.0, -1.0, 0.0, 0.0, 0.0), 'RElbj'),
    ('raised', (0.88, -0.8, -0.5, -1.5, 0.0, 0.0, 0.0), 'RWrj1'),
    ('wrist', (0.55, -0.6, -0.4, -1.0, -0.8, 0.5, 0.0), 'RShSag'),
)


@dataclass(frozen=True)
class LiveOutcome:
    """One live failure under the defaults, as this test measured it (lengths in m)."""

    case: str
    rms: float  # hand distance from where it was at the failure, over 3 s of stamps
    final: float
    false_latches: list[str]  # joints on ~/detected_fault_mask that never failed
    reaction: str  # the controller's fault_reaction at the end (diagnostics)

    @property
    def lost(self) -> bool:
        return bool(self.false_latches) or self.rms > 0.02 or self.final > 0.01


def _run_default_case(
    ros: tuple[Recorder, SingleThreadedExecutor],
    runs: Path,
    case: str,
    posture: tuple[float, ...],
    joint: str,
) -> tuple[LiveOutcome, list[State]]:
    """Both nodes realtime, the controller with no parameter at all; ``joint`` fails
    through the emulator's service once every reaction is ready; the 3 s of states after
    (logs and traces in ``runs / case``)."""
    node, executor = ros
    run_dir = runs / case
    run_dir.mkdir()
    latched: set[int] = set()
    sub = node.create_subscription(
        Float64MultiArray,
        '/uosc_controller/detected_fault_mask',
        lambda m: latched.update(i for i, x in enumerate(m.data) if x),
        fault_mask_qos(),
    )
    fail = node.create_client(SetBool, f'/arm_emulator/fail/{joint}')
    k = COMAN_JOINTS.index(joint)
    spin_until(executor, lambda: False, 1.0)  # the last run's messages still queued
    node.js.clear()
    node.loop.clear()
    procs = [
        start_node(
            'uosc_ros.nodes.emulator_node',
            '-p',
            f'initial_q:={list(posture)}',
            log=run_dir / 'emulator.log',
            # Every state from the start: the 420 s readiness guard and the run (the trace's
            # default, 200 s, was full once after 211 s of readiness on the loaded machine).
            env_extra={TRACE_DIR_ENV: str(run_dir / 'trace'), TRACE_ROWS_ENV: '480000'},
        ),
        start_node('uosc_ros.nodes.controller_node', log=run_dir / 'ctl.log'),
    ]
    try:

        def ready() -> bool:  # every joint's reaction computed at this rest posture
            done = [
                d['fault_reactions_ready'].partition('/')[::2]
                for d in node.loop
                if d.get('fault_reactions_ready')
            ]  # fmt: skip
            # Not ready first (a ready count from an earlier run's controller is none of
            # this one's: its first reaction takes tens of seconds), then all of them.
            return len(done) > 1 and done[0][0] != done[0][1] and done[-1][0] == done[-1][1]

        t_wait = time.monotonic()
        assert spin_until(executor, ready, 420.0), (
            node.loop[-1:],
            (run_dir / 'ctl.log').read_text(),
        )
        print(f'{joint}: {node.loop[-1]["fault_reactions_ready"]} reactions ready after '
              f'{time.monotonic() - t_wait:.0f} s')  # fmt: skip
        spin_until(executor, lambda: False, 1.5)  # settled at rest, as the live runs
        assert fail.wait_for_service(timeout_sec=30.0)
        t_request = time.time()  # the emulator trace's publication clock
        future = fail.call_async(SetBool.Request(data=True))
        assert spin_until(executor, future.done, 30.0)
        assert future.result() is not None and future.result().success

        def failed_for(seconds: float) -> bool:
            zero = [row[0] for row in node.js if row[4][k] == 0.0 and np.any(row[4] != 0.0)]
            return bool(zero) and node.js[-1][0] - zero[0] > seconds * 1e9

        assert spin_until(executor, lambda: failed_for(3.2), 60.0), 'no 3 s after the failure'
        spin_until(executor, lambda: False, 1.2)  # one more diagnostics period
    finally:
        for proc in procs:
            stop_node(proc)
        node.destroy_subscription(sub)
        node.destroy_client(fail)
    window = _failure_window(run_dir / 'trace', k, 3.0, t_request)
    err = window.hand_error(RobotModel(urdf_path(), 'RBall', list(COMAN_JOINTS)))
    outcome = LiveOutcome(
        case=case,
        rms=float(np.sqrt(np.mean(err**2))),
        final=float(err[-1]),
        false_latches=[COMAN_JOINTS[i] for i in sorted(latched) if i != k],
        reaction=node.loop[-1].get('fault_reaction', '') if node.loop else '',
    )
    return outcome, window.after


@pytest.mark.timeout(1800)
def test_realtime_defaults_lose_none_of_three_live_failures(
    ros: tuple[Recorder, SingleThreadedExecutor], tmp_path: Path
) -> None:
    """Realtime, both nodes, the controller with no parameter (``ros2 run uosc_ros
    controller``: ``dynamics_qp``, the recovery ranked against the QP alone, every joint
    planned ahead at rest, ``fault_source: both``). Three of the issue's nine live cases run
    in turn, each on fresh nodes started at its posture: the elbow at q₀, the wrist pitch
    raised, the shoulder pitch at the wrist posture; each joint fails through the emulator's
    service once all 7 reactions are ready. No rerun: any loss fails the test. A loss is a
    false latch (a joint on ``~/detected_fault_mask`` that did not fail), a hand RMS over
    2 cm or a final distance over 1 cm (e* = 0 for these cases, so e* + 1 cm) from where it
    was at the failure over the 3 s of the emulator's stamps after it (every state, from its
    trace; this test's own model); the failed joint's effort is exactly 0 throughout and
    every effort inside the URDF's limits."""
    outcomes: list[LiveOutcome] = []
    limits = RobotModel(urdf_path(), 'RBall', list(COMAN_JOINTS)).limits.effort
    for name, posture, joint in DEFAULT_CASES:
        outcome, after = _run_default_case(ros, tmp_path, f'{name}-{joint}', posture, joint)
        k = COMAN_JOINTS.index(joint)
        assert all(row[4][k] == 0.0 for row in after), f'{outcome.case}: effort on {joint}'
        assert all(np.all(np.abs(row[4]) <= limits) for row in after), outcome.case
        print(f'{outcome.case}: hand RMS {100 * outcome.rms:.2f} cm, final '
              f'{100 * outcome.final:.2f} cm, false latches {outcome.false_latches or "none"}, '
              f'reaction {outcome.reaction!r}')  # fmt: skip
        outcomes.append(outcome)
    lost = [o for o in outcomes if o.lost]
    assert not lost, lost
