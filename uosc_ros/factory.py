"""Assembly of a controller: core, reaction source, reference and supervisor, in one place.

The offline experiments build a core with :func:`build_core` (fault reactions computed in
the tick), which also warms it up; the node builds the whole stack with :func:`build_stack`
(reactions from a worker process, started when ``dynamics_qp`` first runs with
``fault_plan.enabled``) and then warms it up (:meth:`ControllerStack.warm_up`), a step of
its own so that it can report it. Constructors only build.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from uosc_ros.config import ControllerConfig, FaultPlanKind, Mode
from uosc_ros.core.controller import ControllerCore
from uosc_ros.core.reaction import NoReactions, ReactionSource
from uosc_ros.jit import WarmUpReport
from uosc_ros.model import RobotModel
from uosc_ros.reactions.policy import ReactionPolicy, TargetPreview
from uosc_ros.reactions.recovery_policy import RecoveryPolicy
from uosc_ros.reactions.sources import InlineReactions, InlineRecovery
from uosc_ros.reactions.worker import ReactionWorker
from uosc_ros.references import ReferenceGenerator, reference_for
from uosc_ros.supervision.supervisor import ControllerSupervisor

ReactionKind = Literal['none', 'inline', 'worker']


def inline_reactions(
    config: ControllerConfig, model: RobotModel, preview: TargetPreview | None = None
) -> ReactionSource:
    """Reactions computed in the tick that sees the failure, or none if they are off."""
    if not config.fault_plan.enabled:
        return NoReactions()
    if config.fault_plan.kind is FaultPlanKind.RECOVERY:
        return InlineRecovery(RecoveryPolicy(config, model), preview)
    return InlineReactions(ReactionPolicy(config, model), preview)


def build_core(
    config: ControllerConfig,
    model: RobotModel | None = None,
    reactions: ReactionKind = 'inline',
    preview: TargetPreview | None = None,
    warm_up: bool = True,
) -> ControllerCore:
    """A core whose fault reactions are computed inline (``'inline'``) or not at all.

    :param preview: the task target at future times, for the reaction's plan.
    :param warm_up: run :meth:`ControllerCore.warm_up` (False: the caller will).
    """
    core = ControllerCore(config, model)
    if reactions == 'inline':
        core.set_reaction_source(inline_reactions(config, core.model, preview))
    elif reactions != 'none':
        raise ValueError(f'build_core makes inline reactions or none, not {reactions!r}')
    if warm_up:
        core.warm_up()
    return core


@dataclass
class ControllerStack:
    """Everything the controller node drives."""

    core: ControllerCore
    supervisor: ControllerSupervisor
    reference: ReferenceGenerator
    worker: ReactionWorker | None = field(default=None)

    def warm_up(self) -> WarmUpReport:
        """Compile every kernel and ready the solvers (:meth:`ControllerSupervisor.warm_up`);
        once, after :func:`build_stack`, before the first state."""
        return self.supervisor.warm_up()

    def set_mode(self, mode: Mode | str) -> None:
        """Switch the control law; the reaction worker starts with the first ``dynamics_qp``.
        A string (a caller's input) is parsed.

        :raises ConfigError: unknown mode.
        """
        self.supervisor.set_mode(mode)
        self._ensure_worker()

    def check_reconfigure(self, config: ControllerConfig) -> list[str]:
        """What :meth:`reconfigure` would change for ``config``, changing nothing.

        :raises ConfigError: what :meth:`reconfigure` would refuse.
        """
        return self.core.check_reconfigure(config)

    def reconfigure(self, config: ControllerConfig) -> list[str]:
        """Apply a configuration changed only in its run-time fields, all at once (see
        :meth:`ControllerCore.reconfigure`); the reaction worker plans with it from now on.
        Returns the changed names.

        :raises ConfigError: a read-only field changed or a value does not fit; nothing is
            changed then.
        """
        changed = self.supervisor.reconfigure(config)
        if changed and self.worker is not None:
            self.worker.reconfigure(config)
        self._ensure_worker()
        return changed

    def _ensure_worker(self) -> None:
        core = self.core
        wanted = core.mode is Mode.DYNAMICS_QP and core.config.fault_plan.enabled
        if self.worker is None and wanted:
            self.worker = ReactionWorker(core.config)
            core.set_reaction_source(self.worker)

    def close(self) -> None:
        """Stop the worker process, if any."""
        if self.worker is not None:
            self.worker.close()


def build_stack(config: ControllerConfig, reactions: ReactionKind = 'worker') -> ControllerStack:
    """Core, reference and supervisor of a live controller, not yet warmed up (call
    :meth:`ControllerStack.warm_up` before the first state).

    :param reactions: ``'worker'`` (a child process, the node's choice), ``'inline'`` (in
        the tick: seconds of stall at a failure, tests only) or ``'none'``.
    """
    core = build_core(
        config, reactions='none' if reactions == 'worker' else reactions, warm_up=False
    )
    reference = reference_for(core)
    supervisor = ControllerSupervisor(core, config.supervisor, reference)
    stack = ControllerStack(core, supervisor, reference)
    if reactions == 'worker':
        stack._ensure_worker()
    return stack


def failure_reaction_text(config: ControllerConfig) -> str:
    """What a controller built from ``config`` does when a joint fails, in one line (the
    node logs it at start-up)."""
    found = {
        'topic': 'the announced fault_mask',
        'observer': 'the momentum observer',
        'both': 'the announced fault_mask or the momentum observer',
    }[str(config.fault_source)]
    plan = config.fault_plan
    if config.mode is Mode.DYNAMICS_QP and plan.enabled:
        reaction = (
            'tracks a recovery plan to a reachable static equilibrium, re-planned every '
            f'{plan.replan_period:g} s'
            + (', where rollouts predict it beats the QP alone' if plan.select else '')
            if plan.kind is FaultPlanKind.RECOVERY
            else 'tracks a fault plan where rollouts predict it beats the QP alone'
        )
        reaction += ' (plans for each joint precomputed at rest; the QP alone until ready)'
    else:
        reaction = 'carries on with that joint un-actuated, no plan'
    return (
        f'on a joint failure (found from {found}): the {config.mode} law {reaction}; '
        'docs/recovery.md compares the reactions'
    )
