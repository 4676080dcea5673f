"""Tests of the equilibrium search (uosc_ros.reactions.equilibrium, .equilibrium_search).

Independent references: Pinocchio's ABA on the full model (q̈ at rest under the returned
holding torques), a reduced Pinocchio model with the actuated joints locked (the swing of
the failed joint, for the stability kind), and the pybullet emulator (the arm left at the
equilibrium under those torques stays there).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin
import pytest

from uosc_ros.emulator.arm import ArmEmulator
from uosc_ros.emulator.config import EmulatorConfig
from uosc_ros.errors import MalformedInputError
from uosc_ros.model import RobotModel
from uosc_ros.reactions.equilibrium import (
    Equilibrium,
    EquilibriumKind,
    EquilibriumQuery,
    EquilibriumSettings,
)
from uosc_ros.reactions.equilibrium_search import EquilibriumFinder
from uosc_ros.resources import urdf_path

Q0 = np.array([0.56, -0.2, 0.0, -1.0, 0.0, 0.0, 0.0])  # [rad] the documented start posture
SHLAT, SHYAW, ELBOW, WRIST_PITCH = 1, 2, 3, 5


@pytest.fixture(scope='module')
def model() -> RobotModel:
    return RobotModel(urdf_path(), 'RBall')


@pytest.fixture(scope='module')
def finder(model: RobotModel) -> EquilibriumFinder:
    return EquilibriumFinder(model)


def _failed(*joints: int) -> np.ndarray:
    una = np.zeros(7, dtype=bool)
    una[list(joints)] = True
    return una


@pytest.mark.parametrize('joint', [ELBOW, WRIST_PITCH])
def test_equilibrium_is_static_and_on_target(
    model: RobotModel, finder: EquilibriumFinder, joint: int
) -> None:
    """The chosen equilibrium has zero gravity torque on the failed joint (1e-8 N·m), ABA at
    rest under the actuated gravity torques (failed joint 0 N·m) gives q̈ = 0 on every joint,
    the hand is on the target, the limits and torque margins hold."""
    target = model.ee_position(Q0)
    una = _failed(joint)
    result = finder.find(EquilibriumQuery(una, Q0, target))
    eq = result.best
    assert eq is not None
    data = model.model.createData()
    g = np.array(pin.computeGeneralizedGravity(model.model, data, eq.q))
    assert abs(g[joint]) < 1e-8
    tau = np.where(una, 0.0, g)
    q_dd = np.array(pin.aba(model.model, data, eq.q, np.zeros(7), tau))
    np.testing.assert_allclose(q_dd, 0.0, atol=1e-7)
    pin.framesForwardKinematics(model.model, data, eq.q)
    hand = data.oMf[model.model.getFrameId('RBall')].translation
    assert np.linalg.norm(hand - target) == pytest.approx(eq.hand_error, abs=1e-9)
    assert eq.hand_error < 1e-3  # the measurement: the hand exactly on the target
    s, lim = finder.settings, model.limits
    act = ~una
    assert np.all(eq.q[act] >= lim.lower[act] + s.position_margin - 1e-9)
    assert np.all(eq.q[act] <= lim.upper[act] - s.position_margin + 1e-9)
    assert np.all(np.abs(g[act]) <= s.torque_fraction * lim.effort[act] + 1e-9)
    assert result.e_star == pytest.approx(min(c.hand_error for c in result.candidates))


def test_equilibrium_holds_in_pybullet(model: RobotModel, finder: EquilibriumFinder) -> None:
    """Put at the elbow-failure equilibrium with its holding torques, the pybullet arm (elbow
    free-swinging) stays there: after 0.3 s every joint within 1e-3 rad."""
    eq = finder.find(EquilibriumQuery(_failed(ELBOW), Q0, model.ee_position(Q0))).best
    assert eq is not None
    emu = ArmEmulator(EmulatorConfig(initial_q=tuple(eq.q), watchdog_steps=0))
    try:
        emu.fail_joint('RElbj')
        tau = np.where(_failed(ELBOW), 0.0, eq.gravity_torque)
        for _ in range(300):
            emu.set_command(tau)
            emu.step()
        q, _ = emu.true_q_v()
    finally:
        emu.close()
    np.testing.assert_allclose(q, eq.q, atol=1e-3)


def _locked_swing(model: RobotModel, q: np.ndarray, joint: int, kick: float) -> float:
    """Largest |q_j − q_j,e| over 1 s of the failed joint alone, the others locked at q,
    started `kick` rad off (Pinocchio ABA on a reduced model, semi-implicit Euler, 1 ms)."""
    locked = [model.model.getJointId(n) for i, n in enumerate(model.joint_names) if i != joint]
    reduced = pin.buildReducedModel(model.model, locked, q)
    data = reduced.createData()
    x, v, worst = np.array([q[joint] + kick]), np.zeros(1), 0.0
    for _ in range(1000):
        v = v + 1e-3 * pin.aba(reduced, data, x, v, np.zeros(1))
        x = x + 1e-3 * v
        worst = max(worst, abs(float(x[0]) - q[joint]))
    return worst


def test_stability_kind_matches_the_locked_swing(
    model: RobotModel, finder: EquilibriumFinder
) -> None:
    """Around a HANGING equilibrium the failed joint alone (others locked) swings within its
    kick; around an INVERTED one it falls away: the kind agrees with the simulated swing.
    Both kinds reach the target after a shoulder-yaw failure, and the hanging one is chosen
    although an inverted one is closer."""
    result = finder.find(EquilibriumQuery(_failed(SHYAW), Q0, model.ee_position(Q0)))
    best = result.best
    assert best is not None and best.kind is EquilibriumKind.HANGING
    reach = [c for c in result.candidates if c.hand_error <= result.e_star + 3e-3]
    inverted = [c for c in reach if c.kind is EquilibriumKind.INVERTED]
    assert inverted and min(c.distance for c in inverted) < best.distance
    assert best.stiffness[0, 0] > 0.0 > inverted[0].stiffness[0, 0]
    assert _locked_swing(model, best.q, SHYAW, 0.01) < 0.0105
    assert _locked_swing(model, inverted[0].q, SHYAW, 0.01) > 0.1


def test_stop_equilibrium_is_held_by_the_stop(
    model: RobotModel, finder: EquilibriumFinder
) -> None:
    """After a shoulder-roll failure at q0 the best equilibrium rests RShLat on its upper stop
    (0 rad): the stop pushes down (g ≤ −τ_s) and with that stop torque ABA gives q̈ = 0."""
    result = finder.find(EquilibriumQuery(_failed(SHLAT), Q0, model.ee_position(Q0)))
    eq = result.best
    assert eq is not None and eq.kind is EquilibriumKind.ON_STOP
    assert eq.stops[SHLAT] == 1 and eq.q[SHLAT] == model.limits.upper[SHLAT]
    assert eq.gravity_torque[SHLAT] <= -finder.settings.stop_torque + 1e-9
    data = model.model.createData()
    g = np.array(pin.computeGeneralizedGravity(model.model, data, eq.q))
    q_dd = pin.aba(model.model, data, eq.q, np.zeros(7), g)  # the stop supplies g on RShLat
    np.testing.assert_allclose(q_dd, 0.0, atol=1e-7)


def test_nearest_equilibrium_without_target(model: RobotModel, finder: EquilibriumFinder) -> None:
    """Without a target the result is the closest equilibrium to q: closer than the one that
    reaches the target, and still static (|g| on the failed joint below 1e-8)."""
    una = _failed(WRIST_PITCH)
    nearest = finder.find(EquilibriumQuery(una, Q0, None)).best
    reaching = finder.find(EquilibriumQuery(una, Q0, model.ee_position(Q0))).best
    assert nearest is not None and reaching is not None
    assert nearest.distance < reaching.distance
    assert abs(nearest.gravity_torque[WRIST_PITCH]) < 1e-8
    assert nearest.hand_error == 0.0


def test_refine_follows_a_moved_target(model: RobotModel, finder: EquilibriumFinder) -> None:
    """A local re-solve from the last equilibrium for a target moved 2 cm reaches it (1 mm)."""
    una = _failed(ELBOW)
    target = model.ee_position(Q0)
    eq = finder.find(EquilibriumQuery(una, Q0, target)).best
    assert eq is not None
    moved = target + np.array([0.0, 0.02, 0.0])
    refined = finder.refine(EquilibriumQuery(una, eq.q, moved), eq.q)
    assert refined is not None and refined.hand_error < 1e-3
    assert abs(refined.gravity_torque[ELBOW]) < 1e-8


def test_bad_queries_are_errors(model: RobotModel) -> None:
    """Wrong shapes, non-finite values and a query without a failed joint are clear errors."""
    finder = EquilibriumFinder(model, EquilibriumSettings(random_starts=0, passive_grid=2))
    with pytest.raises(MalformedInputError):
        finder.find(EquilibriumQuery(np.zeros(7, dtype=bool), Q0, None))
    with pytest.raises(MalformedInputError):
        finder.find(EquilibriumQuery(_failed(ELBOW), Q0[:6], None))
    with pytest.raises(MalformedInputError):
        finder.find(EquilibriumQuery(_failed(ELBOW), Q0, np.array([np.nan, 0.0, 0.0])))


def test_among_equilibria_that_reach_the_target_one_off_the_stops_comes_first(
    model: RobotModel, finder: EquilibriumFinder
) -> None:
    """The ranking: within ``reach_tolerance`` of e*, an equilibrium off the stops (a plan
    reaches it) before one on a stop (which leaves the arm to the QP alone), even when the
    stop's is nearer and hangs; a stable one before an inverted one; and one that reaches
    before any that does not, whatever its kind. Every candidate here is a real equilibrium
    of the search from q₀ (the elbow's), relabelled, so only the rule can order them."""
    found = finder.find(EquilibriumQuery(_failed(ELBOW), Q0, model.ee_position(Q0))).best
    assert found is not None
    tol = finder.settings.reach_tolerance

    def labelled(kind: EquilibriumKind, error: float, distance: float) -> Equilibrium:
        stops = np.zeros(7, dtype=np.int8)
        if kind is EquilibriumKind.ON_STOP:
            stops[ELBOW] = 1
        return dataclasses.replace(
            found, kind=kind, hand_error=error, distance=distance, stops=stops
        )

    on_stop = labelled(EquilibriumKind.ON_STOP, 0.0, 0.1)
    inverted = labelled(EquilibriumKind.INVERTED, 0.5 * tol, 0.3)
    hanging = labelled(EquilibriumKind.HANGING, 0.5 * tol, 0.5)
    far = labelled(EquilibriumKind.HANGING, 3.0 * tol, 0.05)
    ranked = finder._rank([far, on_stop, inverted, hanging])
    names = {id(c): n for c, n in ((hanging, 'hanging'), (inverted, 'inverted'),
                                   (on_stop, 'on_stop'), (far, 'far'))}  # fmt: skip
    assert [names[id(c)] for c in ranked] == ['hanging', 'inverted', 'on_stop', 'far']


@pytest.mark.parametrize('joint', [0, ELBOW, 6])
def test_best_orientation_among_the_equilibria_that_reach(
    model: RobotModel, finder: EquilibriumFinder, joint: int
) -> None:
    """The pose task's second priority: the equilibrium ``best_orientation`` returns is
    static (ABA: q̈ = 0 under its holding torque, which is 0 on the failed joint), reaches
    the target within e* + ``reach_tolerance``, and its orientation error (computed here
    with SciPy's rotations) is no larger than that of any candidate that reaches; SLSQP
    run again from it with finite-difference gradients (independent of the analytic one)
    finds no orientation better by more than 0.5°."""
    from scipy.optimize import minimize
    from scipy.spatial.transform import Rotation

    una = _failed(joint)
    goal = model.ee_placement(Q0)
    query = EquilibriumQuery(una, Q0, goal.translation)
    result = finder.find(query)
    best = finder.best_orientation(query, goal.rotation, result)
    assert best is not None

    def angle(q: np.ndarray) -> float:
        turn = goal.rotation @ model.ee_placement(q).rotation.T
        return float(Rotation.from_matrix(turn).magnitude())

    assert best.orientation_error == pytest.approx(angle(best.q), abs=1e-9)
    bound = result.e_star + finder.settings.reach_tolerance
    assert best.hand_error <= bound + 1e-6
    assert np.linalg.norm(model.ee_position(best.q) - goal.translation) == pytest.approx(
        best.hand_error, abs=1e-9
    )
    reaching = [c for c in result.candidates if c.hand_error <= bound]
    assert reaching and all(best.orientation_error <= angle(c.q) + 1e-9 for c in reaching)
    tau = best.gravity_torque.copy()
    assert abs(tau[joint]) <= 1e-8
    tau[joint] = 0.0
    qdd = pin.aba(model.model, model.model.createData(), best.q, np.zeros(7), tau)
    assert np.abs(qdd).max() <= 1e-6
    # Independent local check: the same problem with SciPy's finite differences.
    lo = np.where(una, model.limits.lower + 0.05, model.limits.lower + 0.1)
    hi = np.where(una, model.limits.upper - 0.05, model.limits.upper - 0.1)
    g = model.gravity_torque
    constraints = [
        {'type': 'eq', 'fun': lambda q: g(q)[una]},
        {'type': 'ineq', 'fun': lambda q: bound**2
         - float(np.sum((model.ee_position(q) - goal.translation) ** 2))},
        {'type': 'ineq', 'fun': lambda q: 0.8 * model.limits.effort[~una] - np.abs(g(q)[~una])},
    ]  # fmt: skip
    again = minimize(lambda q: 0.5 * angle(q) ** 2, best.q, method='SLSQP',
                     bounds=list(zip(lo, hi, strict=True)), constraints=constraints,
                     options={'maxiter': 200, 'ftol': 1e-12})  # fmt: skip
    feasible = np.abs(g(again.x)[una]).max() < 1e-6
    if feasible and np.linalg.norm(model.ee_position(again.x) - goal.translation) <= bound:
        assert angle(again.x) >= best.orientation_error - np.radians(0.5)
