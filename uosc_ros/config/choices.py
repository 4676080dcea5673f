"""The configuration's named choices, as enums: parsed once from the strings YAML files and
ROS parameters hold, compared as members everywhere else.

Each member's value is the string a user writes (``mode: dynamics_qp``,
``ros2 param set /uosc_controller mode qp``); ``str()`` and f-strings give that string
back, so logs, diagnostics and CSVs read as before (:class:`TextEnum`, the base of the
other layers' named values too). The members are ``str`` as well, so a JSON writer takes
them as their value; the nodes declare their parameters with the plain strings.
"""

from __future__ import annotations

import enum
from typing import Any, TypeVar

from uosc_ros.errors import ConfigError

C = TypeVar('C', bound='Choice')


class TextEnum(str, enum.Enum):
    """A str-valued enum that formats as its value (``f'{Mode.QP}'`` is ``qp``), on every
    Python this package supports (3.11's ``format`` of a mixed-in enum gives ``Mode.QP``)."""

    def __str__(self) -> str:
        return str(self.value)

    def __format__(self, format_spec: str) -> str:
        return format(str(self.value), format_spec)

    @classmethod
    def values(cls) -> tuple[str, ...]:
        """The members' strings, in declaration order."""
        return tuple(str(m.value) for m in cls)


class Choice(TextEnum):
    """A configuration choice (see the module); subclasses list the members."""

    @classmethod
    def parse(cls: type[C], value: Any, name: str) -> C:
        """The member whose value is ``value`` (a member passes through).

        :param name: the parameter, for the error message.
        :raises ConfigError: no member has that value.
        """
        if isinstance(value, cls):
            return value
        try:
            return cls(value)
        except ValueError:
            raise ConfigError(f'{name} must be one of {cls.values()}, got {value!r}') from None


class Mode(Choice):
    """The control law (``mode``)."""

    GRAVITY = 'gravity'  # Γ = Sᵀ S̄ᵀ(b̂ + ĝ), Fig. 2
    OSC = 'osc'  # eq. 16
    QP = 'qp'  # the paper's task QP, eq. 28–31
    DYNAMICS_QP = 'dynamics_qp'  # the limit-aware QP over q̈, beyond the paper

    @property
    def is_qp(self) -> bool:
        """A QP law (``qp``, ``dynamics_qp``): it has an objective value (``~/qp/cost``)."""
        return self in _QP_MODES


_QP_MODES = frozenset((Mode.QP, Mode.DYNAMICS_QP))  # a set: no member lookup per call


class TaskSpace(Choice):
    """The rows of the hand task (``task.space``; :mod:`uosc_ros.task_space`)."""

    POSITION = 'position'  # the paper's 3-D position task
    POSE = 'pose'  # position and orientation, 6 rows (the orientation as log3, world frame)

    @property
    def rows(self) -> int:
        """The number of task rows while every joint is actuated (all of them unmasked)."""
        return 6 if self is TaskSpace.POSE else 3


POSE_ROW_NAMES = ('x', 'y', 'z', 'rx', 'ry', 'rz')  # the pose rows, in the task's order


def row_indices(rows: int | tuple[int, ...]) -> tuple[int, ...]:
    """The pose rows (indices into x y z rx ry rz) of a task: 3 is the position, 6 the pose,
    a tuple a selection of them (``task.rows``), in increasing order.

    :raises ConfigError: an empty selection, an index outside 0–5 or one given twice.
    """
    if isinstance(rows, int):
        if rows not in (3, 6):
            raise ConfigError(f'a task has 3 (position) or 6 (pose) rows, not {rows}')
        return tuple(range(rows))
    if not rows or len(set(rows)) != len(rows) or not all(0 <= r < 6 for r in rows):
        raise ConfigError(f'task rows must be distinct pose rows 0-5, got {rows}')
    return tuple(sorted(int(r) for r in rows))


class FaultPlanKind(Choice):
    """How ``dynamics_qp`` reacts to a failure (``fault_plan.kind``)."""

    PLAN = 'plan'  # one plan at the failure, kept if rollouts predict it helps
    RECOVERY = 'recovery'  # a plan to a reachable equilibrium, re-planned


class FaultSource(Choice):
    """Where failed joints come from (``fault_source``)."""

    TOPIC = 'topic'  # the announced fault_mask only; no detector runs
    OBSERVER = 'observer'  # the detector only; the announced mask is ignored
    BOTH = 'both'  # the union


class ClockMode(Choice):
    """How the emulator node steps its physics (``clock_mode``)."""

    REALTIME = 'realtime'  # at 1/dt on the wall clock
    LOCKSTEP = 'lockstep'  # one step per command


class ExecutorKind(Choice):
    """The executor that spins a node (``node.executor``)."""

    SINGLE = 'single'  # rclpy's SingleThreadedExecutor
    EVENTS = 'events'  # rclpy's EventsExecutor (C++), when built in
