"""Serialized (CDR) form of the two 1 kHz messages, read and written through NumPy views.

``sensor_msgs/JointState`` and ``std_msgs/Float64MultiArray`` in the byte layout Fast DDS
(``rmw_fastrtps``) and ``rclpy.serialization`` use, XCDR version 1 ("plain CDR"):

* a 4-byte encapsulation header: ``00 01`` little endian (written here), ``00 00`` big
  endian (read as well), two option bytes (written 0, ignored on reading);
* then the fields in declaration order, each primitive aligned to its own size (at most 8)
  relative to the first byte after the header. A ``string`` is a uint32 byte count that
  includes its terminating NUL, then the bytes. A sequence is a uint32 element count, then
  the elements; an empty sequence of doubles is not followed by alignment padding.

JointState: ``int32 sec, uint32 nanosec, string frame_id, string[] name, float64[]
position, velocity, effort``. Float64MultiArray: ``MultiArrayDimension[] dim`` (each
``string label, uint32 size, uint32 stride``), ``uint32 data_offset``, ``float64[] data``.

The joint names of a robot never change, so :class:`JointStateEncoder` writes the whole
message once and then only the stamp and the floats, and :class:`JointStateDecoder`
recognises that layout with one byte comparison and returns the float arrays as read-only
views of the received bytes. Any other well-formed message goes through a general parser
with the same result. Padding bytes are never read (rclpy leaves them uninitialised), and
bytes after the message are ignored, as by rclpy. Meaning (names, lengths, finiteness) is
the consumer's to check; what cannot be parsed raises :class:`MalformedInputError`.

The templates are written and the general parser reads with the package's CDR writer and
reader (:mod:`uosc_ros.recording.cdr`); this module adds the fixed layouts and the fast
paths over them.
"""

from __future__ import annotations

import struct
from collections.abc import Callable, Sequence
from typing import NamedTuple, TypeVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uosc_ros.errors import MalformedInputError
from uosc_ros.recording.cdr import HEADER_SIZE, LITTLE, CdrReader, CdrWriter

FloatArray = NDArray[np.float64]
T = TypeVar('T')


class JointStateFields(NamedTuple):
    """A decoded ``sensor_msgs/JointState`` (field names as in the message).

    The float arrays may be read-only views of the received buffer; copy to keep them past
    the callback. ``name`` may be the decoder's own list: do not modify it.
    """

    stamp_sec: int
    stamp_nanosec: int
    frame_id: str
    name: list[str]
    position: FloatArray
    velocity: FloatArray
    effort: FloatArray

    @property
    def stamp_seconds(self) -> float:
        """Header stamp [s], as ``ros_util.time_to_seconds`` computes it."""
        return float(self.stamp_sec) + 1e-9 * float(self.stamp_nanosec)


class MultiArrayDimension(NamedTuple):
    """One ``std_msgs/MultiArrayDimension``."""

    label: str
    size: int
    stride: int


class Float64ArrayFields(NamedTuple):
    """A decoded ``std_msgs/Float64MultiArray``; ``data`` may be a read-only view."""

    dim: tuple[MultiArrayDimension, ...]
    data_offset: int
    data: FloatArray


def _check_names(joint_names: Sequence[str]) -> list[str]:
    names = [str(name) for name in joint_names]
    if any('\x00' in name for name in names):
        raise ValueError('a joint name must not contain NUL')
    return names


class _Template(NamedTuple):
    """A little-endian message of fixed layout, zero stamp and floats."""

    data: bytes
    count_end: int  # offset just after position's count
    first: int  # offset of position's first double
    fixed: tuple[tuple[int, bytes], ...]  # (offset, bytes) of the fields up to count_end,
    # without padding (a JointState's frame_id, names and counts)


def _joint_state_template(names: list[str], frame_id: str) -> _Template:
    n = len(names)
    if n == 0:
        raise ValueError('a JointState codec needs at least one joint')
    w = CdrWriter()
    w.time(0)
    spans: list[tuple[int, int]] = []  # [start, end) of the fields, padding left out

    def fixed(write: Callable[[T], None], value: T) -> None:
        start = w.align(4)  # every field up to position's count is 4-aligned
        write(value)
        if spans and spans[-1][1] == start:
            start = spans.pop()[0]
        spans.append((start, len(w)))

    fixed(w.string, frame_id)
    fixed(w.sequence, n)  # name
    for name in names:
        fixed(w.string, name)
    fixed(w.sequence, n)  # position
    count_end = len(w)
    zeros = np.zeros(n)
    w.float64s(zeros)
    first = len(w) - 8 * n
    for _ in range(2):  # velocity and effort, each after its count in an 8-byte slot
        w.sequence(n)
        w.float64s(zeros)
    data = w.bytes()
    pieces = tuple((start, data[start:end]) for start, end in spans)
    return _Template(data, count_end, first, pieces)


def _float64_array_template(n: int) -> _Template:
    """A little-endian Float64MultiArray of n zeros, no layout."""
    if n < 1:
        raise ValueError('a Float64MultiArray codec needs at least one value')
    w = CdrWriter()
    w.sequence(0)  # dim
    w.uint32(0)  # data_offset
    w.sequence(n)  # data
    count_end = len(w)
    w.float64s(np.zeros(n))
    data = w.bytes()
    return _Template(
        data, count_end, len(w) - 8 * n, ((HEADER_SIZE, data[HEADER_SIZE:count_end]),)
    )


class JointStateEncoder:
    """Writes JointStates of fixed joint names into one preallocated buffer.

    :param joint_names: names, in the order of the arrays given to :meth:`encode`.
    :param frame_id: the header's frame.
    """

    def __init__(self, joint_names: Sequence[str], frame_id: str = '') -> None:
        names = _check_names(joint_names)
        self.n = n = len(names)
        template = _joint_state_template(names, frame_id)
        first = template.first
        self.buffer = bytearray(template.data)
        self._stamp = struct.Struct('<iI')
        # position, [count + pad], velocity, [count + pad], effort: 3n + 2 doubles in a row.
        floats = np.frombuffer(self.buffer, '<f8', 3 * n + 2, first)
        self.position = floats[:n]
        self.velocity = floats[n + 1 : 2 * n + 1]
        self.effort = floats[2 * n + 2 :]

    def encode(
        self, stamp_sec: int, stamp_nanosec: int, q: ArrayLike, v: ArrayLike, effort: ArrayLike
    ) -> bytes:
        """The serialized message with this stamp and these ``n`` positions [rad],
        velocities [rad/s] and efforts [N·m]; values are written as given (no checks).

        :raises MalformedInputError: an array is not of ``n`` values, or a stamp field is
            out of its range (int32 seconds, uint32 nanoseconds).
        """
        try:
            self._stamp.pack_into(self.buffer, HEADER_SIZE, stamp_sec, stamp_nanosec)
            self.position[:] = q
            self.velocity[:] = v
            self.effort[:] = effort
        except (ValueError, TypeError, struct.error) as exc:
            raise MalformedInputError(f'JointState of {self.n} joints: {exc}') from exc
        return bytes(self.buffer)


class JointStateDecoder:
    """Reads serialized JointStates; fastest when they carry ``joint_names`` in order.

    :param joint_names: the names expected in every message (a driver's).
    :param frame_id: the frame expected with them.
    """

    def __init__(self, joint_names: Sequence[str], frame_id: str = '') -> None:
        names = _check_names(joint_names)
        self.joint_names = [str(name) for name in joint_names]
        self.frame_id = frame_id
        self.n = n = len(names)
        template = _joint_state_template(names, frame_id)
        self._size = len(template.data)
        self._first = first = template.first
        # frame_id, names and position's count: with zero padding (this module's encoder),
        # or piece by piece (rclpy and Fast DDS leave the padding bytes uninitialised).
        self._fixed = template.data[12 : template.count_end]
        self._pieces = template.fixed
        # The stamp at 4 and the counts of velocity and effort (each after n doubles).
        self._head = struct.Struct(f'<4xiI{first + 8 * n - 12}xI{4 + 8 * n}xI')

    def decode(self, buf: bytes) -> JointStateFields:
        """The fields of ``buf`` (see :class:`JointStateFields`).

        :raises MalformedInputError: not a parsable JointState.
        """
        n = self.n
        if (
            type(buf) is bytes
            and len(buf) >= self._size
            and buf.startswith(LITTLE)
            and (
                buf.startswith(self._fixed, 12)
                or all(buf.startswith(piece, at) for at, piece in self._pieces)
            )
        ):
            sec, nanosec, n_vel, n_eff = self._head.unpack_from(buf)
            if n_vel == n and n_eff == n:
                floats = np.frombuffer(buf, '<f8', 3 * n + 2, self._first)
                return JointStateFields(
                    sec, nanosec, self.frame_id, self.joint_names,
                    floats[:n], floats[n + 1 : 2 * n + 1], floats[2 * n + 2 :],
                )  # fmt: skip
        return decode_joint_state(buf)


def decode_joint_state(buf: bytes) -> JointStateFields:
    """Any serialized JointState, field by field.

    :raises MalformedInputError: not a parsable JointState.
    """
    r = CdrReader(buf)
    sec, nanosec = r.int32(), r.uint32()
    frame_id = r.string()
    names = [r.string() for _ in range(r.count(4))]
    return JointStateFields(sec, nanosec, frame_id, names, r.float64s(), r.float64s(),
                            r.float64s())  # fmt: skip


class Float64ArrayEncoder:
    """Writes Float64MultiArrays of ``length`` values (no layout) into one buffer."""

    def __init__(self, length: int) -> None:
        self.length = n = int(length)
        template = _float64_array_template(n)
        self.buffer = bytearray(template.data)
        self.data = np.frombuffer(self.buffer, '<f8', n, template.first)

    def encode(self, values: ArrayLike) -> bytes:
        """The serialized message holding ``values`` (written as given)."""
        try:
            self.data[:] = values
        except (ValueError, TypeError) as exc:
            raise MalformedInputError(f'Float64MultiArray of {self.length}: {exc}') from exc
        return bytes(self.buffer)


class Float64ArrayDecoder:
    """Reads serialized Float64MultiArrays; fastest without layout and with ``length``
    values (what :class:`Float64ArrayEncoder` and a ros2_control command writer send)."""

    def __init__(self, length: int) -> None:
        self.length = n = int(length)
        template = _float64_array_template(n)
        self._size = len(template.data)
        self._first = template.first
        self._fixed = template.data[HEADER_SIZE : template.count_end]  # dim, offset, count

    def decode(self, buf: bytes) -> Float64ArrayFields:
        """The fields of ``buf``.

        :raises MalformedInputError: not a parsable Float64MultiArray.
        """
        if (
            type(buf) is bytes
            and len(buf) >= self._size
            and buf.startswith(LITTLE)
            and buf.startswith(self._fixed, HEADER_SIZE)
        ):
            return Float64ArrayFields((), 0, np.frombuffer(buf, '<f8', self.length, self._first))
        return decode_float64_array(buf)


def decode_float64_array(buf: bytes) -> Float64ArrayFields:
    """Any serialized Float64MultiArray, field by field.

    :raises MalformedInputError: not a parsable Float64MultiArray.
    """
    r = CdrReader(buf)
    dims = tuple(
        MultiArrayDimension(r.string(), r.uint32(), r.uint32()) for _ in range(r.count(12))
    )
    return Float64ArrayFields(dims, r.uint32(), r.float64s())
