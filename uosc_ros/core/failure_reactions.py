"""The core's bookkeeping of one failure's reaction: asked for, awaited, taken, ended."""

from __future__ import annotations

from dataclasses import dataclass

from uosc_ros.core.reaction import JointPlan, Reaction, ReactionQuery, ReactionSource
from uosc_ros.core.recovery_plan import RecoveryPlan


@dataclass(frozen=True)
class ReactionStatus:
    """The reaction of the current failure, as data (diagnostics, reports)."""

    failed: bool  # some joint is un-actuated (in dynamics_qp mode)
    pending: bool  # its reaction was asked for and has not come yet
    reaction: Reaction | None  # the one taken for the current failure (None while pending)
    tracking: bool  # a plan is tracked this tick (it ends when a failed joint hits its stop)
    refreshed: int = 0  # newer reactions (re-plans) taken for the current failure

    @property
    def chosen(self) -> str:
        """'plan', 'QP' (the QP alone), 'recovery' (a recovery plan's feedback law) or 'pending';
        '' without a failure."""
        if not self.failed:
            return ''
        if self.pending or self.reaction is None:
            return 'pending'
        if self.reaction.recovery_plan is not None and self.tracking:
            return 'recovery'
        choice = self.reaction.choice
        planned = self.reaction.plan is not None and (choice is None or choice.use_plan)
        return 'plan' if planned else 'QP'


class FailureReactions:
    """Asks ``source`` for the reaction to each new set of failed joints and keeps it.

    While no joint has failed (or the mode has no reactions) the source only observes. At a
    new failure it is asked once; while that answer is pending it is polled every tick;
    once taken, the source may replace it every tick (``refresh``: re-plans).
    """

    def __init__(self, source: ReactionSource) -> None:
        self.source = source
        self._key: bytes | None = None
        self._pending = False
        self._reaction: Reaction | None = None
        self._plan: JointPlan | None = None
        self._recovery_plan: RecoveryPlan | None = None
        self._refreshed = 0
        self._ended = False  # the plan was ended (stop contact): re-plans are not taken either
        self.last: Reaction | None = None  # the last reaction taken (kept after recovery)

    @property
    def recovery_plan(self) -> RecoveryPlan | None:
        """The recovery plan to track this tick (None: none)."""
        return self._recovery_plan

    def update(self, query: ReactionQuery, active: bool) -> JointPlan | None:
        """The plan to track this tick. ``active``: the mode uses reactions."""
        if not active or not query.unactuated.any():
            self.forget()
            if active:
                self.source.observe(query)
            return None
        key = query.unactuated.tobytes()
        if key != self._key:
            self.forget()
            self._key, self._pending = key, True
            self._take(self.source.request(query))
        elif self._pending:
            self._take(self.source.poll(query))
        elif self._reaction is not None and not self._ended:
            newer = self.source.refresh(query)
            if newer is not None and newer.key == key:
                self._refreshed += 1
                self._take(newer)
        return self._plan

    def _take(self, reaction: Reaction | None) -> None:
        if reaction is not None:
            self._reaction = self.last = reaction
            self._plan, self._recovery_plan = reaction.plan, reaction.recovery_plan
            self._pending = False

    def end_plan(self) -> None:
        """Stop tracking the plan (a failed joint rests on its stop, which the plan ignores)."""
        self._plan = self._recovery_plan = None
        self._ended = True

    def forget(self) -> None:
        """Treat the current failure as new on the next tick (the source asked again)."""
        self._key, self._pending, self._reaction = None, False, None
        self._plan = self._recovery_plan = None
        self._ended, self._refreshed = False, 0

    @property
    def status(self) -> ReactionStatus:
        tracking = self._plan is not None or self._recovery_plan is not None
        return ReactionStatus(
            self._key is not None, self._pending, self._reaction, tracking, self._refreshed
        )
