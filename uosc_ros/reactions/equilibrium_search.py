"""Static equilibria of an arm with failed joints, and the best one for a hand target.

With the joints i ∈ U un-actuated, a configuration q can be held at rest (q̇ = q̈ = 0 in
eq. 1, A q̈ + b + g = Γ) only where the failed joints need no torque,

    g_i(q) = 0                     for every free failed joint i,
    g_i(q) ≤ −τ_s  (upper stop),  g_i(q) ≥ τ_s  (lower stop)   for one resting on its stop

(at rest the stop supplies Γ_i = g_i, and a stop only pushes out of the joint range; τ_s is a
margin that keeps the joint pressed on it), while the actuated joints supply Γ_a = g_a(q)
within a fraction of their effort limits, |g_a| ≤ f τ_max, every actuated joint at least
``position_margin`` inside its limits and a free failed joint ``passive_margin`` inside.

``EquilibriumFinder.find`` solves, from several starts (the current q, the failed joints
swept over their range, random neighbours of q, and each stop), the smooth problem

    min_q  ½‖x(q) − x*‖² + ½ρ‖q − q_c‖²    s.t. the conditions above

with SciPy's SLSQP and Pinocchio's g(q), ∂g/∂q (``computeGeneralizedGravityDerivatives``),
x(q) and its Jacobian; ρ = ``distance_weight`` [m²/rad²] is small, so the hand error comes
first and, among the equilibria that reach the target equally well, the closer one to the
current configuration q_c. The solution's g_U is then polished by minimum-norm
Gauss–Newton steps to below ``gravity_tol``. Without a target the objective is the distance
alone: the nearest equilibrium.

Stability (with the actuated joints held): the failed joints then move by
A_UU q̈_U = −g_U(q), linearised −K δq_U with K = ∂g_U/∂q_U (symmetric, the Hessian of the
potential). K positive definite: the failed links hang below their joints (``HANGING``);
an eigenvalue below −``stiffness_tol``: balanced over the joint, an inverted pendulum held
only through the coupling (``INVERTED``); otherwise ``NEUTRAL`` (a centre of mass on its
joint axis). A failed joint on its stop is ``ON_STOP``. Among the candidates within
``reach_tolerance`` of the best hand error e*, one off the stops is preferred (a plan reaches
it; a goal on a stop leaves the arm to the QP alone), then a stable one (hanging, neutral)
to an inverted one, then the nearest.

The pose task's second priority (:meth:`EquilibriumFinder.best_orientation`): among the
equilibria that reach the target as well as the best, within ``reach_tolerance`` of e*, the
one whose hand orientation is closest to R_d, found by re-solving from each of them

    min_q  ½‖log₃(R_d R(q)ᵀ)‖² + ½ρ‖q − q_c‖²   s.t. the conditions above and
           ‖x(q) − x*‖ ≤ e* + reach_tolerance,

with the gradient −(J_log₃ J_ω)ᵀ e_o of the first term (R(q) turned by δθ = J_ω δq in the
world frame turns R_d Rᵀ by −δθ on its right, so δe_o = −J_log₃(R_d Rᵀ) δθ).
"""

from __future__ import annotations

import time

import numpy as np
import pinocchio as pin
from scipy.optimize import minimize

from uosc_ros.errors import MalformedInputError
from uosc_ros.model import RobotModel
from uosc_ros.reactions.equilibrium import (
    Equilibrium,
    EquilibriumKind,
    EquilibriumQuery,
    EquilibriumResult,
    EquilibriumSettings,
    Evaluator,
)
from uosc_ros.reactions.plan_clock import METER


class EquilibriumFinder:
    """Multi-start search for the static equilibria of the module docstring."""

    def __init__(self, model: RobotModel, settings: EquilibriumSettings | None = None) -> None:
        self.model = model
        self.settings = (settings or EquilibriumSettings()).validate()
        self._eval = Evaluator(model)

    def find(self, query: EquilibriumQuery) -> EquilibriumResult:
        """Search from every start; the result's ``best`` follows the module's preference."""
        start = time.perf_counter()
        una, q_c, target = self._check(query)
        s, lim = self.settings, self.model.limits
        rng = np.random.default_rng(s.seed)
        starts: list[tuple[np.ndarray, np.ndarray]] = []
        free = np.zeros(self.model.nv, dtype=np.int8)
        starts.append((q_c, free))
        for i in np.flatnonzero(una):
            lo, hi = lim.lower[i] + s.passive_margin, lim.upper[i] - s.passive_margin
            for angle in np.linspace(lo, hi, s.passive_grid):
                q = q_c.copy()
                q[i] = angle
                starts.append((q, free))
        for _ in range(s.random_starts):
            starts.append((q_c + rng.normal(0.0, s.neighbourhood, q_c.shape), free))
        if s.stops:
            for i in np.flatnonzero(una):
                for side in (-1, 1):
                    stops = free.copy()
                    stops[i] = side
                    starts.append((q_c, stops))
                    starts.append((q_c + rng.normal(0.0, s.neighbourhood, q_c.shape), stops))
        found: list[Equilibrium] = []
        for q_start, stops in starts:
            candidate = self._solve(una, q_c, target, q_start, stops)
            if candidate is not None and not _is_duplicate(candidate, found):
                found.append(candidate)
        ranked = tuple(self._rank(found))
        return EquilibriumResult(
            best=ranked[0] if ranked else None,
            candidates=ranked,
            solve_time=time.perf_counter() - start,
            starts=len(starts),
        )

    def best_orientation(
        self, query: EquilibriumQuery, rotation: np.ndarray, result: EquilibriumResult
    ) -> Equilibrium | None:
        """The equilibrium reaching the target within ``reach_tolerance`` of e* whose
        orientation is closest to ``rotation`` (module docstring), re-solved from each
        candidate of ``result`` that reaches; None when ``result`` has none."""
        una, q_c, target = self._check(query)
        if target is None or not result.candidates:
            return None
        bound = result.e_star + self.settings.reach_tolerance
        best: Equilibrium | None = None
        for c in result.candidates:
            if c.hand_error > bound:
                continue
            found = self._solve(una, q_c, target, c.q, c.stops, (rotation, bound))
            for e in (found, self._equilibrium(c.q, q_c, target, una, c.stops, rotation)):
                if (
                    e is not None
                    and e.hand_error <= bound + 1e-6
                    and (best is None or e.orientation_error < best.orientation_error)
                ):
                    best = e
        return best

    def refine(self, query: EquilibriumQuery, q_start: np.ndarray) -> Equilibrium | None:
        """One local solve from ``q_start`` (e.g. the last equilibrium, for a moved target);
        None when it does not converge to a feasible equilibrium. Failed joints free."""
        una, q_c, target = self._check(query)
        q0 = np.asarray(q_start, dtype=float)
        return self._solve(una, q_c, target, q0, np.zeros(self.model.nv, dtype=np.int8))

    def classify(
        self, q: np.ndarray, unactuated: np.ndarray
    ) -> tuple[EquilibriumKind, np.ndarray]:
        """Stability kind and K = ∂g_U/∂q_U at q, failed joints free (module docstring)."""
        una = np.asarray(unactuated, dtype=bool)
        ev = self._eval.at(np.asarray(q, dtype=float))
        idx = np.flatnonzero(una)
        stiffness = ev.dg[np.ix_(idx, idx)].copy()
        eig = np.linalg.eigvalsh(0.5 * (stiffness + stiffness.T)) if idx.size else np.ones(1)
        tol = self.settings.stiffness_tol
        if np.min(eig) < -tol:
            return EquilibriumKind.INVERTED, stiffness
        if np.min(eig) > tol:
            return EquilibriumKind.HANGING, stiffness
        return EquilibriumKind.NEUTRAL, stiffness

    # -- internals ------------------------------------------------------------------------------

    def _check(self, query: EquilibriumQuery) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        k = self.model.nv
        una = np.asarray(query.unactuated, dtype=bool)
        q_c = np.asarray(query.q_current, dtype=float)
        if una.shape != (k,) or q_c.shape != (k,) or not np.all(np.isfinite(q_c)):
            raise MalformedInputError(f'equilibrium query needs finite (k,) = ({k},) arrays')
        if not una.any():
            raise MalformedInputError('equilibrium query without a failed joint')
        target = None
        if query.target is not None:
            target = np.asarray(query.target, dtype=float)
            if target.shape != (3,) or not np.all(np.isfinite(target)):
                raise MalformedInputError('equilibrium target must be a finite 3-vector')
        return una, q_c, target

    def _bounds(self, una: np.ndarray, stops: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        s, lim = self.settings, self.model.limits
        lo = np.where(una, lim.lower + s.passive_margin, lim.lower + s.position_margin)
        hi = np.where(una, lim.upper - s.passive_margin, lim.upper - s.position_margin)
        lo[stops > 0] = hi[stops > 0] = lim.upper[stops > 0]
        lo[stops < 0] = hi[stops < 0] = lim.lower[stops < 0]
        return lo, hi

    def _solve(
        self,
        una: np.ndarray,
        q_c: np.ndarray,
        target: np.ndarray | None,
        q_start: np.ndarray,
        stops: np.ndarray,
        orientation: tuple[np.ndarray, float] | None = None,
    ) -> Equilibrium | None:
        """One SLSQP solve from ``q_start`` with the failed joints' ``stops``; with
        ``orientation`` = (R_d, bound) the orientation objective under ‖x − x*‖ ≤ bound."""
        s, ev = self.settings, self._eval
        act = ~una
        free = una & (stops == 0)
        # A failed joint that gravity does not act on at all (a vertical axis: g_i ≡ 0, so
        # ∂g_i/∂q = 0) is in equilibrium anywhere; its equality would be degenerate.
        start = ev.at(np.asarray(q_start, dtype=float))
        idle = (np.abs(start.g) <= s.gravity_tol) & (np.max(np.abs(start.dg), axis=1) <= 1e-9)
        free = free & ~idle
        held = np.flatnonzero(stops != 0)
        tau_max = s.torque_fraction * self.model.limits.effort[act]
        rho = s.distance_weight if target is not None else 1.0

        def objective(q: np.ndarray) -> tuple[float, np.ndarray]:
            d = q - q_c
            value, grad = 0.5 * rho * float(d @ d), rho * d
            if orientation is not None:
                turn = orientation[0] @ ev.at(q).rotation.T
                e_o = np.asarray(pin.log3(turn))
                value += 0.5 * float(e_o @ e_o)
                grad = grad - (pin.Jlog3(turn) @ ev.jac_angular).T @ e_o
            elif target is not None:
                e = ev.at(q).x - target
                value += 0.5 * float(e @ e)
                grad = grad + ev.jac.T @ e
            return value, grad

        def reach(q: np.ndarray) -> np.ndarray:  # bound² − ‖x − x*‖² ≥ 0 (orientation)
            if orientation is None or target is None:
                return np.zeros(0)
            e = ev.at(q).x - target
            return np.array([orientation[1] ** 2 - float(e @ e)])

        def reach_jac(q: np.ndarray) -> np.ndarray:
            if orientation is None or target is None:
                return np.zeros((0, q.shape[0]))
            return (-2.0 * ev.at(q).jac.T @ (ev.x - target))[None, :]

        def inequalities(q: np.ndarray) -> np.ndarray:
            g = ev.at(q).g
            side = -stops[held].astype(float)  # g_i·(−side) ≥ τ_s on a stop
            return np.r_[tau_max - g[act], tau_max + g[act], side * g[held] - s.stop_torque,
                         reach(q)]  # fmt: skip

        def inequality_jac(q: np.ndarray) -> np.ndarray:
            dg = ev.at(q).dg
            side = -stops[held].astype(float)
            return np.vstack([-dg[act], dg[act], side[:, None] * dg[held], reach_jac(q)])

        constraints = [{'type': 'ineq', 'fun': inequalities, 'jac': inequality_jac}]
        if free.any():
            constraints.append({
                'type': 'eq',
                'fun': lambda q: ev.at(q).g[free],
                'jac': lambda q: ev.at(q).dg[free],
            })  # fmt: skip
        lo, hi = self._bounds(una, stops)
        result = minimize(
            objective,
            np.clip(q_start, lo, hi),
            jac=True,
            method='SLSQP',
            bounds=list(zip(lo, hi, strict=True)),
            constraints=constraints,
            options={'maxiter': s.max_iterations, 'ftol': 1e-14},
        )
        METER.evaluations += int(result.nfev)  # the modelled latency's work
        q = self._polish(np.clip(result.x, lo, hi), free, lo, hi)
        if q is None or np.min(inequalities(q), initial=0.0) < -1e-6:
            return None
        rotation = None if orientation is None else orientation[0]
        return self._equilibrium(q, q_c, target, una, stops, rotation)

    def _polish(
        self, q: np.ndarray, free: np.ndarray, lo: np.ndarray, hi: np.ndarray
    ) -> np.ndarray | None:
        """Minimum-norm Gauss–Newton steps on g_free(q) = 0 within the bounds; None when
        it does not get below ``gravity_tol``."""
        ev = self._eval
        movable = (hi > lo).astype(float)
        for _ in range(8):
            r = ev.at(q).g[free]
            if r.size == 0 or np.max(np.abs(r)) <= self.settings.gravity_tol:
                return q
            G = ev.dg[free] * movable
            step = G.T @ np.linalg.lstsq(G @ G.T, r, rcond=None)[0]
            if not np.all(np.isfinite(step)) or np.max(np.abs(step)) > 0.05:
                return None
            q = np.clip(q - step, lo, hi)
        return q if np.max(np.abs(ev.at(q).g[free])) <= self.settings.gravity_tol else None

    def _equilibrium(
        self,
        q: np.ndarray,
        q_c: np.ndarray,
        target: np.ndarray | None,
        una: np.ndarray,
        stops: np.ndarray,
        rotation: np.ndarray | None = None,
    ) -> Equilibrium:
        ev = self._eval.at(q)
        error = 0.0 if target is None else float(np.linalg.norm(ev.x - target))
        turn = float('nan')
        if rotation is not None:
            turn = float(np.linalg.norm(pin.log3(rotation @ ev.rotation.T)))
        g = ev.g.copy()
        kind, stiffness = self.classify(q, una)
        if np.any(stops != 0):
            kind = EquilibriumKind.ON_STOP
        return Equilibrium(
            q=q.copy(),
            hand_error=error,
            distance=float(np.linalg.norm(q - q_c)),
            kind=kind,
            stiffness=stiffness,
            gravity_torque=g,
            stops=stops.copy(),
            orientation_error=turn,
        )

    def _rank(self, found: list[Equilibrium]) -> list[Equilibrium]:
        if not found:
            return []
        e_star = min(c.hand_error for c in found)
        tol = self.settings.reach_tolerance

        def key(c: Equilibrium) -> tuple[bool, bool, bool, float, float]:
            reaches = c.hand_error <= e_star + tol
            on_stop = c.kind is EquilibriumKind.ON_STOP
            return (not reaches, on_stop, not c.kind.stable, c.distance, c.hand_error)

        return sorted(found, key=key)


def _is_duplicate(candidate: Equilibrium, found: list[Equilibrium], tol: float = 1e-2) -> bool:
    return any(np.max(np.abs(candidate.q - c.q)) < tol for c in found)
