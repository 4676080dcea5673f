"""Tests of the ROS-free supervision layer (uosc_ros.supervision).

Independent references: Pinocchio's ABA (``model.forward_dynamics``) and gravity for the
predicted acceleration and the safe torque, a second ``ControllerCore`` for the control law.
"""

from __future__ import annotations

import dataclasses
import time
from types import SimpleNamespace
from typing import Any

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from uosc_ros.config import COMAN_JOINTS, SupervisorConfig, load_controller_config
from uosc_ros.core.controller import ControllerCore
from uosc_ros.errors import ConfigError
from uosc_ros.safe import SAFE_DAMPING
from uosc_ros.supervision import ramp as ramp_module
from uosc_ros.supervision import supervisor as supervisor_module
from uosc_ros.supervision.supervisor import ControllerSupervisor
from uosc_ros.trajectory import TriangleTrajectory
from uosc_ros.types import SolveStatus, TaskTarget, TickStatus

Q0 = np.array([0.56, -0.2, 0.0, -1.0, 0.0, 0.0, 0.0])  # recoverable start (paper-notes)
V0 = np.array([0.1, -0.2, 0.05, 0.3, -0.1, 0.2, 0.0])
DT = 1e-3
JOINTS = list(COMAN_JOINTS)
TOL = 1e-9  # [N·m] round-off allowance on the ramp bound
DEFAULTS = SupervisorConfig()
RAMP_STEP = DEFAULTS.torque_rate_limit * DEFAULTS.tick_period  # [N·m] per tick


class FakeClock:
    """A settable monotonic clock [s]."""

    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def make(**settings_: Any) -> ControllerSupervisor:
    core = ControllerCore(load_controller_config(mode='osc'))
    return ControllerSupervisor(core, SupervisorConfig(**settings_), clock=FakeClock())


def settle(sup: ControllerSupervisor, q: np.ndarray = Q0, v: np.ndarray = V0, n: int = 200):
    """Feed n identical good states at 1 ms stamps (finishes the start-up ramp)."""
    cmd = None
    for i in range(n):
        cmd = sup.on_joint_state(JOINTS, q, v, i * DT)
    assert cmd is not None
    return cmd


def check_command(sup: ControllerSupervisor, tau: np.ndarray) -> None:
    lower, upper = sup.core.torque_lower, sup.core.torque_upper
    assert tau.shape == (7,)
    assert np.all(np.isfinite(tau))
    assert np.all(tau >= lower) and np.all(tau <= upper)
    assert np.all(tau[sup.core.actuation.unactuated] == 0.0)


@pytest.fixture(scope='module')
def pin_model() -> ControllerCore:
    return ControllerCore(load_controller_config(mode='osc'))


def test_command_is_the_control_law_after_the_start_ramp(pin_model: ControllerCore) -> None:
    """After the start-up ramp the command equals eq. 16 of an independent core, and the
    published prediction equals J·ABA(q, q̇, τ) + J̇q̇ to 1e-9 relative."""
    sup = make()
    cmd = settle(sup)
    assert not cmd.ramping and cmd.safe_reason == '' and cmd.status == 'ok'
    ref_core = ControllerCore(load_controller_config(mode='osc'))
    x0 = ref_core.model.ee_position(Q0)
    out = ref_core.step(Q0, V0, TaskTarget(x0))
    np.testing.assert_allclose(cmd.tau, out.tau, rtol=1e-12, atol=1e-12)
    model = pin_model.model
    qdd = model.forward_dynamics(Q0, V0, cmd.tau)
    state = model.new_state()
    model.update(state, Q0, V0)
    xdd = state.J @ qdd + state.jdot_qdot
    assert cmd.x_dd_predicted is not None
    np.testing.assert_allclose(cmd.x_dd_predicted, xdd, rtol=1e-9, atol=1e-9 * np.abs(xdd).max())
    assert cmd.stamp == pytest.approx(199 * DT)


def test_start_up_ramp_respects_the_rate_limit() -> None:
    """From zero torque, consecutive commands differ by at most torque_rate_limit ·
    tick_period (1 N·m by default) until they reach the control law, which takes more than
    one tick."""
    sup = make()
    last = np.zeros(7)
    ramp_ticks = 0
    for i in range(200):
        cmd = sup.on_joint_state(JOINTS, Q0, V0, i * DT)
        assert cmd is not None
        assert np.max(np.abs(cmd.tau - last)) <= RAMP_STEP + TOL
        ramp_ticks += cmd.ramping
        last = cmd.tau
    assert ramp_ticks > 1
    assert not cmd.ramping


def test_the_same_state_again_holds_the_ramp_where_it_is() -> None:
    """A state re-published with its stamp (a lockstep driver whose first command was lost
    to discovery) gets the last command again, not one more ramp step: over the stamps
    0, 0, 0, 1 ms, 2 ms the start-up ramp's largest entry is 1, 1, 1, 2, 3 steps (the arm
    applies the first command it receives, so it must be one step from 0 N·m)."""
    sup = make()
    largest = []
    for stamp in (0.0, 0.0, 0.0, DT, 2 * DT):
        cmd = sup.on_joint_state(JOINTS, Q0, V0, stamp)
        assert cmd is not None and cmd.ramping
        check_command(sup, cmd.tau)
        largest.append(float(np.abs(cmd.tau).max()))
    np.testing.assert_allclose(largest, np.array([1, 1, 1, 2, 3]) * RAMP_STEP, rtol=1e-12)


def test_the_same_state_again_outside_a_transition_gets_the_law() -> None:
    """Between transitions the same state again is answered like any state: a fault mask
    that arrives between two copies of one state (a stalled controller answering the
    re-published state on each mask) gets the law on the new mask at once, the failed joint
    at exactly 0, equal to the answer to that state stamped a tick later."""
    again, later = make(), make()
    for sup in (again, later):
        assert not settle(sup).ramping
    mask = np.zeros(7)
    mask[5] = 1.0
    answers = []
    for sup, stamp in ((again, 199 * DT), (later, 200 * DT)):
        assert sup.on_fault_mask(mask)
        cmd = sup.on_joint_state(JOINTS, Q0, V0, stamp)
        assert cmd is not None
        check_command(sup, cmd.tau)
        answers.append(cmd.tau)
    assert answers[0][5] == 0.0
    assert np.abs(answers[0] - settle(make()).tau).max() > 10 * RAMP_STEP  # a new law
    np.testing.assert_array_equal(answers[0], answers[1])


def test_names_are_mapped_not_ordered() -> None:
    """Joints in another order, plus extra joints, give the same command, also after a
    message in the controller's order (whose names the parser then compares first)."""
    a, b = make(), make()
    order = [3, 0, 6, 1, 5, 2, 4]
    names = ['head'] + [JOINTS[i] for i in order] + ['torso']
    q = np.concatenate([[9.0], Q0[order], [np.nan]])  # NaN on an uncontrolled joint is fine
    v = np.concatenate([[1.0], V0[order], [2.0]])
    for i in range(50):
        ca = a.on_joint_state(JOINTS, Q0, V0, i * DT)
        cb = b.on_joint_state(JOINTS if i == 0 else names, Q0 if i == 0 else q,
                              V0 if i == 0 else v, i * DT)  # fmt: skip
        assert ca is not None and cb is not None
        np.testing.assert_array_equal(ca.tau, cb.tau)


BAD_MESSAGES = [
    ('unknown_joints', ['a', 'b'], [0.0, 0.0], [0.0, 0.0]),
    ('missing_joints', JOINTS[:6], Q0[:6], V0[:6]),
    ('duplicate_names', JOINTS + ['RShSag'], np.r_[Q0, 0.0], np.r_[V0, 0.0]),
    ('position_length', JOINTS, Q0[:6], V0),
    ('velocity_length', JOINTS, Q0, V0[:5]),
    ('velocity_length', JOINTS, Q0, []),
    ('non_finite', JOINTS, np.r_[Q0[:6], np.nan], V0),
    ('non_finite', JOINTS, Q0, np.r_[np.inf, V0[1:]]),
    ('malformed_names', [1, 2, 3, 4, 5, 6, 7], Q0, V0),
    ('position_length', JOINTS, [[0.0] * 7], V0),
    ('malformed', JOINTS, ['a'] * 7, V0),
]


@pytest.mark.parametrize(('reason', 'names', 'q', 'v'), BAD_MESSAGES)
def test_bad_joint_state_is_rejected_with_its_reason(reason, names, q, v) -> None:
    """Each malformed message gives no command, is counted under its own reason, and the
    last good state is kept (the next good message continues the ramp from it)."""
    sup = make()
    settle(sup, n=5)
    q_before = sup.core.state.q.copy()
    tau_before = sup.last_tau
    assert sup.on_joint_state(names, q, v, 1.0) is None
    assert sup.rejected == {reason: 1}
    assert sup.last_rejection == reason
    np.testing.assert_array_equal(sup.core.state.q, q_before)
    np.testing.assert_array_equal(sup.last_tau, tau_before)
    assert sup.safe_reason == ''  # one bad message is not yet stale


def test_stamps_must_not_go_backwards() -> None:
    """An older stamp or a non-finite one is rejected; an equal stamp (a re-published
    state) is answered."""
    sup = make()
    assert sup.on_joint_state(JOINTS, Q0, V0, 1.0) is not None
    assert sup.on_joint_state(JOINTS, Q0, V0, 0.999) is None
    assert sup.on_joint_state(JOINTS, Q0, V0, float('nan')) is None
    assert sup.on_joint_state(JOINTS, Q0, V0, 1.0) is not None
    assert sup.rejected == {'stamp_backwards': 1, 'bad_stamp': 1}


def test_restarted_source_with_an_earlier_clock_is_accepted_once_stale() -> None:
    """A driver that falls silent past the staleness limit and comes back with an earlier
    clock that moves forward (a restarted lockstep emulator starts at t = 0) is a new time
    base: its second increasing stamp is accepted and control resumes. Before the limit, or
    with a repeated old stamp, the message is rejected as going backwards."""
    sup = make()
    assert sup.on_joint_state(JOINTS, Q0, V0, 5.0) is not None
    for _ in range(5):
        sup.tick_missed()
    assert sup.on_joint_state(JOINTS, Q0, V0, 0.001) is None
    assert sup.rejected == {'stamp_backwards': 1}
    for _ in range(30):
        sup.tick_missed()
    assert sup.safe_reason == 'bad_input:stamp_backwards'
    assert sup.on_joint_state(JOINTS, Q0, V0, 0.001) is None  # a repeated old stamp
    assert sup.on_joint_state(JOINTS, Q0, V0, 0.001) is None  # ... again: still no new base
    cmd = sup.on_joint_state(JOINTS, Q0, V0, 0.002)  # ... that moves on: a new base
    assert cmd is not None and sup.safe_reason == ''
    assert sup.on_joint_state(JOINTS, Q0, V0, 0.0005) is None  # the new base holds


def test_staleness_enters_safe_mode_and_good_data_leave_it() -> None:
    """stale_ticks − 1 missed ticks keep control; the next gives the safe command (gravity of
    the last state from Pinocchio, zero on failed joints, ramped); a good state resumes
    control."""
    sup = make()
    settle(sup)
    sup.on_fault_mask([1.0, 0, 0, 0, 0, 0, 0])
    cmd = sup.on_joint_state(JOINTS, Q0, V0, 0.2)
    assert cmd is not None and cmd.tau[0] == 0.0
    for _ in range(DEFAULTS.stale_ticks - 1):
        assert sup.tick_missed() is None
    assert sup.safe_reason == ''
    last = cmd.tau
    model = sup.core.model.model
    g = pin.computeGeneralizedGravity(model, model.createData(), Q0)
    g_safe = np.clip(g, sup.core.torque_lower, sup.core.torque_upper)
    g_safe[0] = 0.0
    for _ in range(200):
        safe = sup.tick_missed()
        assert safe is not None and safe.safe_reason == 'stale' and safe.output is None
        check_command(sup, safe.tau)
        assert np.max(np.abs(safe.tau - last)) <= RAMP_STEP + TOL
        last = safe.tau
    np.testing.assert_allclose(last, g_safe, rtol=1e-12, atol=1e-12)
    back = sup.on_joint_state(JOINTS, Q0, V0, 0.3)
    assert back is not None and back.safe_reason == '' and back.ramping
    assert np.max(np.abs(back.tau - last)) <= RAMP_STEP + TOL


def test_bad_input_is_reported_as_such_and_clears_by_itself() -> None:
    """A stream of rejected messages leads to safe mode 'bad_input:<reason>' after the
    staleness limit; the first good message ends it without a reset."""
    sup = make(stale_ticks=5)
    settle(sup, n=5)
    bad = np.r_[np.nan, Q0[1:]]
    for _ in range(5):
        assert sup.on_joint_state(JOINTS, bad, V0, 1.0) is None
        cmd = sup.tick_missed()
    assert cmd is not None and cmd.safe_reason == 'bad_input:non_finite'
    good = sup.on_joint_state(JOINTS, Q0, V0, 1.0)
    assert good is not None and good.safe_reason == ''


def test_poll_counts_wall_clock_ticks() -> None:
    """poll() turns elapsed wall-clock time into missed ticks: half a tick short of
    stale_ticks · tick_period (19.5 ms by default) is fine, half a tick past it stale."""
    sup = make()
    clock = sup.clock
    assert isinstance(clock, FakeClock)
    settle(sup, n=3)
    t0 = clock.t
    limit = DEFAULTS.stale_ticks * DEFAULTS.tick_period
    clock.t = t0 + limit - 0.5 * DEFAULTS.tick_period
    assert sup.poll() is None
    clock.t = t0 + limit + 0.5 * DEFAULTS.tick_period
    cmd = sup.poll()
    assert cmd is not None and cmd.safe_reason == 'stale'
    clock.t = t0 + limit + 10.5 * DEFAULTS.tick_period  # later polls keep publishing it
    assert sup.poll() is not None


@pytest.mark.parametrize('reading', [np.nan, np.inf, -np.inf])
def test_poll_with_a_broken_clock_is_stale(reading: float) -> None:
    """A clock reading that is not a finite number gives the safe command, never raises."""
    sup = make()
    settle(sup, n=3)
    cmd = sup.poll(now=reading)
    assert cmd is not None and cmd.safe_reason == 'stale'
    assert np.all(np.isfinite(cmd.tau))
    assert sup.poll(now=reading) is not None  # and stays so


def test_core_exception_latches_until_reset(monkeypatch: pytest.MonkeyPatch) -> None:
    """An exception inside the core is answered with the safe command (gravity + damping of
    the fresh state) and latches: good data do not clear it, reset() does."""
    sup = make()
    settle(sup)
    real_step = sup.core.step

    def broken(*args: Any, **kwargs: Any) -> Any:
        raise RuntimeError('boom')

    monkeypatch.setattr(sup.core, 'step', broken)
    cmd = sup.on_joint_state(JOINTS, Q0, V0, 1.0)
    assert cmd is not None and cmd.safe_reason.startswith('latched:exception:RuntimeError')
    check_command(sup, cmd.tau)
    monkeypatch.setattr(sup.core, 'step', real_step)
    last = cmd.tau
    for i in range(300):
        cmd = sup.on_joint_state(JOINTS, Q0, V0, 1.0 + i * DT)
        assert cmd is not None and cmd.safe_reason.startswith('latched:')
        assert np.max(np.abs(cmd.tau - last)) <= RAMP_STEP + TOL
        last = cmd.tau
    model = sup.core.model
    state = model.new_state()
    model.update(state, Q0, V0)
    expected = state.g - np.diag(state.A) * SAFE_DAMPING * V0
    np.testing.assert_allclose(
        cmd.tau, np.clip(expected, -model.limits.effort, model.limits.effort)
    )
    assert sup.reset() is True
    cmd = sup.on_joint_state(JOINTS, Q0, V0, 2.0)
    assert cmd is not None and cmd.safe_reason == '' and cmd.ramping
    assert sup.reset() is False


def test_persistent_qp_failure_latches(monkeypatch: pytest.MonkeyPatch) -> None:
    """qp_fail_ticks − 1 consecutive QP fallbacks keep control; the next one latches."""
    sup = make(qp_fail_ticks=5)
    settle(sup, n=3)
    real_step = sup.core.step

    def failing(*args: Any, **kwargs: Any) -> Any:
        out = real_step(*args, **kwargs)
        out.status = TickStatus.SOLVER_FALLBACK
        out.solution = dataclasses.replace(
            out.solution, status=SolveStatus.FALLBACK, detail='max_iter'
        )
        return out

    monkeypatch.setattr(sup.core, 'step', failing)
    for i in range(4):
        cmd = sup.on_joint_state(JOINTS, Q0, V0, 1.0 + i * DT)
        assert cmd is not None and cmd.safe_reason == '' and cmd.status.startswith('qp_')
    cmd = sup.on_joint_state(JOINTS, Q0, V0, 1.1)
    assert cmd is not None and cmd.safe_reason.startswith('latched:qp_failure')


def test_fault_mask_validation_and_next_tick_effect() -> None:
    """Wrong length or non-0/1 values are rejected and the mask kept; a valid change makes
    the very next command exactly zero on the failed joint; a fully failed arm drops the
    task with a status and a zero command."""
    sup = make()
    settle(sup)
    assert not sup.on_fault_mask([1.0, 0.0])
    assert not sup.on_fault_mask([0.5, 0, 0, 0, 0, 0, 0])
    assert not sup.on_fault_mask([np.nan] * 7)
    assert not sup.on_fault_mask('abc')
    assert sup.rejected == {'fault_mask_length': 1, 'fault_mask_values': 3}
    np.testing.assert_array_equal(sup.fault_mask, np.zeros(7))
    assert sup.on_fault_mask([0, 0, 0, 1, 0, 0, 0])
    cmd = sup.on_joint_state(JOINTS, Q0, V0, 1.0)
    assert cmd is not None and cmd.tau[3] == 0.0 and np.all(cmd.tau[[0, 1, 2]] != 0.0)
    assert sup.on_fault_mask(np.ones(7))
    cmd = sup.on_joint_state(JOINTS, Q0, V0, 1.001)
    assert cmd is not None and cmd.status == 'task_dropped'
    np.testing.assert_array_equal(cmd.tau, np.zeros(7))


def test_a_joint_failing_during_a_ramp_gets_exactly_zero() -> None:
    """A joint that fails while the start-up ramp is still moving every torque towards the
    law gets exactly 0 N·m from the very next command: the ramp does not bring its torque
    down a rate-limit step at a time (the other joints keep ramping). Breaking the ramp's
    zero on un-actuated joints: the failed joint gets its last torque minus one step."""
    sup = make()
    for i in range(4):
        cmd = sup.on_joint_state(JOINTS, Q0, V0, i * DT)
        assert cmd is not None and cmd.ramping
    assert abs(cmd.tau[3]) > RAMP_STEP  # so a ramp to 0 would take more than one tick
    assert sup.on_fault_mask([0, 0, 0, 1, 0, 0, 0])
    cmd = sup.on_joint_state(JOINTS, Q0, V0, 4 * DT)
    assert cmd is not None and cmd.ramping
    assert cmd.tau[3] == 0.0
    check_command(sup, cmd.tau)


def test_targets_regulation_and_triangle() -> None:
    """set_target changes x_des; an invalid target is rejected; start_triangle follows the
    Fig. 5 triangle from the hold point, sampled at the joint-state stamps."""
    sup = make()
    settle(sup, n=3)
    ref = sup.reference
    hold = ref.hold_point
    assert hold is not None
    assert not ref.set_target([0.1, np.nan, 0.0]) and not ref.set_target([1.0, 2.0])
    goal = hold + [0.0, 0.01, 0.0]
    assert ref.set_target(goal)
    cmd = sup.on_joint_state(JOINTS, Q0, V0, 0.01)
    assert cmd is not None and cmd.output is not None
    np.testing.assert_array_equal(cmd.output.x_des, goal)
    assert ref.start_triangle(1.0)
    reference = TriangleTrajectory(goal, t_start=1.0)
    for t in (0.5, 1.7, 2.9, 3.9, 4.5):
        cmd = sup.on_joint_state(JOINTS, Q0, V0, t)
        assert cmd is not None and cmd.output is not None
        np.testing.assert_allclose(cmd.output.x_des, reference.sample(t).x, atol=1e-15)


class FakePerfCounter:
    """Stands in for ``time.perf_counter`` in the supervisor module: the k-th tick's two
    calls (start, end) are ``durations[k]`` apart, so its compute time is known."""

    def __init__(self, durations: np.ndarray) -> None:
        self.durations = durations
        self.calls = 0

    def __call__(self) -> float:
        tick, end = divmod(self.calls, 2)
        self.calls += 1
        return 10.0 * tick + (float(self.durations[tick]) if end else 0.0)


def test_mode_switch_ramps_and_statistics(monkeypatch: pytest.MonkeyPatch) -> None:
    """Switching to gravity mode starts a ramp; statistics count ticks and rejections, the
    rate is the one of the (fake) wall clock, and the compute-time percentiles are those of
    the tick durations the supervisor measured (a fake perf_counter gives known ones, so
    no wall-clock figure is judged here)."""
    n = 301
    durations = 1e-4 * (1.0 + np.arange(n) % 17)  # [s]
    perf = FakePerfCounter(durations)
    monkeypatch.setattr(
        supervisor_module, 'time', SimpleNamespace(perf_counter=perf, monotonic=time.monotonic)
    )
    sup = make()
    clock = sup.clock
    assert isinstance(clock, FakeClock)
    for i in range(n - 1):
        clock.t += 0.002
        sup.on_joint_state(JOINTS, Q0, V0, i * DT)
    sup.set_mode('gravity')
    clock.t += 0.002
    cmd = sup.on_joint_state(JOINTS, Q0, V0, 1.0)
    assert cmd is not None and cmd.ramping and sup.mode == 'gravity'
    sup.on_joint_state(['x'], [0.0], [0.0], 2.0)  # rejected: not timed, not counted
    assert perf.calls == 2 * n
    stats = sup.statistics()
    assert stats.ticks == n
    assert stats.rejected == {'unknown_joints': 1}
    p50, p99 = np.percentile(durations, [50.0, 99.0])
    assert stats.compute_p50 == pytest.approx(p50, rel=1e-12)
    assert stats.compute_p99 == pytest.approx(p99, rel=1e-12)
    assert stats.compute_max == pytest.approx(durations.max(), rel=1e-12)
    assert stats.rate == pytest.approx(500.0, rel=1e-9)


def test_unknown_mode_is_refused_and_the_law_kept() -> None:
    """set_mode with an unknown name raises ConfigError and changes nothing: the mode, the
    finished start-up ramp, and the command (still eq. 16 of an independent core); a solver
    the QPs cannot build fails when the core is built, not at the switch."""
    sup = make()
    settle(sup)
    with pytest.raises(ConfigError):
        sup.set_mode('nope')
    assert sup.mode == 'osc'
    cmd = sup.on_joint_state(JOINTS, Q0, V0, 1.0)
    assert cmd is not None and not cmd.ramping and cmd.safe_reason == ''
    ref_core = ControllerCore(load_controller_config(mode='osc'))
    out = ref_core.step(Q0, V0, TaskTarget(ref_core.model.ee_position(Q0)))
    np.testing.assert_allclose(cmd.tau, out.tau, rtol=1e-12, atol=1e-12)
    for part in ('task_qp', 'dynamics_qp'):
        with pytest.raises(ConfigError):
            ControllerCore(load_controller_config(**{part: {'solver': 'no_such_solver'}}))


def test_ramped_command_has_the_prediction_of_the_ramped_torque(
    pin_model: ControllerCore,
) -> None:
    """During the start-up ramp the command differs from the control law's torque, and its
    published prediction is that of the torque actually sent: J·ABA(q, q̇, τ_cmd) + J̇q̇ to
    1e-9, not the law's. (Without the J A⁻¹ΔΓ correction the prediction would be the
    law's, off by metres per second squared.)"""
    sup = make()
    model = pin_model.model
    state = model.new_state()
    model.update(state, Q0, V0)
    corrected = 0
    for i in range(5):
        cmd = sup.on_joint_state(JOINTS, Q0, V0, i * DT)
        assert cmd is not None and cmd.ramping and cmd.output is not None
        assert cmd.x_dd_predicted is not None
        xdd = state.J @ model.forward_dynamics(Q0, V0, cmd.tau) + state.jdot_qdot
        np.testing.assert_allclose(cmd.x_dd_predicted, xdd, rtol=0, atol=1e-9 * np.abs(xdd).max())
        law = cmd.output.decomposition.x_dd_predicted
        corrected += bool(np.linalg.norm(law - xdd) > 1e-3)
    assert corrected == 5  # the ramp did change the torque, and so the prediction


def test_non_finite_torque_latches_until_reset(pin_model: ControllerCore) -> None:
    """A finite but absurd velocity (1e160 rad/s passes the input checks) overflows eq. 16
    to a non-finite torque: that tick's command is finite and within limits, and safe mode
    latches ('latched:non_finite_torque'); later good states get the safe torque of their
    own state (gravity − A_ii·SAFE_DAMPING·q̇_i, Pinocchio's), with the prediction
    J·ABA(q, q̇, τ) + J̇q̇ of that torque, until reset() resumes control. (Without the latch
    the next good state would be answered by the control law.)"""
    sup = make()
    settle(sup)
    huge = np.full(7, 1e160)
    cmd = sup.on_joint_state(JOINTS, Q0, huge, 1.0)
    assert cmd is not None and cmd.safe_reason == 'latched:non_finite_torque'
    check_command(sup, cmd.tau)
    model = pin_model.model
    state = model.new_state()
    model.update(state, Q0, V0)
    effort = model.limits.effort
    expected = np.clip(state.g - np.diag(state.A) * SAFE_DAMPING * V0, -effort, effort)
    for i in range(300):
        cmd = sup.on_joint_state(JOINTS, Q0, V0, 1.0 + (i + 1) * DT)
        assert cmd is not None and cmd.safe_reason == 'latched:non_finite_torque'
        assert cmd.output is None and cmd.status == 'safe'
        check_command(sup, cmd.tau)
    assert not cmd.ramping
    np.testing.assert_allclose(cmd.tau, expected, rtol=1e-12, atol=1e-12)
    assert cmd.x_dd_predicted is not None
    xdd = state.J @ model.forward_dynamics(Q0, V0, cmd.tau) + state.jdot_qdot
    np.testing.assert_allclose(cmd.x_dd_predicted, xdd, rtol=0, atol=1e-9 * np.abs(xdd).max())
    assert sup.reset() is True
    cmd = sup.on_joint_state(JOINTS, Q0, V0, 2.0)
    assert cmd is not None and cmd.safe_reason == '' and cmd.status == 'ok'


def test_exception_while_stale_latches_the_safe_command() -> None:
    """An exception inside tick_missed (here a NaN tick count from a broken timer) is
    answered, not raised: a safe command ramped from the last command towards the safe
    torque, and a latched 'exception:ValueError' that good states do not clear (they get
    gravity − A_ii·SAFE_DAMPING·q̇_i of their state). (Without its handler the ValueError
    would reach the node's timer.)"""
    sup = make()
    settle(sup)
    last = sup.last_tau
    cmd = sup.tick_missed(float('nan'))  # type: ignore[arg-type]
    assert cmd is not None and cmd.safe_reason.startswith('latched:exception:ValueError')
    assert cmd.output is None and cmd.status == 'safe'
    check_command(sup, cmd.tau)
    assert np.max(np.abs(cmd.tau - last)) <= RAMP_STEP + TOL
    assert not np.array_equal(cmd.tau, last)  # moving towards the safe torque
    for i in range(300):
        cmd = sup.on_joint_state(JOINTS, Q0, V0, 1.0 + i * DT)
        assert cmd is not None and cmd.safe_reason.startswith('latched:exception:ValueError')
    model = sup.core.model
    state = model.new_state()
    model.update(state, Q0, V0)
    effort = model.limits.effort
    expected = np.clip(state.g - np.diag(state.A) * SAFE_DAMPING * V0, -effort, effort)
    np.testing.assert_allclose(cmd.tau, expected, rtol=1e-12, atol=1e-12)


def test_safe_fallback_survives_its_own_failures(monkeypatch: pytest.MonkeyPatch) -> None:
    """When even the fallback's parts raise, the answer is still a finite command: with the
    safe torque failing (a narrow monkeypatch: no real state makes it raise) the command
    ramps from the last one towards 0 N·m; with the ramp kernel failing too, it is exactly
    0 N·m and the ramp restarts from 0. No exception leaves on_joint_state. (Without the
    inner handlers the second exception would propagate to the node.)"""
    sup = make()
    settle(sup)
    last = sup.last_tau
    assert np.max(np.abs(last)) > 2 * RAMP_STEP

    def boom(*args: Any, **kwargs: Any) -> Any:
        raise RuntimeError('boom')

    monkeypatch.setattr(sup.core, 'step', boom)
    monkeypatch.setattr(sup.core, 'safe_torque', boom)
    cmd = sup.on_joint_state(JOINTS, Q0, V0, 1.0)
    assert cmd is not None and cmd.safe_reason.startswith('latched:exception:RuntimeError')
    check_command(sup, cmd.tau)
    # One ramp step from ``last`` towards zero on every joint.
    expected = last - np.clip(last, -RAMP_STEP, RAMP_STEP)
    np.testing.assert_allclose(cmd.tau, expected, rtol=0, atol=1e-12)
    monkeypatch.setattr(ramp_module, 'ramp_torque', boom)
    cmd = sup.tick_missed(float('nan'))  # type: ignore[arg-type]
    assert cmd is not None and cmd.status == 'safe'
    np.testing.assert_array_equal(cmd.tau, np.zeros(7))
    np.testing.assert_array_equal(sup.last_tau, np.zeros(7))


# -- fuzz -----------------------------------------------------------------------------

FLOATS = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(-1e6, 1e6),
    st.floats(-3.0, 3.0),
)
ARRAYS = st.one_of(
    st.lists(FLOATS, min_size=7, max_size=7),
    st.lists(FLOATS, min_size=0, max_size=9),
    st.lists(st.floats(-2.0, 2.0), min_size=7, max_size=7),
)
NAMES = st.one_of(
    st.just(JOINTS),
    st.permutations(JOINTS),
    st.lists(st.sampled_from(JOINTS + ['extra']), min_size=0, max_size=9),
)
OPS = st.one_of(
    st.tuples(st.just('js'), NAMES, ARRAYS, ARRAYS, st.sampled_from([DT, DT, 0.0, -DT, np.nan])),
    st.tuples(st.just('mask'), st.lists(st.sampled_from([0.0, 1.0, 0.5, np.nan]), max_size=8)),
    st.tuples(st.just('mask'), st.lists(st.sampled_from([0.0, 0.0, 1.0]), min_size=7, max_size=7)),
    st.tuples(st.just('miss'), st.integers(0, 30)),
    st.tuples(st.just('reset')),
    st.tuples(st.just('mode'), st.sampled_from(['gravity', 'osc'])),
)


def test_fuzz_every_command_is_finite_and_within_limits() -> None:
    """Under any sequence of malformed, extreme or valid inputs (2000 examples applied in
    turn to one supervisor built by this test), every command is finite, within the effort
    limits, zero on failed joints, and nothing raises; and the sequence was not vacuous: it
    answered more than 50 good states and rejected more than 50 bad ones."""
    sup = make()
    stamp = [0.0]

    @settings(
        max_examples=2000,
        deadline=None,
        derandomize=True,
        database=None,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
    )
    @given(OPS)
    def apply(op: tuple[Any, ...]) -> None:
        cmd = None
        if op[0] == 'js':
            _, names, q, v, step = op
            stamp[0] += step if np.isfinite(step) else 0.0
            cmd = sup.on_joint_state(names, q, v, stamp[0] if np.isfinite(step) else step)
        elif op[0] == 'mask':
            sup.on_fault_mask(op[1])
        elif op[0] == 'miss':
            cmd = sup.tick_missed(op[1])
        elif op[0] == 'reset':
            sup.reset()
        else:
            sup.set_mode(op[1])
        if cmd is not None:
            check_command(sup, cmd.tau)
            if cmd.x_dd_predicted is not None:
                assert np.all(np.isfinite(cmd.x_dd_predicted))
        last = sup.last_tau  # published under the mask of its tick: finite, within limits
        assert np.all(np.isfinite(last))
        assert np.all(last >= sup.core.torque_lower) and np.all(last <= sup.core.torque_upper)

    apply()
    stats = sup.statistics()
    assert stats.ticks > 50
    assert sum(stats.rejected.values()) > 50


def test_a_ramp_that_cannot_catch_up_hands_over_to_a_blend_that_ends() -> None:
    """``Transition``: a target running away at 3 N·m per tick (a moving arm's law faster
    than the 1 N·m-per-tick ramp) is never caught up by the rate ramp; after ``RAMP_TICKS``
    the decaying offset takes over, moves at most one ramp step more than the target per
    tick, and ends after ⌈lag / step⌉ ticks: the command is the target again, to the bit.
    Without the bound the command would trail the target forever."""
    from uosc_ros.supervision.ramp import RAMP_TICKS, Transition

    k, step = 3, 1.0
    ramp = Transition(k, (np.full(k, -1e4), np.full(k, 1e4)))
    free = np.zeros(k, dtype=bool)
    sent = []
    for i in range(4 * RAMP_TICKS):
        sent.append(ramp.apply(np.array([3.0 * i, -2.0 * i, 5.0]), step, free).copy())
    tau = np.array(sent)
    targets = np.array([[3.0 * i, -2.0 * i, 5.0] for i in range(4 * RAMP_TICKS)])
    lag = np.abs(tau[RAMP_TICKS - 1] - targets[RAMP_TICKS - 1])
    assert lag[0] > 100.0 and lag[1] > 50.0  # the rate ramp still trailed at its bound
    extra = np.abs(np.diff(tau, axis=0)) - np.abs(np.diff(targets, axis=0))
    assert np.max(extra) <= step + 1e-9
    end = RAMP_TICKS + int(np.ceil(lag.max() / step)) + 2
    np.testing.assert_array_equal(tau[end:], targets[end:])
    assert not ramp.active


def test_a_non_finite_law_at_the_blend_start_leaves_the_guard_in_charge() -> None:
    """A ramp that hands over to the blend on a tick whose law is NaN: no exception, the
    guard's 0 N·m, and the next finite law is followed from there (no NaN kept in the
    offset)."""
    from uosc_ros.supervision.ramp import RAMP_TICKS, Transition

    ramp = Transition(2, (np.full(2, -50.0), np.full(2, 50.0)))
    free = np.zeros(2, dtype=bool)
    for i in range(RAMP_TICKS):
        ramp.apply(np.array([3.0 * i, 1.0]), 1.0, free)
    out = ramp.apply(np.array([np.nan, 1.0]), 1.0, free)
    np.testing.assert_array_equal(out, np.zeros(2))
    out = ramp.apply(np.array([2.0, 1.0]), 1.0, free)
    assert np.all(np.isfinite(out))
