"""The controller core: one call per tick from measured (q, q̇) to a safe torque command.

Both the ROS node and the offline experiment runner drive this class, so what is tested
offline is what runs on the robot. Modes:

- ``gravity``: Γ = Sᵀ S̄ᵀ(b̂ + ĝ) only (the free-swing experiment of Fig. 2);
- ``osc``: eq. 16 with ẍ* of eq. 11;
- ``qp``: eq. 28–31, the amended reference ẍ′ substituted into eq. 16 (``uosc_ros.qp``);
- ``dynamics_qp``: one QP over q̈ with the under-actuation as an equality and joint and
  torque limits (``uosc_ros.dynamics_qp``), beyond the paper.

Whatever the mode, the returned torque is finite, inside the torque limits, and exactly
zero on un-actuated joints.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from uosc_ros import _kernels
from uosc_ros.config import MODES, ControllerConfig
from uosc_ros.errors import ConfigError, MalformedInputError
from uosc_ros.model import RobotModel, RobotState
from uosc_ros.osc import Actuation, Decomposition, OscTerms, UnderactuatedOsc

if TYPE_CHECKING:
    from uosc_ros.fault_plan import FaultPlanner, JointPlan, ReactionChoice
    from uosc_ros.reaction_worker import Reaction

SAFE_DAMPING = 10.0  # [1/s] acceleration-level joint damping of the safe torque


@dataclass(frozen=True)
class TaskTarget:
    """Desired end-effector position, velocity, acceleration in the base frame [m, m/s, m/s²]."""

    x: np.ndarray
    xd: np.ndarray = field(default_factory=lambda: np.zeros(3))
    xdd: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self) -> None:
        # The compiled tick takes contiguous float64 vectors of length 3.
        for name in ('x', 'xd', 'xdd'):
            value = np.ascontiguousarray(getattr(self, name), dtype=float)
            if value.shape != (3,):
                raise MalformedInputError(f'target {name} must have 3 entries, got {value.shape}')
            object.__setattr__(self, name, value)


class ReactionSource(Protocol):
    """Where a core gets its fault reactions from when it must not compute them in the
    tick (``uosc_ros.reaction_worker.ReactionWorker`` in the node); none of the calls may
    block."""

    def observe(
        self, q: np.ndarray, v: np.ndarray, x: np.ndarray, posture: np.ndarray | None, stamp: float
    ) -> None: ...

    def request(
        self,
        q: np.ndarray,
        v: np.ndarray,
        x: np.ndarray,
        posture: np.ndarray | None,
        unactuated: np.ndarray,
        stamp: float,
    ) -> Reaction | None: ...

    def poll(
        self,
        q: np.ndarray,
        v: np.ndarray,
        x: np.ndarray,
        posture: np.ndarray | None,
        unactuated: np.ndarray,
        stamp: float,
    ) -> Reaction | None: ...


class TaskSolver(Protocol):
    """What ``qp`` and ``dynamics_qp`` modes plug in: a torque for the tick, never raising."""

    def solve(
        self,
        state: RobotState,
        terms: OscTerms,
        x_dd_ref: np.ndarray,
        q_dd_null: np.ndarray,
    ) -> Any: ...


@dataclass
class ControlOutput:
    """Everything one tick produced; ``tau`` is what may be sent to the arm."""

    tau: np.ndarray  # [N·m] (k,) finite, within limits, zero on un-actuated joints
    x_dd_ref: np.ndarray  # ẍ* of eq. 11 [m/s²]
    x_dd_cmd: np.ndarray  # the reference used in eq. 16 (ẍ′ in qp mode) [m/s²]
    decomposition: Decomposition
    x: np.ndarray  # measured end-effector position [m]
    x_des: np.ndarray  # its reference [m]
    mode: str
    saturated: bool  # some raw torque exceeded its limit and was clipped
    status: str  # 'ok', or why a fallback was used
    solution: Any = None  # the QP solution object in qp / dynamics_qp modes
    task_condition: float = 1.0
    compute_time: float = 0.0  # [s]
    plan_active: bool = False  # dynamics_qp tracked a fault plan this tick


def safe_torque(
    state: RobotState, actuation: Actuation, lower: np.ndarray, upper: np.ndarray
) -> np.ndarray:
    """Gravity compensation plus joint damping on actuated joints, clipped to limits.

    Γ_i = g_i − A_ii · SAFE_DAMPING · q̇_i on actuated joints, 0 on the others: the safe
    state of the package (documented in docs/reliability.md).
    """
    tau = state.g - np.diag(state.A) * SAFE_DAMPING * state.v
    tau[actuation.unactuated] = 0.0
    np.clip(tau, lower, upper, out=tau)
    tau[actuation.unactuated] = 0.0
    return tau


class ControllerCore:
    """Model, actuation and control law of one arm; call :meth:`step` once per tick."""

    def __init__(self, config: ControllerConfig, model: RobotModel | None = None) -> None:
        self.config = config.validate()
        self.model = model or RobotModel(
            config.resolved_urdf(), config.ee_frame, list(config.joints), task='position'
        )
        k = self.model.nv
        self.state = self.model.new_state()
        self.osc = UnderactuatedOsc(rcond=config.rcond)
        self.actuation = Actuation.full(k)
        effort = self.model.limits.effort
        self.torque_lower = np.array(config.torque_lower or -effort, dtype=float)
        self.torque_upper = np.array(config.torque_upper or effort, dtype=float)
        if np.any(self.torque_lower > 0.0) or np.any(self.torque_upper < 0.0):
            raise ConfigError('torque limits must contain zero (a failed joint gets 0 N·m)')
        self.posture = np.array(config.posture, dtype=float) if config.posture else None
        self.mode = config.mode
        self._solvers: dict[str, TaskSolver] = {}
        self._terms: OscTerms | None = None  # per-actuation workspace of the OSC terms
        # The fault plan (dynamics_qp with fault_plan): planned once per new set of failed
        # joints; ``target_preview`` gives the target at a future time when the caller knows
        # the reference ahead (the runner), else the current target is held.
        self.plan: JointPlan | None = None
        self.choice: ReactionChoice | None = None  # how the last fault's reaction was chosen
        self.reaction_time: float | None = None  # [s] wall time of the last plan_fault
        self.target_preview: Callable[[float], TaskTarget] | None = None
        self._planner: FaultPlanner | None = None
        self._rollout_core: ControllerCore | None = None
        self._planned_for: bytes | None = None
        # The live node's source of reactions (a worker process, see uosc_ros.reaction_worker);
        # None: plan_fault runs here, in the tick that sees the failure (the offline runner).
        self.reaction_source: ReactionSource | None = None
        self.chosen: JointPlan | None = None  # the plan chosen for this failure (``plan``
        # is the one tracked this tick: it ends when a failed joint rests on its stop)
        self._awaiting = False  # a requested reaction has not come yet
        self._plan_ref = np.zeros((3, k))  # q, q̇, q̈ of the plan at this tick
        self.warm_up()

    # -- configuration at run time -------------------------------------------------------

    def set_fault_mask(self, mask: np.ndarray | list[float]) -> bool:
        """Apply a fault mask (1.0 = un-actuated); return True when it changed anything.

        :raises MalformedInputError: wrong length or values other than 0 and 1; the
            current actuation is kept.
        """
        new = Actuation.from_mask(mask, self.model.nv)
        changed = not np.array_equal(new.unactuated, self.actuation.unactuated)
        self.actuation = new
        return changed

    def set_mode(self, mode: str) -> None:
        """Switch the control law; the solver of a QP mode is built on first use."""
        if mode not in MODES:
            raise ConfigError(f'mode must be one of {MODES}, got {mode!r}')
        self.mode = mode

    def solver(self, mode: str) -> TaskSolver:
        """The (cached) solver object of a QP mode."""
        if mode not in self._solvers:
            k = self.model.nv
            if mode == 'qp':
                from uosc_ros.qp import TaskQp

                self._solvers[mode] = TaskQp(self.config, k, self.torque_lower, self.torque_upper)
            elif mode == 'dynamics_qp':
                from uosc_ros.dynamics_qp import DynamicsQp

                self._solvers[mode] = DynamicsQp(
                    self.config, self.model, self.torque_lower, self.torque_upper
                )
            else:
                raise ConfigError(f'mode {mode!r} has no QP solver')
        return self._solvers[mode]

    def warm_up(self) -> None:
        """Run every mode once on a dummy state, then forget it.

        The first call of each compiled kernel compiles it (or loads it from the on-disk
        cache): seconds on a fresh install. Doing it here keeps that stall out of the 1 kHz
        loop. The state, posture and actuation are restored afterwards.
        """
        limits = self.model.limits
        q = np.clip(np.zeros(self.model.nv), limits.lower, limits.upper)
        posture, mode = self.posture, self.mode
        modes = list(MODES)  # all of them: a mode switch at run time must not stall either
        try:
            k = self.model.nv
            knots = np.zeros((2, k))
            _kernels.plan_reference(  # the fault plan's kernel, first used at a failure
                0.0, 0.0, 1.0, knots, knots, knots[:1], q, q, 0.0, 0.0, *np.zeros((4, k))
            )
            for warm_mode in modes:
                self.mode = warm_mode
                self.step(q, np.zeros(self.model.nv), TaskTarget(self.model.ee_position(q)))
        finally:
            self.posture, self.mode = posture, mode
            self.state = self.model.new_state()  # no measurement seen yet: A = I, g = 0

    # -- the tick -----------------------------------------------------------------------

    def update_state(self, q: np.ndarray, v: np.ndarray, stamp: float = 0.0) -> RobotState:
        """Fill the model state from a measurement; raises ``MalformedInputError``."""
        self.model.update(self.state, q, v, stamp)
        if self.posture is None:
            self.posture = np.array(q, dtype=float)
        return self.state

    def step(
        self, q: np.ndarray, v: np.ndarray, target: TaskTarget, stamp: float = 0.0
    ) -> ControlOutput:
        """Compute the torque for measured (q, q̇) and a task target.

        :raises MalformedInputError: q or q̇ of the wrong length or not finite.
        """
        t0 = time.perf_counter()
        state = self.update_state(q, v, stamp)
        cfg = self.config
        actuation = self.actuation
        terms = self._terms = self.osc.terms(state, actuation, self._terms)
        x_dd_ref = np.empty(3)
        q_dd_null = np.empty(state.nv)
        assert self.posture is not None
        _kernels.references(
            cfg.kp,
            cfg.kv,
            state.x,
            state.xd,
            target.x,
            target.xd,
            target.xdd,
            cfg.kpj,
            cfg.kvj,
            state.q,
            state.v,
            self.posture,
            x_dd_ref,
            q_dd_null,
        )
        status = 'ok'
        solution = None
        x_dd_cmd = x_dd_ref
        plan = self._fault_plan(state, target, stamp) if cfg.fault_plan else None
        if plan is not None:
            ref = self._plan_ref
            _kernels.plan_reference(
                stamp, plan.t0, plan.dt, plan.q, plan.v, plan.a, state.q, state.v,
                cfg.fault_plan_kp, cfg.fault_plan_kd, ref[0], ref[1], ref[2], q_dd_null,
            )  # fmt: skip
        if actuation.n_actuated < self.model.task_dim:
            # Too few actuated joints for the task: drop it, hold what can be held.
            x_dd_ref[:] = 0.0
            raw = safe_torque(state, actuation, self.torque_lower, self.torque_upper)
            status = 'task_dropped'
        elif self.mode == 'gravity':
            x_dd_ref[:] = 0.0
            raw = terms.bias_torque.copy()
        elif self.mode == 'osc':
            raw = self.osc.torque(terms, x_dd_ref, q_dd_null)
        else:
            solver = self.solver(self.mode)
            if self.mode == 'dynamics_qp':
                weight = cfg.fault_plan_weight if plan is not None else cfg.posture_weight
                solver.posture_weight = weight  # type: ignore[attr-defined]
            solution = solver.solve(state, terms, x_dd_ref, q_dd_null)
            if plan is not None and str(solution.status).endswith(':stop_contact'):
                # A failed joint rests on its stop, which holds it: the plan (made without
                # stops) is over; the QP's own posture task takes the arm from here.
                self.plan = None
            raw = np.asarray(solution.tau, dtype=float)
            if getattr(solution, 'x_dd', None) is not None:
                x_dd_cmd = np.asarray(solution.x_dd, dtype=float)
            if not getattr(solution, 'found', True):
                status = 'qp_fallback:' + str(getattr(solution, 'status', 'unknown'))
        tau = np.empty(state.nv)
        finite, saturated = _kernels.clip_torque(
            raw, self.torque_lower, self.torque_upper, actuation.unactuated, tau
        )
        if not finite:
            raw = safe_torque(state, actuation, self.torque_lower, self.torque_upper)
            status = 'non_finite_torque'
            _, saturated = _kernels.clip_torque(
                raw, self.torque_lower, self.torque_upper, actuation.unactuated, tau
            )
        decomposition = self.osc.decompose(state, terms, x_dd_cmd, tau)
        return ControlOutput(
            tau=tau,
            x_dd_ref=x_dd_ref,
            x_dd_cmd=x_dd_cmd,
            decomposition=decomposition,
            x=state.x.copy(),
            x_des=target.x,
            mode=self.mode,
            saturated=saturated,
            status=status,
            solution=solution,
            task_condition=terms.task_condition,
            compute_time=time.perf_counter() - t0,
            plan_active=plan is not None,
        )

    def _fault_plan(self, state: RobotState, target: TaskTarget, stamp: float) -> JointPlan | None:
        """The plan to track this tick: chosen on the first tick of a new failure (here, or
        by ``reaction_source`` as soon as it answers)."""
        una = self.actuation.unactuated
        source = self.reaction_source
        if self.mode != 'dynamics_qp' or not una.any():
            self.plan, self.chosen, self._planned_for, self._awaiting = None, None, None, False
            if source is not None and self.mode == 'dynamics_qp':
                source.observe(state.q, state.v, target.x, self.posture, stamp)
            return None
        key = una.tobytes()
        if key != self._planned_for:
            self._planned_for = key
            self.plan, self.chosen, self.choice = None, None, None
            if source is None:
                start = time.perf_counter()
                self.plan = self.chosen = self.plan_fault(state.q, state.v, target, stamp)
                self.reaction_time = time.perf_counter() - start
                return self.plan
            self._awaiting = True
            self._take(source.request(state.q, state.v, target.x, self.posture, una, stamp))
        elif self._awaiting and source is not None:
            self._take(source.poll(state.q, state.v, target.x, self.posture, una, stamp))
        return self.plan

    @property
    def reaction_pending(self) -> bool:
        """A failure's reaction was asked of ``reaction_source`` and has not come yet."""
        return self._awaiting

    def _take(self, reaction: Reaction | None) -> None:
        if reaction is not None:
            self.plan = self.chosen = reaction.plan
            self.choice = reaction.choice
            self.reaction_time = reaction.compute_time
            self._awaiting = False

    def plan_fault(
        self, q: np.ndarray, v: np.ndarray, target: TaskTarget, stamp: float
    ) -> JointPlan | None:
        """Plan the reaction to the current failure from (q, q̇) at ``stamp``.

        Solves the fault plan; then, with ``fault_plan_select``, rolls out both reactions
        on the model for the plan's horizon — the QP tracking the plan, and the QP alone —
        and keeps the plan only if its predicted RMS hand error is below ``fault_plan_gain``
        times the QP's (``self.choice`` records both): the QP alone is the default, and the
        plan, from a coarser model of the dynamics, has to earn its place. Returns None, the
        QP alone, when that wins or the solve fails.
        """
        from uosc_ros.fault_plan import (
            FaultPlanner,
            FaultPlanSettings,
            ReactionChoice,
            rollout_error,
        )

        cfg = self.config
        if self._planner is None:
            settings = FaultPlanSettings(
                horizon=cfg.fault_plan_horizon,
                dt=cfg.fault_plan_dt,
                integrator=cfg.fault_plan_integrator,
                max_iterations=int(cfg.fault_plan_iterations),
            )
            self._planner = FaultPlanner(self.model, settings)
        planner = self._planner
        held = TaskTarget(target.x)
        preview = self.target_preview or (lambda t: held)
        times = stamp + planner.settings.dt * np.arange(planner.n_knots + 1)
        targets = np.array([preview(float(t)).x for t in times])
        self.choice = None
        try:
            plan = planner.plan(q, v, targets, self.actuation.unactuated, t0=stamp)
        except (ValueError, RuntimeError):
            return None
        if not cfg.fault_plan_select:
            return plan
        start = time.perf_counter()
        if self._rollout_core is None:
            self._rollout_core = ControllerCore(replace(cfg, mode='dynamics_qp'), self.model)
        rollout = self._rollout_core
        rollout.set_fault_mask(self.actuation.as_mask())
        rollout.posture = None if self.posture is None else self.posture.copy()
        errors = []
        for candidate in (plan, None):
            rollout.plan, rollout._planned_for = candidate, self.actuation.unactuated.tobytes()
            errors.append(rollout_error(rollout, q, v, preview, stamp, planner.settings.horizon))
        self.choice = ReactionChoice(
            errors[0] < cfg.fault_plan_gain * errors[1],
            errors[0],
            errors[1],
            time.perf_counter() - start,
        )
        return plan if self.choice.use_plan else None

    def safe_torque(self) -> np.ndarray:
        """The safe command for the last state (see :func:`safe_torque`)."""
        return safe_torque(self.state, self.actuation, self.torque_lower, self.torque_upper)
