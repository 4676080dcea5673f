"""The controller core: one call per tick from measured (q, q̇) to a safe torque command.

Both the ROS node and the offline experiments drive this class, so what is tested offline
is what runs on the robot. One tick (:meth:`ControllerCore.step`)::

    RobotModel.update        A, b, g, J, J̇q̇, x (Pinocchio)
    UnderactuatedOsc.terms   eq. 4–14 and ẍ_u2
    task_accelerations       ẍ* (eq. 11), q̈₀ (null space), or a fault plan's q̈₀
    law.solve                gravity | osc (eq. 16) | qp (eq. 28–31) | dynamics_qp
    guard_torque             finite, within limits, exactly 0 on un-actuated joints
    decompose                eq. 25 for the reference used and the torque sent

Whatever the mode, the returned torque is finite, inside the torque limits, and exactly
zero on un-actuated joints. Fault reactions (``dynamics_qp`` with ``fault_plan.enabled``)
come from the :class:`~uosc_ros.core.reaction.ReactionSource` the core holds; a recovery
plan's feedback law (``fault_plan.kind: recovery``) is tracked by its own dynamics QP
(:class:`~uosc_ros.core.plan_tracking.PlanTracker`) instead of the mode's law.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from uosc_ros import jit
from uosc_ros.config import ControllerConfig, FaultPlanKind, Mode, TaskSpace
from uosc_ros.config.changes import check_runtime_changes
from uosc_ros.core.failure_reactions import FailureReactions, ReactionStatus
from uosc_ros.core.guard import guard_torque
from uosc_ros.core.laws import ControlLaw, Eq16Law, GravityLaw
from uosc_ros.core.plan_tracking import PlanTracker
from uosc_ros.core.reaction import NoReactions, ReactionQuery, ReactionSource, plan_reference
from uosc_ros.core.task_rows import MaskedRows
from uosc_ros.dynamics_qp.solver import DynamicsQp, DynamicsQpSolution
from uosc_ros.errors import ConfigError
from uosc_ros.model import RobotModel
from uosc_ros.osc.kernels import task_accelerations
from uosc_ros.osc.terms import OscTerms, UnderactuatedOsc
from uosc_ros.safe import safe_torque
from uosc_ros.task_qp.solver import TaskQp
from uosc_ros.task_space import POSE_ROWS, POSITION_ROWS, PoseReference, position_rows
from uosc_ros.types import (
    Actuation,
    ControlOutput,
    RobotState,
    SolveResult,
    SolveStatus,
    TaskTarget,
    TickStatus,
)


class ControllerCore:
    """Model, actuation and control laws of one arm; call :meth:`step` once per tick.

    :param config: the controller's configuration.
    :param model: an existing model of the same arm (shared, e.g. by rollouts); built from
        ``config`` otherwise.
    :param reactions: where fault reactions come from (default: none, the QP alone).
    """

    def __init__(
        self,
        config: ControllerConfig,
        model: RobotModel | None = None,
        reactions: ReactionSource | None = None,
    ) -> None:
        self.config = config
        space = config.task.space
        self.model = model or RobotModel(
            config.resolved_urdf(), config.ee_frame, list(config.joints), task=space.value
        )
        if self.model.task_dim < space.rows:
            raise ConfigError(f'the model has {self.model.task_dim} task rows, task.space '
                              f'{space} needs {space.rows}')  # fmt: skip
        k = self.model.nv
        # The model fills the pose state (6 rows in ``pose``); ``state`` is its position
        # rows (views of the same arrays), what the detector, the supervisor and the fault
        # reactions read, and the task of every tick with a failed joint.
        self.pose_state = self.model.new_state()
        self.state = position_rows(self.pose_state)
        self._pose = space is TaskSpace.POSE
        self._pose_ref = PoseReference()
        # ``task.rows`` a strict subset of the pose: the laws run on those rows alone.
        rows = config.task.indices
        self._masked = MaskedRows(self.pose_state, rows) if config.task.masked else None
        self._pose_x_dd = np.zeros(POSE_ROWS)  # eq. 11 on all six rows, for a masked task
        self.osc = UnderactuatedOsc(rcond=config.osc.rcond)
        self.actuation = Actuation.full(k)
        self.torque_lower, self.torque_upper = self.torque_limits(config)
        osc = config.osc
        self.posture = np.array(osc.posture, dtype=float) if osc.posture else None
        self.laws = self._build_laws(POSITION_ROWS)
        # The pose task's own QPs (its 6 rows or those of ``task.rows``), used while every
        # joint is actuated.
        self.pose_laws = self._build_laws(rows) if self._pose else self.laws
        self._use_mode(config.mode)
        self.failure_reactions = FailureReactions(reactions or NoReactions())
        self.plan_tracker: PlanTracker | None = None  # a recovery plan's feedback law
        if config.fault_plan.enabled and config.fault_plan.kind is FaultPlanKind.RECOVERY:
            self.plan_tracker = PlanTracker(
                config.dynamics_qp, self.model, self.torque_lower, self.torque_upper
            )
        # Preallocated per tick: the kernels' grouped arguments and the plan's reference.
        self._terms: OscTerms | None = None  # per-actuation workspace of the OSC terms
        self._gains = self._task_gains(config)
        plan = config.fault_plan
        self._plan_gains = (float(plan.kp), float(plan.kd))
        self._plan_ref = np.zeros((3, k))  # q, q̇, q̈ of the plan at this tick
        self._measured = (self.state.x, self.state.xd, self.state.q, self.state.v)
        pose_ref = self._pose_ref
        self._pose_measured = (pose_ref.x, self.pose_state.xd, self.state.q, self.state.v)
        self._pose_wanted = (pose_ref.x_des, pose_ref.xd_des, pose_ref.xdd_des)
        self._reactions_on = config.fault_plan.enabled
        self._query = ReactionQuery(self.state.q, self.state.v, np.zeros(3), None,
                                    self.actuation.unactuated, 0.0)  # fmt: skip
        self.warm_up_report: jit.WarmUpReport | None = None  # set by warm_up

    def _build_laws(self, rows: int | tuple[int, ...]) -> dict[Mode, ControlLaw]:
        """The four laws for a task of n rows or of the pose rows selected (the QPs are
        sized by it)."""
        config = self.config
        return {
            Mode.GRAVITY: GravityLaw(),
            Mode.OSC: Eq16Law(self.osc),
            Mode.QP: TaskQp(config.task_qp, self.torque_lower, self.torque_upper, rows=rows),
            Mode.DYNAMICS_QP: DynamicsQp(
                config.dynamics_qp, self.model, self.torque_lower, self.torque_upper, rows=rows
            ),
        }

    @staticmethod
    def _task_gains(config: ControllerConfig) -> tuple[np.ndarray, np.ndarray, float, float]:
        """The compiled eq. 11's gains: k_p and k_v per task row (position, then
        orientation), k_pj and k_vj of the null-space task."""
        osc, task = config.osc, config.task
        kp = np.array([osc.kp] * 3 + [task.kp_orientation] * 3, dtype=float)
        kv = np.array([osc.kv] * 3 + [task.kv_orientation] * 3, dtype=float)
        return (kp, kv, float(osc.kpj), float(osc.kvj))

    def _all_laws(self) -> list[dict[Mode, ControlLaw]]:
        return [self.laws] if self.pose_laws is self.laws else [self.laws, self.pose_laws]

    # -- configuration at run time -------------------------------------------------------

    @property
    def reactions(self) -> ReactionSource:
        """Where fault reactions come from."""
        return self.failure_reactions.source

    def set_reaction_source(self, source: ReactionSource) -> None:
        """Take reactions from ``source`` from the next tick on (the current one is asked
        again if a joint has failed)."""
        self.failure_reactions = FailureReactions(source)

    def set_fault_mask(self, mask: np.ndarray | list[float]) -> bool:
        """Apply a fault mask (1.0 = un-actuated); return True when it changed anything.

        :raises MalformedInputError: wrong length or values other than 0 and 1; the
            current actuation is kept.
        """
        new = Actuation.from_mask(mask, self.model.nv)
        changed = not np.array_equal(new.unactuated, self.actuation.unactuated)
        self.actuation = new
        self._query.unactuated = new.unactuated
        return changed

    def torque_limits(self, config: ControllerConfig) -> tuple[np.ndarray, np.ndarray]:
        """Γ_lb, Γ_ub [N·m] (k,) of ``config`` for this arm (empty: the URDF's effort limits).

        :raises ConfigError: the wrong number of entries, or limits that exclude zero.
        """
        effort = self.model.limits.effort
        lower = np.array(config.torque_lower or -effort, dtype=float)
        upper = np.array(config.torque_upper or effort, dtype=float)
        if lower.shape != effort.shape or upper.shape != effort.shape:
            raise ConfigError(f'torque limits must have {effort.size} entries')
        if np.any(lower > 0.0) or np.any(upper < 0.0):
            raise ConfigError('torque limits must contain zero (a failed joint gets 0 N·m)')
        return lower, upper

    def reconfigure(self, config: ControllerConfig) -> list[str]:
        """Take ``config`` from the next tick on: it may differ from the current
        configuration only in the fields marked ``runtime`` (gains of eq. 11 and the null
        space, task weights, torque limits and the box of eq. 31, the mode).

        Everything is checked before anything changes, so a refused configuration leaves
        the core as it was; the laws keep their solvers and warm starts (a large change,
        e.g. of the torque limits, can cost proxsuite a tick or two of fallback while it
        converges, as at a start). Returns the names of the changed fields.

        :raises ConfigError: a read-only field changed, or limits that do not fit the arm.
        """
        changed = self.check_reconfigure(config)
        lower, upper = self.torque_limits(config)
        # Nothing below can fail: every value was validated above or by the config itself.
        for laws in self._all_laws():
            task_qp, dynamics_qp = laws[Mode.QP], laws[Mode.DYNAMICS_QP]
            assert isinstance(task_qp, TaskQp) and isinstance(dynamics_qp, DynamicsQp)
            task_qp.reconfigure(config.task_qp, lower, upper)
            dynamics_qp.reconfigure(config.dynamics_qp, lower, upper)
        if self.plan_tracker is not None:
            self.plan_tracker.reconfigure(config.dynamics_qp, lower, upper)
        np.copyto(self.torque_lower, lower)  # in place: the supervisor holds these arrays
        np.copyto(self.torque_upper, upper)
        self._gains = self._task_gains(config)
        self._use_mode(config.mode)
        self.config = config
        return changed

    def check_reconfigure(self, config: ControllerConfig) -> list[str]:
        """The names of the fields :meth:`reconfigure` would change to take ``config``;
        nothing is changed.

        :raises ConfigError: what :meth:`reconfigure` would refuse.
        """
        changed = check_runtime_changes(self.config, config)
        self.torque_limits(config)
        return changed

    def set_mode(self, mode: Mode | str) -> None:
        """Switch the control law (every law is built at construction, and warm after
        :meth:`warm_up`); the configuration's ``mode`` follows. A string (a caller's
        input) is parsed.

        :raises ConfigError: unknown mode.
        """
        mode = Mode.parse(mode, 'mode')
        self._use_mode(mode)
        if self.config.mode is not mode:
            self.config = dataclasses.replace(self.config, mode=mode)

    def _use_mode(self, mode: Mode) -> None:
        """The mode, its law and what the tick asks of it, resolved once per change."""
        self.mode = mode
        self._law = self.laws[mode]
        self._pose_law = self.pose_laws[mode]
        self._gravity = mode is Mode.GRAVITY  # no task acceleration
        self._dynamics_qp = mode is Mode.DYNAMICS_QP  # fault reactions take effect

    def warm_up(self) -> jit.WarmUpReport:
        """Compile (or load) every kernel, ready the dynamics QPs' solvers, then forget every
        solver's warm start; call once after building, before the first tick.

        The first call of a compiled kernel compiles it or loads it from the on-disk cache
        (seconds on a fresh install), and a QP backend's first solve sets it up (ms); doing
        both here keeps those stalls out of the 1 kHz loop. The construction does neither.
        """
        report = jit.warm_up()
        for laws in self._all_laws():
            dynamics_qp = laws[Mode.DYNAMICS_QP]
            assert isinstance(dynamics_qp, DynamicsQp)
            dynamics_qp.warm_up()
        if self.plan_tracker is not None:
            self.plan_tracker.warm_up()
        for laws in self._all_laws():
            for law in laws.values():
                law.reset()
        if self.plan_tracker is not None:
            self.plan_tracker.reset()
        self.warm_up_report = report
        return report

    @property
    def reaction_status(self) -> ReactionStatus:
        """The current failure's reaction (see :class:`ReactionStatus`)."""
        return self.failure_reactions.status

    # -- the tick -----------------------------------------------------------------------

    def update_state(self, q: np.ndarray, v: np.ndarray, stamp: float = 0.0) -> RobotState:
        """Fill the model state from a measurement; raises ``MalformedInputError``."""
        self.model.update(self.pose_state, q, v, stamp)
        self.state.stamp = stamp  # the position rows' view (a float of its own)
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
        self.update_state(q, v, stamp)
        actuation = self.actuation
        k = self.model.nv
        # The pose task while every joint is actuated; the position rows otherwise.
        pose = self._pose and actuation.n_actuated == k
        masked = self._masked if pose else None
        state = self.pose_state if pose else self.state
        if masked is not None:
            state = masked.fill()  # the rows of ``task.rows``
        law = self._pose_law if pose else self._law
        terms = self._terms = self.osc.terms(state, actuation, self._terms)
        rows = state.J.shape[0]
        x_dd_ref, q_dd_null = np.empty(rows), np.empty(k)
        assert self.posture is not None
        out = (x_dd_ref, q_dd_null)
        if pose:
            self._pose_ref.fill(state.x, state.rotation, target)
            measured, wanted = self._pose_measured, self._pose_wanted
        else:
            measured, wanted = self._measured, (target.x, target.xd[:3], target.xdd[:3])
        if masked is None:
            task_accelerations(self._gains, measured, wanted, self.posture, out)
        else:  # eq. 11 on the six rows, then the task's
            six = self._pose_x_dd
            task_accelerations(self._gains, measured, wanted, self.posture, (six, q_dd_null))
            np.take(six, masked.indices, out=x_dd_ref)
        plan = recovery_plan = None
        if self._reactions_on:
            query = self._query
            query.x, query.posture, query.stamp = target.x, self.posture, stamp
            plan = self.failure_reactions.update(query, self._dynamics_qp)
            recovery_plan = (
                self.failure_reactions.recovery_plan if self.plan_tracker is not None else None
            )
        if plan is not None:
            ref = self._plan_ref
            plan_reference(stamp, plan.kernel_plan, (state.q, state.v), self._plan_gains,
                           (ref[0], ref[1], ref[2], q_dd_null))  # fmt: skip
        status = TickStatus.OK
        if actuation.n_actuated < rows:
            # Too few actuated joints for the task: drop it, hold what can be held.
            x_dd_ref[:] = 0.0
            raw = safe_torque(state, actuation, self.torque_lower, self.torque_upper)
            solution = SolveResult(raw, raw, x_dd_ref, SolveStatus.FALLBACK, 'task_dropped')
            status = TickStatus.TASK_DROPPED
        else:
            if self._gravity:
                x_dd_ref[:] = 0.0
            weight = self.config.fault_plan.weight if plan is not None else None
            if recovery_plan is not None and self.plan_tracker is not None:
                # A recovery plan's feedback law through the tracker's dynamics QP.
                tracked = self.plan_tracker.track(recovery_plan, stamp, state, terms)
                assert tracked.solution is not None  # track always solves (direct() does not)
                solution = tracked.solution
            else:
                solution = law.solve(state, terms, x_dd_ref, q_dd_null, weight)
            if (
                (plan is not None or recovery_plan is not None)
                and isinstance(solution, DynamicsQpSolution)
                and solution.stop_contact
            ):
                # A failed joint rests on its stop, which holds it: the plan (made without
                # stops) is over; the QP's own posture task takes the arm from here.
                self.failure_reactions.end_plan()
            if not solution.found:
                status = TickStatus.SOLVER_FALLBACK
        tau = np.empty(k)
        limits = (self.torque_lower, self.torque_upper)
        finite, saturated = guard_torque(
            solution.tau, solution.tau_raw, limits, actuation.unactuated, tau
        )
        tau_raw = solution.tau_raw
        if not finite:
            status = TickStatus.NON_FINITE_TORQUE
            tau_raw = safe_torque(state, actuation, self.torque_lower, self.torque_upper)
            _, saturated = guard_torque(tau_raw, tau_raw, limits, actuation.unactuated, tau)
        x_dd_cmd = solution.x_dd
        decomposition = self.osc.decompose(state, terms, x_dd_cmd, tau)
        if masked is not None:  # handed out on the six pose rows (core.task_rows)
            decomposition = masked.decomposition(decomposition, tau)
            x_dd_ref, x_dd_cmd = masked.expand(x_dd_ref), masked.expand(x_dd_cmd)
        return ControlOutput(
            tau=tau,
            tau_raw=tau if status is TickStatus.TASK_DROPPED else tau_raw,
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
            plan_active=plan is not None or recovery_plan is not None,
        )

    def safe_torque(self) -> np.ndarray:
        """The safe command for the last state (:func:`uosc_ros.safe.safe_torque`)."""
        return safe_torque(self.state, self.actuation, self.torque_lower, self.torque_upper)
