"""CDR for ROS 2 messages without message objects: a little-endian writer and a checked reader.

ROS 2's middlewares serialise a message as plain CDR (XCDR version 1, little endian): a
4-byte encapsulation header ``00 01 00 00``, then the fields in declaration order, each
primitive aligned to its own size (at most 8) counted from the end of the header; a string
is a uint32 length that counts a final NUL, its bytes and the NUL; a sequence is a uint32
count and its elements. Those are the bytes ``rclpy.serialization.serialize_message``
returns and a raw publisher sends (``Publisher.publish(bytes)``), and what an MCAP
recording stores. ``test/test_cdr_writer.py`` checks the writer against rclpy's
serialiser; :class:`CdrReader` reads both byte orders (``test/test_cdr.py``, through the
nodes' codecs of :mod:`uosc_ros.nodes.cdr`, which build on this module).

Building bytes here costs a few µs per field and nothing per point of a float64 array (its
buffer is appended as it is), where rclpy's message classes validate and convert every
element in Python: for a marker array with a few hundred points that is ~100× faster.
"""

from __future__ import annotations

import struct

import numpy as np
from numpy.typing import NDArray

from uosc_ros.errors import MalformedInputError

LITTLE = b'\x00\x01'  # CDR_LE representation identifier
BIG = b'\x00\x00'  # CDR_BE
HEADER = LITTLE + b'\x00\x00'  # CDR_LE encapsulation, no options
HEADER_SIZE = len(HEADER)  # [B]; alignment counts from its end
_I32 = struct.Struct('<i')
_U32 = struct.Struct('<I')
_F32X4 = struct.Struct('<4f')


class CdrWriter:
    """Appends CDR fields to one message's buffer; :meth:`bytes` gives the message."""

    __slots__ = ('_buf',)

    def __init__(self) -> None:
        self._buf = bytearray(HEADER)

    def __len__(self) -> int:
        """Bytes written so far, the header included (the offset of the next field)."""
        return len(self._buf)

    def align(self, size: int) -> int:
        """Pad with zeros to a multiple of ``size`` bytes after the header; return the
        offset reached (where a field of that alignment starts)."""
        pad = -(len(self._buf) - HEADER_SIZE) % size
        if pad:
            self._buf += b'\x00' * pad
        return len(self._buf)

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


class CdrReader:
    """Cursor over one CDR buffer (either byte order) with bounds checks.

    :raises MalformedInputError: not bytes, shorter than the header, an unknown
        encapsulation, or (by the reads) a field or sequence past the end of the buffer.
    """

    __slots__ = ('buf', 'pos', 'order')

    def __init__(self, buf: bytes) -> None:
        if not isinstance(buf, bytes | bytearray | memoryview):
            raise MalformedInputError(f'CDR: expected bytes, got {type(buf).__name__}')
        self.buf = bytes(buf)
        if len(self.buf) < HEADER_SIZE:
            raise MalformedInputError(f'CDR: {len(self.buf)} bytes, shorter than the header')
        kind = self.buf[:2]
        if kind == LITTLE:
            self.order = '<'
        elif kind == BIG:
            self.order = '>'
        else:
            raise MalformedInputError(f'CDR: unsupported encapsulation {kind.hex()}')
        self.pos = HEADER_SIZE

    def _take(self, size: int, align: int) -> int:
        pos = self.pos + (-(self.pos - HEADER_SIZE) % align)
        if pos + size > len(self.buf):
            raise MalformedInputError(
                f'CDR: truncated ({size} bytes wanted at {pos}, {len(self.buf)} in the buffer)'
            )
        self.pos = pos + size
        return pos

    def uint32(self) -> int:
        value: int = struct.unpack_from(self.order + 'I', self.buf, self._take(4, 4))[0]
        return value

    def int32(self) -> int:
        value: int = struct.unpack_from(self.order + 'i', self.buf, self._take(4, 4))[0]
        return value

    def count(self, min_element_size: int) -> int:
        """A sequence's element count, checked against the bytes left (no huge loops)."""
        n = self.uint32()
        if n * min_element_size > len(self.buf) - self.pos:
            raise MalformedInputError(f'CDR: sequence of {n} does not fit in the buffer')
        return n

    def string(self) -> str:
        """A string as rclpy converts it: up to the first NUL, UTF-8 with replacement."""
        n = self.uint32()  # 0 (not even the NUL) is read as '', as by Fast CDR
        start = self._take(n, 1)
        raw = self.buf[start : start + n]
        end = raw.find(b'\x00')
        return (raw if end < 0 else raw[:end]).decode('utf-8', 'replace')

    def float64s(self) -> NDArray[np.float64]:
        """A float64[] sequence (count and elements): a read-only view of the buffer."""
        n = self.count(8)
        if n == 0:
            return np.zeros(0)
        start = self._take(8 * n, 8)
        return np.frombuffer(self.buf, self.order + 'f8', n, start)
