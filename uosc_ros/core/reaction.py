"""What the core knows of fault reactions: the plan it tracks and where reactions come from.

A failure's reaction is chosen above the core (:mod:`uosc_ros.reactions`: an optimal-control
plan and rollouts that decide whether to track it). The core sees only a
:class:`ReactionSource`, which it always holds: :class:`NoReactions` when there is none, an
inline source in the offline runner, a worker process in the node, a logged one in replays.
Each tick in ``dynamics_qp`` mode the core tells the source what it sees
(:class:`ReactionQuery`); a :class:`Reaction` carries the :class:`JointPlan` to track as the
QP's posture task, or a recovery plan's feedback policy
(:class:`~uosc_ros.core.recovery_plan.RecoveryPlan`, tracked by
:class:`~uosc_ros.core.plan_tracking.PlanTracker`), or neither (the QP alone). While a
reaction is in force the source may replace it by a newer one (a re-plan from the measured
state) through :meth:`ReactionSource.refresh`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from uosc_ros.core.recovery_plan import RecoveryPlan
from uosc_ros.jit import kernel


@dataclass(frozen=True)
class JointPlan:
    """A joint trajectory sampled every ``dt`` from ``t0``: q (N+1, k), v (N+1, k), a (N, k)."""

    t0: float  # [s] time of the state it starts from
    dt: float  # [s]
    q: np.ndarray  # [rad]
    v: np.ndarray  # [rad/s]
    a: np.ndarray  # [rad/s²]
    tau: np.ndarray  # [N·m] (N, k) the planned torque (exactly 0 on the failed joints)
    unactuated: np.ndarray  # bool (k,), the failed joints it was planned for
    cost: float
    iterations: int
    solve_time: float  # [s] wall time of the solve
    converged: bool

    @property
    def t_end(self) -> float:
        return self.t0 + self.dt * (self.q.shape[0] - 1)

    @property
    def kernel_plan(self) -> tuple[float, float, np.ndarray, np.ndarray, np.ndarray]:
        """The argument ``plan`` of :func:`plan_reference`."""
        return (self.t0, self.dt, self.q, self.v, self.a)

    def sample(self, t: float, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> None:
        """Write the reference at time t into q, v, a (linear in q and v, a held per step).

        Before t0 the first sample; after the end the last posture at rest.
        """
        zero = np.zeros(q.shape[0])
        plan_reference(t, self.kernel_plan, (zero, zero), (0.0, 0.0), (q, v, a, zero.copy()))


def _plan_example() -> tuple[object, ...]:
    k, n = 7, 2
    z = np.zeros(k)
    plan = (0.0, 0.01, np.zeros((n + 1, k)), np.zeros((n + 1, k)), np.zeros((n, k)))
    return 0.0, plan, (z, z), (100.0, 20.0), (z.copy(), z.copy(), z.copy(), z.copy())


@kernel(example=_plan_example)
def plan_reference(
    t: float,
    plan: tuple[float, float, np.ndarray, np.ndarray, np.ndarray],
    measured: tuple[np.ndarray, np.ndarray],
    gains: tuple[float, float],
    out: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
) -> None:
    """A joint plan sampled at t and the posture task tracking it.

    ``plan`` = (t0, dt, q_k, q̇_k, q̈_k), ``measured`` = (q, q̇), ``gains`` = (k_p, k_d),
    ``out`` = (q_ref, q̇_ref, q̈_ref, q̈₀). (q_k, q̇_k) linear between knots, q̈_k held over a
    step; before t0 the first knot, after the last the final posture at rest;
    q̈₀ = q̈_k + k_p(q_k − q) + k_d(q̇_k − q̇).
    """
    t0, dt, plan_q, plan_v, plan_a = plan
    q, v = measured
    kp, kd = gains
    ref_q, ref_v, ref_a, q_dd_null = out
    n = plan_a.shape[0]
    s = (t - t0) / dt
    if s >= n:
        for j in range(q.shape[0]):
            ref_q[j] = plan_q[n, j]
            ref_v[j] = 0.0
            ref_a[j] = 0.0
    else:
        if s < 0.0:
            s = 0.0
        i = int(s)
        f = s - i
        for j in range(q.shape[0]):
            ref_q[j] = (1.0 - f) * plan_q[i, j] + f * plan_q[i + 1, j]
            ref_v[j] = (1.0 - f) * plan_v[i, j] + f * plan_v[i + 1, j]
            ref_a[j] = plan_a[i, j]
    for j in range(q.shape[0]):
        q_dd_null[j] = ref_a[j] + kp * (ref_q[j] - q[j]) + kd * (ref_v[j] - v[j])


@dataclass(frozen=True)
class ReactionChoice:
    """Which reaction a fault got, from rollouts of both on the controller's own model."""

    use_plan: bool
    rms_plan: float  # [m] predicted RMS hand error tracking the plan
    rms_qp: float  # [m] predicted RMS hand error of the one-step QP alone
    rollout_time: float  # [s] wall time of both rollouts
    final_plan: float = float('nan')  # [m] predicted hand error at the rollouts' end
    final_qp: float = float('nan')


@dataclass(frozen=True)
class RecoveryNote:
    """What a recovery found for a failure, for diagnostics and reports."""

    e_star: float  # [m] the best hand error a static equilibrium reaches (inf: none found)
    degraded: bool  # the target is out of reach: the arm is brought to rest elsewhere
    summary: str  # one line for logs ('recoverable: e* = 0.00 cm, hanging, 3 re-plans')

    @property
    def recoverable(self) -> str:
        """``recoverable: e* = … cm`` (the diagnostics' value)."""
        if not np.isfinite(self.e_star):
            return 'no equilibrium found'
        return f'e* = {100.0 * self.e_star:.2f} cm' + (' (degraded)' if self.degraded else '')


@dataclass(frozen=True)
class Reaction:
    """The reaction to one set of failed joints, computed from one state."""

    key: bytes  # ``unactuated.tobytes()``
    q: np.ndarray  # [rad] the state it was computed from
    v: np.ndarray  # [rad/s]
    x: np.ndarray  # [m] the hand target held
    stamp: float  # [s] time of that state
    plan: JointPlan | None  # None: the QP alone (chosen, or the plan failed)
    choice: ReactionChoice | None
    compute_time: float  # [s] wall time of plan and rollouts
    recovery_plan: RecoveryPlan | None = None  # a recovery plan (its feedback law) to track
    recovery: RecoveryNote | None = None  # set by a recovery (fault_plan.kind: recovery)


@dataclass
class ReactionQuery:
    """What the core sees this tick. Views of the core's arrays: a source copies what it keeps."""

    q: np.ndarray  # [rad]
    v: np.ndarray  # [rad/s]
    x: np.ndarray  # [m] the hand target
    posture: np.ndarray | None  # [rad] the null-space posture
    unactuated: np.ndarray  # bool (k,) the failed joints
    stamp: float  # [s]

    def copy(self, unactuated: np.ndarray | None = None) -> ReactionQuery:
        """A query that outlives the tick (the core's buffers are reused), for the failure
        of ``unactuated`` if given."""
        posture = None if self.posture is None else np.array(self.posture, dtype=float)
        una = self.unactuated if unactuated is None else unactuated
        return ReactionQuery(self.q.copy(), self.v.copy(), self.x.copy(), posture,
                             np.array(una, dtype=bool), self.stamp)  # fmt: skip


class ReactionSource(Protocol):
    """Where the core's fault reactions come from; none of the calls may block the tick for
    longer than the source's own contract (an inline source computes in the call).

    A source implements :meth:`request` and :meth:`poll`; :meth:`observe`, :meth:`refresh`
    and :meth:`diagnostics` do nothing unless it overrides them (subclass this protocol to
    inherit those defaults).
    """

    def observe(self, query: ReactionQuery) -> None:
        """A healthy tick in ``dynamics_qp`` mode (a source may work ahead); default: nothing."""
        return None

    def request(self, query: ReactionQuery) -> Reaction | None:
        """The first tick of a new set of failed joints: its reaction, or None (pending)."""

    def poll(self, query: ReactionQuery) -> Reaction | None:
        """A later tick while the requested reaction is pending: it, once it is ready."""

    def refresh(self, query: ReactionQuery) -> Reaction | None:
        """A later tick while a reaction is in force: a newer one (a re-plan), or None
        (default: never a newer one)."""
        return None

    def diagnostics(self) -> dict[str, str]:
        """Figures for ``/diagnostics`` (name → value); default: none."""
        return {}


class NoReactions(ReactionSource):
    """The source when fault plans are off: every failure gets the QP alone at once."""

    def request(self, query: ReactionQuery) -> Reaction:
        return Reaction(query.unactuated.tobytes(), query.q.copy(), query.v.copy(),
                        query.x.copy(), query.stamp, None, None, 0.0)  # fmt: skip

    def poll(self, query: ReactionQuery) -> Reaction:
        return self.request(query)
