"""Every compiled kernel of the tick against the plain NumPy specification, and the registry.

``uosc_ros.osc.spec`` is the executable specification of eq. 4–16 and 25 (explicit
inverses); the kernels of ``uosc_ros.osc.kernels`` compute the same by Cholesky and Schur
complements. Random states of both arms (COMAN+ and the Franka Panda), random targets and
random fault masks with 0 … k failed joints; tolerances relative to the size of what is
compared (1e-9, the kernels' round-off seen is ~1e-12).

The registry (``uosc_ros.jit``): one ``warm_up`` calls every kernel the tick uses, so that
no real tick, in any mode, compiles anything.
"""

from __future__ import annotations

import importlib.metadata
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from uosc_ros import jit
from uosc_ros.config import COMAN_JOINTS, load_controller_config
from uosc_ros.core.guard import guard_torque
from uosc_ros.core.reaction import JointPlan, plan_reference
from uosc_ros.factory import build_core
from uosc_ros.model import RobotModel
from uosc_ros.osc import kernels, spec
from uosc_ros.osc.terms import UnderactuatedOsc
from uosc_ros.resources import urdf_path
from uosc_ros.types import Actuation, RobotState, TaskTarget

RCOND = 1e-6
REL = 1e-9
N_STATES = 40  # per arm and number of failed joints
COMAN = list(COMAN_JOINTS)
PANDA = [f'panda_joint{i}' for i in range(1, 8)]


def panda_urdf() -> Path:
    path = importlib.metadata.distribution('example-robot-data').locate_file(
        'cmeel.prefix/share/example-robot-data/robots/panda_description/urdf/panda.urdf'
    )
    return Path(str(path))


ARMS = {
    'coman': lambda: RobotModel(urdf_path(), 'RBall', COMAN),
    'panda': lambda: RobotModel(panda_urdf(), 'panda_hand', PANDA),
}


@pytest.fixture(scope='module', params=sorted(ARMS))
def arm(request: pytest.FixtureRequest) -> RobotModel:
    return ARMS[request.param]()


def states(model: RobotModel, failed: int, seed: int) -> Iterator[tuple[RobotState, np.ndarray]]:
    """Random states within the limits, |q̇| ≤ 2 rad/s, with ``failed`` random failed joints."""
    rng = np.random.default_rng(seed)
    lim = model.limits
    for _ in range(N_STATES):
        state = model.new_state()
        model.update(state, rng.uniform(lim.lower, lim.upper), rng.uniform(-2.0, 2.0, model.nv))
        una = np.zeros(model.nv, dtype=bool)
        una[rng.choice(model.nv, size=failed, replace=False)] = True
        yield state, una


def close(a: np.ndarray, b: np.ndarray, scale: float | None = None, kappa: float = 1.0) -> bool:
    """‖a − b‖ ≤ REL·max(‖b‖, 1), loosened by the condition number ``kappa`` of the inverse
    involved beyond 1e3 (round-off grows with it; at most 1e6 times, i.e. 1e-3)."""
    s = float(np.linalg.norm(b)) if scale is None else scale
    loosen = float(np.clip(kappa / 1e3, 1.0, 1e6))
    return float(np.linalg.norm(a - b)) <= REL * loosen * max(s, 1.0)


def condition(ref: spec.ExplicitTerms) -> float:
    """The worse of the two n×n inverses' condition numbers (inf: singular)."""
    return max(ref.lambda_condition, ref.task_condition)


@pytest.mark.parametrize('failed', range(8))
def test_osc_terms_kernel_is_the_specification(arm: RobotModel, failed: int) -> None:
    """Λ, J̄, W⁻¹, Ĵ, Ĵ⁺, Nᵀ, the task map SᵀĴ⁺Λ, SᵀS̄ᵀ(b + g), ẍ_u2 and the conditions equal
    the explicit formulas, damped or not (0 … k failed joints)."""
    osc = UnderactuatedOsc(RCOND)
    for state, una in states(arm, failed, seed=10 + failed):
        act = Actuation.from_mask(una.astype(float), arm.nv)
        terms = osc.terms(state, act)
        ref = spec.ExplicitTerms.of(state.A, state.J, una, RCOND)
        kappa = condition(ref)
        assert close(terms.lam, ref.lam)
        assert close(terms.jbar, ref.jbar_t.T)
        assert close(terms.w_inv, ref.w_inv)
        assert close(terms.jhat, ref.jhat)
        pinv = float(np.linalg.norm(ref.jhat_pinv))
        assert close(terms.jhat_pinv, ref.jhat_pinv, pinv, kappa)
        assert close(terms.null_proj, ref.null_t, 1.0, kappa)
        assert close(terms.task_map, ref.S.T @ ref.jhat_pinv @ ref.lam, None, kappa)
        assert close(terms.bias_torque, spec.bias_torque(ref, state.h))
        x_u2 = spec.decompose(ref, state.J, state.h, state.jdot_qdot, np.zeros(3), state.h).x_u2
        assert close(terms.x_u2, x_u2, float(np.linalg.norm(ref.a_inv @ state.h)))
        assert terms.lambda_condition == pytest.approx(ref.lambda_condition, rel=1e-6)
        if ref.task_condition < 1e9:
            assert terms.task_condition == pytest.approx(ref.task_condition, rel=1e-6)
        if kappa > 1.0 / RCOND * 1.01:  # beyond the threshold: both damp
            assert terms.damped


@pytest.mark.parametrize('failed', range(8))
def test_torque_and_decomposition_kernels_are_the_specification(
    arm: RobotModel, failed: int
) -> None:
    """Eq. 16 (``osc_torque`` and ``null_space_torque``), eq. 25 and the prediction
    (``decompose``) and eq. 11 with the null-space reference (``task_accelerations``) equal the
    specification on random references."""
    osc = UnderactuatedOsc(RCOND)
    rng = np.random.default_rng(20 + failed)
    for state, una in states(arm, failed, seed=30 + failed):
        act = Actuation.from_mask(una.astype(float), arm.nv)
        terms = osc.terms(state, act)
        ref = spec.ExplicitTerms.of(state.A, state.J, una, RCOND)
        target = TaskTarget(state.x + rng.uniform(-0.1, 0.1, 3), rng.uniform(-1, 1, 3),
                            rng.uniform(-5, 5, 3))  # fmt: skip
        posture = state.q + rng.uniform(-0.3, 0.3, arm.nv)
        gains = (np.full(6, 400.0), np.full(6, 40.0), 25.0, 40.0)
        x_dd, q_dd0 = np.empty(3), np.empty(arm.nv)
        measured = (state.x, state.xd, state.q, state.v)
        wanted = (target.x, target.xd, target.xdd)
        kernels.task_accelerations(gains, measured, wanted, posture, (x_dd, q_dd0))
        x_ref = spec.task_reference(400.0, 40.0, state.x, state.xd, target)
        q_ref = spec.null_space_acceleration(25.0, 40.0, state.q, state.v, posture)
        assert close(x_dd, x_ref) and close(q_dd0, q_ref)
        kappa = condition(ref)
        tau = osc.torque(terms, x_dd, q_dd0)
        tau_ref = spec.osc_torque(ref, state.A, state.h, x_dd, q_dd0)
        assert close(tau, tau_ref, None, kappa) and np.all(tau[una] == 0.0)
        null_ref = ref.S.T @ ref.null_t @ ref.sbar_t @ state.A @ q_dd0
        null = UnderactuatedOsc.null_space_torque(terms, q_dd0)
        assert close(null, null_ref, None, kappa)
        got = osc.decompose(state, terms, x_dd, tau)
        want = spec.decompose(ref, state.J, state.h, state.jdot_qdot, x_dd, tau)
        size = 1.0 + float(np.linalg.norm(x_dd))
        for name in ('x_a', 'x_u1', 'x_u2', 'jdot_qdot', 'x_dd_eq25', 'x_dd_predicted'):
            assert close(getattr(got, name), getattr(want, name), size, kappa), name


def test_damped_inverse_kernel_is_the_specification() -> None:
    """The damped inverse of random symmetric PSD matrices, well conditioned, at the
    threshold, singular and zero, equals the specification's (condition and flag too)."""
    rng = np.random.default_rng(3)
    for scale in (1.0, 1e-5, 1e-7, 1e-12, 0.0):
        for _ in range(20):
            q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
            e = np.array([1.0, rng.uniform(0.1, 1.0), scale * rng.uniform(0.5, 1.0)])
            m = q @ np.diag(e) @ q.T
            inv, cond, damped = kernels.damped_spd_inverse(m, RCOND)
            inv_ref, cond_ref, damped_ref = spec.damped_inverse(m, RCOND)
            assert close(inv, inv_ref) and damped == damped_ref
            assert cond == pytest.approx(cond_ref, rel=1e-6) or not np.isfinite(cond_ref)


def test_plan_reference_kernel_interpolates_and_tracks() -> None:
    """The plan's reference at t is the linear interpolation of (q, q̇) between knots with q̈
    held (``np.interp`` per joint), the last posture at rest after the end; the posture task
    is q̈_k + k_p(q_k − q) + k_d(q̇_k − q̇)."""
    rng = np.random.default_rng(4)
    k, n, dt, t0 = 7, 12, 0.01, 2.0
    q_k, v_k, a_k = (
        rng.normal(size=(n + 1, k)),
        rng.normal(size=(n + 1, k)),
        rng.normal(size=(n, k)),
    )
    plan = JointPlan(t0, dt, q_k, v_k, a_k, np.zeros((n, k)), np.zeros(k, bool), 0.0, 1, 0.0, True)
    knots = t0 + dt * np.arange(n + 1)
    q, v = rng.normal(size=k), rng.normal(size=k)
    for t in rng.uniform(t0, t0 + n * dt, 50):
        out = tuple(np.zeros(k) for _ in range(4))
        plan_reference(float(t), plan.kernel_plan, (q, v), (100.0, 20.0), out)
        i = min(int((t - t0) / dt), n - 1)
        q_ref = np.array([np.interp(t, knots, q_k[:, j]) for j in range(k)])
        v_ref = np.array([np.interp(t, knots, v_k[:, j]) for j in range(k)])
        np.testing.assert_allclose(out[0], q_ref, atol=1e-12)
        np.testing.assert_allclose(out[1], v_ref, atol=1e-12)
        np.testing.assert_array_equal(out[2], a_k[i])
        np.testing.assert_allclose(
            out[3], a_k[i] + 100.0 * (q_ref - q) + 20.0 * (v_ref - v), atol=1e-9
        )
    out = tuple(np.zeros(k) for _ in range(4))
    plan_reference(t0 + 10.0, plan.kernel_plan, (q, v), (100.0, 20.0), out)
    np.testing.assert_array_equal(out[0], q_k[-1])
    assert not out[1].any() and not out[2].any()


def test_guard_kernel_clips_zeroes_and_flags() -> None:
    """``guard_torque`` is np.clip with exact zeros on failed joints; saturation is flagged
    from the raw command, beyond a 1e-9 N·m tolerance; a non-finite command is refused."""
    rng = np.random.default_rng(5)
    lower, upper = -np.arange(1.0, 8.0), np.arange(1.0, 8.0)
    for _ in range(200):
        raw = rng.uniform(-10.0, 10.0, 7)
        una = rng.random(7) < 0.3
        out = np.empty(7)
        finite, saturated = guard_torque(raw, raw, (lower, upper), una, out)
        expected = np.where(una, 0.0, np.clip(raw, lower, upper))
        assert finite and np.array_equal(out, expected)
        assert saturated == bool(np.any(~una & ((raw > upper + 1e-9) | (raw < lower - 1e-9))))
    raw[2] = np.nan
    assert guard_torque(raw, raw, (lower, upper), np.zeros(7, bool), out) == (False, False)


def test_guard_flags_saturation_from_the_raw_torque() -> None:
    """A QP's command arrives clipped already: ``tau`` within the limits, its raw torque
    beyond them. The guard flags that as saturated (from ``raw``, not from ``tau``), except
    on a failed joint, whose torque is exactly 0; a raw torque within the limits is not
    saturated. Judging on ``tau``: no clipped QP solution would ever report saturation."""
    lower, upper = -np.ones(7), np.ones(7)
    raw = np.zeros(7)
    raw[1] = 3.0
    tau = np.clip(raw, lower, upper)
    out = np.empty(7)
    none = np.zeros(7, bool)
    assert guard_torque(tau, raw, (lower, upper), none, out) == (True, True)
    np.testing.assert_array_equal(out, tau)
    failed = none.copy()
    failed[1] = True
    assert guard_torque(tau, raw, (lower, upper), failed, out) == (True, False)
    assert out[1] == 0.0
    assert guard_torque(tau, tau, (lower, upper), none, out) == (True, False)


def test_warm_up_covers_every_kernel_a_tick_uses() -> None:
    """After construction (``jit.warm_up``), ticks of every mode — healthy, with a failed
    joint, tracking a fault plan, with a failed joint on its stop and with too few actuated
    joints — add no compiled signature to any registered kernel: nothing compiles in the
    1 kHz loop. Every registered kernel was compiled for at least one signature."""
    config = load_controller_config(mode='dynamics_qp')
    plan = config.fault_plan
    import dataclasses

    config = dataclasses.replace(config, fault_plan=dataclasses.replace(plan, horizon=0.05))
    core = build_core(config)
    registry = list(jit.kernels())
    assert len(registry) > 20
    assert all(entry.dispatcher.signatures for entry in registry), [
        e.name for e in registry if not e.dispatcher.signatures
    ]
    before = {e.name: len(e.dispatcher.signatures) for e in registry}
    q0 = np.array([0.56, -0.2, 0.0, -1.0, 0.0, 0.0, 0.0])
    on_stop = q0.copy()
    on_stop[1] = core.model.limits.upper[1]  # RShLat on its upper stop
    target = TaskTarget(core.model.ee_position(q0) + 0.01)
    masks = [np.zeros(7), np.eye(7)[2], np.eye(7)[1], np.r_[np.ones(5), 0.0, 0.0]]
    for mode in ('gravity', 'osc', 'qp', 'dynamics_qp'):
        core.set_mode(mode)
        for mask in masks:
            core.set_fault_mask(mask)
            for i, q in enumerate((q0, on_stop)):
                core.step(q, np.full(7, 0.1), target, stamp=0.001 * i)
    after = {e.name: len(e.dispatcher.signatures) for e in jit.kernels()}
    assert after == before
