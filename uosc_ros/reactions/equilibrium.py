"""Static equilibria of an arm with failed joints: what is searched for and what is found.

The search itself is :mod:`uosc_ros.reactions.equilibrium_search` (its docstring has the
conditions and the stability kinds). Here: the settings, the query, one equilibrium and the
result, and the evaluator of x(q), its Jacobian, g(q) and ∂g/∂q the search calls.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from uosc_ros.errors import ConfigError
from uosc_ros.model import RobotModel

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


class EquilibriumKind(enum.Enum):
    """How the failed joints sit in an equilibrium (see the module docstring)."""

    HANGING = 'hanging'
    ON_STOP = 'on_stop'
    NEUTRAL = 'neutral'
    INVERTED = 'inverted'

    @property
    def stable(self) -> bool:
        """Whether the equilibrium holds without active stabilisation through the coupling."""
        return self is not EquilibriumKind.INVERTED


@dataclass(frozen=True)
class EquilibriumSettings:
    """Margins and search effort of :class:`EquilibriumFinder`."""

    position_margin: float = 0.1  # [rad] actuated joints from their limits
    passive_margin: float = 0.05  # [rad] a free failed joint from its stops
    torque_fraction: float = 0.8  # |g_a| ≤ this × effort limit
    stop_torque: float = 0.2  # [N·m] τ_s, the least push of a stop that holds a failed joint
    distance_weight: float = 1e-6  # ρ [m²/rad²]
    reach_tolerance: float = 0.003  # [m] hand errors this close to e* reach equally well
    stiffness_tol: float = 1e-3  # [N·m/rad]
    gravity_tol: float = 1e-10  # [N·m] |g_U| after polishing
    passive_grid: int = 6  # starts with the failed joint swept over its range
    random_starts: int = 6  # random neighbours of q_c
    neighbourhood: float = 0.4  # [rad] standard deviation of the random starts
    stops: bool = True  # also look for equilibria with a failed joint on a stop
    max_iterations: int = 200
    seed: int = 0

    def validate(self) -> EquilibriumSettings:
        if min(self.position_margin, self.passive_margin, self.stop_torque) < 0.0:
            raise ConfigError('equilibrium: margins must be >= 0')
        if not 0.0 < self.torque_fraction <= 1.0:
            raise ConfigError('equilibrium: torque_fraction must be in (0, 1]')
        if self.distance_weight <= 0.0 or self.max_iterations < 1:
            raise ConfigError('equilibrium: need distance_weight > 0 and max_iterations >= 1')
        return self


@dataclass(frozen=True)
class EquilibriumQuery:
    """What to find an equilibrium for: failed joints, hand target (None: any), current q."""

    unactuated: np.ndarray  # bool (k,)
    q_current: np.ndarray  # [rad] (k,)
    target: np.ndarray | None = None  # [m] (3,)


@dataclass(frozen=True)
class Equilibrium:
    """One static equilibrium (every array a copy)."""

    q: np.ndarray  # [rad] (k,)
    hand_error: float  # [m] ‖x(q) − x*‖ (0 without a target)
    distance: float  # [rad] ‖q − q_c‖
    kind: EquilibriumKind
    stiffness: np.ndarray  # K = ∂g_U/∂q_U [N·m/rad] (u, u)
    gravity_torque: np.ndarray  # g(q) [N·m] (k,): the actuated joints' holding torque
    stops: np.ndarray  # int8 (k,): +1/−1 failed joint on its upper/lower stop, else 0
    orientation_error: float = float('nan')  # [rad] |log₃(R_d R(q)ᵀ)| when R_d was given


@dataclass(frozen=True)
class EquilibriumResult:
    """The chosen equilibrium and the distinct feasible candidates (chosen first)."""

    best: Equilibrium | None  # None: no start converged to a feasible equilibrium
    candidates: tuple[Equilibrium, ...] = field(default_factory=tuple)
    solve_time: float = 0.0  # [s]
    starts: int = 0

    @property
    def e_star(self) -> float:
        """Best reachable hand error e* [m] (inf when nothing was found)."""
        if not self.candidates:
            return float('inf')
        return min(c.hand_error for c in self.candidates)


class Evaluator:
    """x(q), its Jacobian, g(q) and ∂g/∂q, computed once per q (SLSQP asks repeatedly)."""

    def __init__(self, model: RobotModel) -> None:
        self.model, self.data = model.model, model.model.createData()
        self.frame = model.ee_frame_id
        self._q: np.ndarray | None = None
        self.x = np.zeros(3)
        self.jac = np.zeros((3, model.nv))
        self.rotation = np.eye(3)
        self.jac_angular = np.zeros((3, model.nv))  # ω = J_ω q̇, world frame
        self.g = np.zeros(model.nv)
        self.dg = np.zeros((model.nv, model.nv))

    def at(self, q: np.ndarray) -> Evaluator:
        if self._q is None or not np.array_equal(q, self._q):
            m, d = self.model, self.data
            jac = pin.computeFrameJacobian(m, d, q, self.frame, _LWA)
            self.jac[:], self.jac_angular[:] = jac[:3], jac[3:]
            self.x[:] = d.oMf[self.frame].translation
            self.rotation[:] = d.oMf[self.frame].rotation
            self.g[:] = pin.computeGeneralizedGravity(m, d, q)
            self.dg[:] = pin.computeGeneralizedGravityDerivatives(m, d, q)
            self._q = np.array(q, dtype=float)
        return self
