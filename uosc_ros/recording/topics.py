"""Which topics a recording takes: the default set and shell-style patterns."""

from __future__ import annotations

from collections.abc import Iterable
from datetime import datetime
from fnmatch import fnmatchcase
from pathlib import Path

# What a run of this package publishes that is worth keeping (issue: joint states,
# commands, fault masks, the eq. 25 terms, hand pose and reference, diagnostics, markers).
DEFAULT_TOPICS: tuple[str, ...] = (
    '/joint_states',
    '/effort_controller/commands',
    '/fault_mask',
    '/uosc_controller/disturbance/*',  # ẍ_a, ẍ_u1, ẍ_u2, J̇q̇, predicted ẍ (eq. 25)
    '/uosc_controller/disturbance_pose/*',  # the same, 6 rows (task.space: pose)
    '/uosc_controller/ee_position',
    '/uosc_controller/ee_reference',
    '/uosc_controller/ee_pose',
    '/uosc_controller/target',
    '/uosc_controller/target_pose',
    '/uosc_controller/qp/cost',
    '/uosc_controller/markers',
    '/robot_description',
    '/diagnostics',
)


def is_pattern(entry: str) -> bool:
    """Whether ``entry`` has shell wildcards (``*``, ``?``, ``[...]``)."""
    return any(c in entry for c in '*?[')


def selected(topic: str, entries: Iterable[str]) -> bool:
    """Whether ``topic`` is one of ``entries`` (exact names or patterns; ``*`` also
    crosses ``/``, so ``/uosc_controller/*`` takes every topic under it)."""
    return any(fnmatchcase(topic, e) if is_pattern(e) else topic == e for e in entries)


def validate_entries(entries: Iterable[str]) -> list[str]:
    """The entries as a list, each an absolute name or pattern.

    :raises ValueError: an empty or relative entry.
    """
    result = [e.strip() for e in entries]
    bad = [e for e in result if not e.startswith('/')]
    if bad or not result:
        raise ValueError(f'topics must be absolute names or patterns, got {bad or "none"}')
    return result


def default_output(now: datetime | None = None, directory: Path | None = None) -> Path:
    """``uosc_<YYYYmmdd>_<HHMMSS>.mcap`` in ``directory`` (default: the working directory)."""
    stamp = (now or datetime.now()).strftime('%Y%m%d_%H%M%S')
    return (directory or Path.cwd()) / f'uosc_{stamp}.mcap'
