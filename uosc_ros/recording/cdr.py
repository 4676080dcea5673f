"""A little-endian CDR writer: ROS 2 message bytes built directly, without message objects.

ROS 2's middlewares serialise a message as plain CDR (XCDR version 1, little endian): a
4-byte encapsulation header ``00 01 00 00``, then the fields in declaration order, each
primitive aligned to its own size (at most 8) counted from the end of the header; a string
is a uint32 length that counts a final NUL, its bytes and the NUL; a sequence is a uint32
count and its elements. Those are the bytes ``rclpy.serialization.serialize_message``
returns and a raw publisher sends (``Publisher.publish(bytes)``), and what an MCAP
recording stores. ``test/test_cdr.py`` checks the writer against rclpy's serialiser.

Building bytes here costs a few µs per field and nothing per point of a float64 array (its
buffer is appended as it is), where rclpy's message classes validate and convert every
element in Python: for a marker array with a few hundred points that is ~100× faster.
"""

from __future__ import annotations

import struct

import numpy as np

HEADER = b'\x00\x01\x00\x00'  # CDR_LE encapsulation, no options
_I32 = struct.Struct('<i')
_U32 = struct.Struct('<I')
_F32X4 = struct.Struct('<4f')


class CdrWriter:
    """Appends CDR fields to one message's buffer; :meth:`bytes` gives the message."""

    __slots__ = ('_buf',)

    def __init__(self) -> None:
        self._buf = bytearray(HEADER)

    def align(self, size: int) -> None:
        """Pad with zeros to a multiple of ``size`` bytes after the header."""
        pad = -(len(self._buf) - len(HEADER)) % size
        if pad:
            self._buf += b'\x00' * pad

    def int32(self, value: int) -> None:
        self.align(4)
        self._buf += _I32.pack(value)

    def uint32(self, value: int) -> None:
        self.align(4)
        self._buf += _U32.pack(value)

    def boolean(self, value: bool) -> None:
        self._buf.append(1 if value else 0)

    def string(self, value: str) -> None:
        data = value.encode()
        self.uint32(len(data) + 1)
        self._buf += data
        self._buf.append(0)

    def float64s(self, values: np.ndarray | tuple[float, ...]) -> None:
        """Consecutive float64 fields (a Point, a Pose) or the elements of a float64 array;
        no count (see :meth:`sequence`)."""
        self.align(8)
        self._buf += np.ascontiguousarray(values, dtype='<f8').tobytes()

    def float32s(self, values: np.ndarray | tuple[float, ...]) -> None:
        """Consecutive float32 fields (a ColorRGBA) or float32 array elements."""
        self.align(4)
        if len(values) == 4 and isinstance(values, tuple):
            self._buf += _F32X4.pack(*values)
        else:
            self._buf += np.ascontiguousarray(values, dtype='<f4').tobytes()

    def sequence(self, count: int) -> None:
        """The element count of a sequence; write its elements next."""
        self.uint32(count)

    def octets(self, data: bytes) -> None:
        """A uint8[] sequence (count and bytes)."""
        self.uint32(len(data))
        self._buf += data

    def time(self, stamp_ns: int) -> None:
        """builtin_interfaces/Time (or Duration) of ``stamp_ns`` [ns] ≥ 0."""
        sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
        self.int32(sec)
        self.uint32(nanosec)

    def header(self, stamp_ns: int, frame_id: str) -> None:
        """std_msgs/Header."""
        self.time(stamp_ns)
        self.string(frame_id)

    def bytes(self) -> bytes:
        return bytes(self._buf)
