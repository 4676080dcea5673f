"""The supervisor's states as data: why an input was rejected, why safe mode is active, and
what a command follows (a change of it is a transition, which starts a torque ramp).

The supervisor decides on these members and fields; ``str()`` formats them for the logs
and ``/diagnostics`` (``bad_input:stamp_backwards``, ``latched:qp_failure (20 ticks): …``),
and nothing parses the text back.
"""

from __future__ import annotations

from dataclasses import dataclass

from uosc_ros.config import Mode, TextEnum


class InputProblem(TextEnum):
    """Why an input message was rejected (the keys of the ``rejected.*`` counts)."""

    MALFORMED = 'malformed'  # not decodable, or not readable as arrays
    MALFORMED_NAMES = 'malformed_names'  # a joint name that is not a string
    POSITION_LENGTH = 'position_length'  # positions and names differ in length
    VELOCITY_LENGTH = 'velocity_length'  # velocities and names differ in length
    DUPLICATE_NAMES = 'duplicate_names'
    UNKNOWN_JOINTS = 'unknown_joints'  # none of the controlled joints
    MISSING_JOINTS = 'missing_joints'  # some of the controlled joints only
    NON_FINITE = 'non_finite'  # NaN or Inf on a controlled joint
    BAD_STAMP = 'bad_stamp'  # a stamp that is not finite
    STAMP_BACKWARDS = 'stamp_backwards'  # earlier than the last accepted state
    FAULT_MASK_VALUES = 'fault_mask_values'  # not numbers, or other than 0 and 1
    FAULT_MASK_LENGTH = 'fault_mask_length'  # not one entry per joint

    @property
    def of_joint_state(self) -> bool:
        """A rejected joint state, which makes the input bad (a fault mask does not)."""
        return self not in (InputProblem.FAULT_MASK_VALUES, InputProblem.FAULT_MASK_LENGTH)


class LatchCause(TextEnum):
    """What latched safe mode (a fault not caused by the input)."""

    EXCEPTION = 'exception'  # raised inside the core or the detector
    QP_FAILURE = 'qp_failure'  # qp_fail_ticks consecutive solver fallbacks
    NON_FINITE_TORQUE = 'non_finite_torque'  # the control law's torque was not finite


@dataclass(frozen=True)
class Latch:
    """A latched fault: its cause and, for the logs, what exactly happened."""

    cause: LatchCause
    detail: str = ''  # exception: 'Type: message'; qp_failure: the last tick's status
    ticks: int = 0  # qp_failure: the consecutive fallbacks

    @classmethod
    def exception(cls, exc: BaseException) -> Latch:
        return cls(LatchCause.EXCEPTION, f'{type(exc).__name__}: {exc}')

    def __str__(self) -> str:
        if self.cause is LatchCause.EXCEPTION:
            return f'{self.cause}:{self.detail}'
        if self.cause is LatchCause.QP_FAILURE:
            return f'{self.cause} ({self.ticks} ticks): {self.detail}'
        return str(self.cause)


class SafeKind(TextEnum):
    """Why safe mode is active, in one word."""

    LATCHED = 'latched'  # a latched fault, until reset
    BAD_INPUT = 'bad_input'  # stale, the last joint states rejected
    STALE = 'stale'  # no joint state for stale_ticks
    NO_STATE = 'no_state'  # no good joint state yet
    EXCEPTION = 'exception'  # an exception answered before any reason was known


@dataclass(frozen=True)
class SafeReason:
    """Why safe mode is active (``latch`` for ``LATCHED``, ``problem`` for ``BAD_INPUT``)."""

    kind: SafeKind
    latch: Latch | None = None
    problem: InputProblem | None = None

    def __str__(self) -> str:
        if self.latch is not None:
            return f'{self.kind}:{self.latch}'
        if self.problem is not None:
            return f'{self.kind}:{self.problem}'
        return str(self.kind)


class Drive(TextEnum):
    """What a command follows."""

    START = 'start'  # nothing yet: the arm starts from zero torque
    CONTROL = 'control'  # the control law of a mode
    DROPPED = 'dropped'  # the core's safe torque, the task dropped
    LATCHED = 'latched'  # the safe torque of a latched fault
    STALE = 'stale'  # the stale input's torque (gravity, no damping), for a reason
    FALLBACK = 'fallback'  # the answer to an exception


@dataclass(frozen=True)
class CommandSource:
    """What a command follows; two commands with different sources are a transition."""

    drive: Drive
    mode: Mode | None = None  # CONTROL: the law
    reason: SafeReason | None = None  # STALE: why safe mode is active

    def __str__(self) -> str:
        detail = self.mode or self.reason
        return self.drive.value if detail is None else f'{self.drive}:{detail}'
