"""Reaction sources that answer in the tick: inline (the offline runner) and logged (replays)."""

from __future__ import annotations

from uosc_ros.core.reaction import Reaction, ReactionQuery
from uosc_ros.reactions.policy import ReactionPolicy, TargetPreview


class InlineReactions:
    """Computes each failure's reaction in the tick that sees it (seconds: offline only).

    :param policy: the reaction policy.
    :param preview: the task target at future times, when the caller knows it.
    """

    def __init__(self, policy: ReactionPolicy, preview: TargetPreview | None = None) -> None:
        self.policy = policy
        self.preview = preview
        self.last: Reaction | None = None

    def observe(self, query: ReactionQuery) -> None:
        pass

    def request(self, query: ReactionQuery) -> Reaction:
        self.last = self.policy.react(query, self.preview)
        return self.last

    def poll(self, query: ReactionQuery) -> Reaction | None:
        return self.last

    def diagnostics(self) -> dict[str, str]:
        return {}


class LoggedReactions:
    """Answers a failure with the reaction a run logged (its plan starts at the logged
    failure, which the replay repeats): a replay times ticks, and the plan and rollouts
    are not a tick's work."""

    def __init__(self, reaction: Reaction) -> None:
        self.reaction = reaction

    def observe(self, query: ReactionQuery) -> None:
        pass

    def request(self, query: ReactionQuery) -> Reaction:
        return self.reaction

    def poll(self, query: ReactionQuery) -> Reaction:
        return self.reaction

    def diagnostics(self) -> dict[str, str]:
        return {}
