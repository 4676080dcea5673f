"""Write ROS 2 messages to MCAP files (rosbag2's default storage; Foxglove and PlotJuggler
open them), without rclpy.

Files follow MCAP's ROS 2 profile as rosbag2 writes it: profile ``ros2``, one schema per
message type in the ``ros2msg`` encoding (:mod:`uosc_ros.recording.msgdefs`), one channel
per topic with ``cdr`` message encoding. A sample is either CDR bytes already serialized
(what a raw rclpy subscription delivers) or a message — a ROS message object or any object
or mapping with its fields — encoded here with mcap-ros2-support's encoder built from the
same schema (what the offline runner writes, with simulated stamps).

Messages go into compressed chunks (MCAP's unit of compression and indexing); a chunk is
written to the file when it reaches ``chunk_bytes`` or on :meth:`McapRecording.flush`.
What was flushed survives the process being killed (the file then has no summary section;
:mod:`uosc_ros.recording.mcap_read` reads and repairs it); :meth:`McapRecording.close`
writes the summary and index. With ``max_file_bytes`` the recording is split: once a file
reaches that size it is closed and the next one opened (``<stem>_1.mcap``, ``_2``, ...), each
a complete MCAP file with its own schemas and channels.
"""

from __future__ import annotations

import enum
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import CompressionType, Writer

from uosc_ros.errors import UoscError
from uosc_ros.recording.msgdefs import complete_definition, normalise_type_name

LIBRARY = 'uosc_ros'


class RecordingClosedError(UoscError, RuntimeError):
    """A sample was written to a recording after :meth:`McapRecording.close`."""


class Compression(enum.Enum):
    """Chunk compression."""

    ZSTD = 'zstd'
    LZ4 = 'lz4'
    NONE = 'none'


_MCAP_COMPRESSION = {
    Compression.ZSTD: CompressionType.ZSTD,
    Compression.LZ4: CompressionType.LZ4,
    Compression.NONE: CompressionType.NONE,
}


@dataclass(frozen=True)
class RecordingConfig:
    """Where and how to write.

    :param path: the first file; later splits are ``<stem>_<i><suffix>``.
    :param max_file_bytes: split once a file reaches this size [bytes]; 0: never split.
    :param chunk_bytes: uncompressed size [bytes] at which a chunk is written.
    :param compression: of each chunk.
    """

    path: Path
    max_file_bytes: int = 0
    chunk_bytes: int = 1 << 20
    compression: Compression = Compression.ZSTD

    def __post_init__(self) -> None:
        if self.max_file_bytes < 0 or self.chunk_bytes <= 0:
            raise ValueError('max_file_bytes must be >= 0 and chunk_bytes > 0')


@dataclass(frozen=True)
class Sample:
    """One message to record.

    :param topic: absolute topic name.
    :param type_name: ``pkg/msg/Type`` (or ``pkg/Type``).
    :param log_time_ns: when it was received (live) or its simulated time [ns].
    :param data: CDR bytes, or a message / mapping of its fields to encode.
    :param publish_time_ns: when it was sent [ns]; ``None``: ``log_time_ns``.
    """

    topic: str
    type_name: str
    log_time_ns: int
    data: bytes | object
    publish_time_ns: int | None = None


def split_path(first: Path, index: int) -> Path:
    """The path of split ``index`` (0: ``first`` itself)."""
    return first if index == 0 else first.with_name(f'{first.stem}_{index}{first.suffix}')


class _Fields:
    """A message's fields as mcap-ros2-support's encoder reads them (``obj[name]``).

    rclpy holds a ``byte`` field as a one-byte ``bytes`` object, which that encoder cannot
    take (it calls ``int()`` on it); here it is its integer. Nested messages and sequences
    are wrapped the same way; mappings pass through.
    """

    __slots__ = ('_obj',)

    def __init__(self, obj: object) -> None:
        self._obj = obj

    def __getitem__(self, name: str) -> Any:
        try:
            return _plain(getattr(self._obj, name))
        except AttributeError:
            raise KeyError(name) from None


def _plain(value: Any) -> Any:
    if isinstance(value, bytes) and len(value) == 1:
        return value[0]
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    if hasattr(value, '__slots__') and not isinstance(value, _Fields):
        return _Fields(value)
    return value


@dataclass
class _OpenFile:
    path: Path
    stream: IO[bytes]
    writer: Writer
    schemas: dict[str, int] = field(default_factory=dict)  # type name -> schema id
    channels: dict[str, int] = field(default_factory=dict)  # topic -> channel id
    sequence: dict[int, int] = field(default_factory=dict)  # channel id -> last sequence


class McapRecording:
    """A recording to one MCAP file or a series of size-limited ones (see the module)."""

    def __init__(self, config: RecordingConfig) -> None:
        self.config = config
        self.files: list[Path] = []
        self.message_count = 0
        self.types: dict[str, str] = {}  # topic -> type name
        self._encoders: dict[str, Callable[[Any], bytes]] = {}
        self._names: dict[str, str] = {}  # type name as given -> pkg/msg/Type
        self._file: _OpenFile | None = None
        self._closed = False

    # -- writing ------------------------------------------------------------------------

    def write(self, sample: Sample) -> None:
        """Record ``sample``; a new topic gets its channel (and its type a schema).

        :raises ValueError: a topic seen before with another type, or a bad type name.
        :raises MessageDefinitionNotFoundError: the type's ``.msg`` file is not installed.
        :raises RecordingClosedError: after :meth:`close`.
        """
        if self._closed:
            raise RecordingClosedError('the recording is closed')
        type_name = self._names.get(sample.type_name) or self._name(sample.type_name)
        known = self.types.setdefault(sample.topic, type_name)
        if known != type_name:
            raise ValueError(f'{sample.topic} is recorded as {known}, not {type_name}')
        data = sample.data
        if isinstance(data, bytes | bytearray):
            cdr = bytes(data)
        else:
            cdr = self._encoder(type_name)(data if isinstance(data, Mapping) else _Fields(data))
        opened = self._file or self._open(len(self.files))
        channel = self._channel(opened, sample.topic, type_name)
        sequence = opened.sequence.get(channel, 0) + 1
        opened.sequence[channel] = sequence
        opened.writer.add_message(
            channel_id=channel,
            log_time=int(sample.log_time_ns),
            publish_time=int(
                sample.log_time_ns if sample.publish_time_ns is None else sample.publish_time_ns
            ),
            data=cdr,
            sequence=sequence,
        )
        self.message_count += 1
        limit = self.config.max_file_bytes
        if limit and opened.stream.tell() >= limit:
            self._finish(opened)

    def write_cdr(
        self,
        topic: str,
        type_name: str,
        log_time_ns: int,
        cdr: bytes,
        publish_time_ns: int | None = None,
    ) -> None:
        """Record one serialized (CDR) message; see :meth:`write`."""
        self.write(Sample(topic, type_name, log_time_ns, bytes(cdr), publish_time_ns))

    def write_message(self, topic: str, type_name: str, log_time_ns: int, message: object) -> None:
        """Record one message object (or mapping of its fields), encoded here; see
        :meth:`write`."""
        self.write(Sample(topic, type_name, log_time_ns, message))

    def flush(self) -> None:
        """Write the chunk in progress to the file and flush the file (no fsync)."""
        if self._file is not None:
            self._file.writer.flush()

    def close(self) -> None:
        """Finish the current file (summary and index); later writes raise."""
        if self._file is not None:
            self._finish(self._file)
        self._closed = True

    def __enter__(self) -> McapRecording:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- internals ----------------------------------------------------------------------

    def _name(self, given: str) -> str:
        name = self._names[given] = normalise_type_name(given)
        return name

    def _encoder(self, type_name: str) -> Callable[[Any], bytes]:
        encoder = self._encoders.get(type_name)
        if encoder is None:
            from mcap_ros2._dynamic import serialize_dynamic

            encoder = serialize_dynamic(type_name, complete_definition(type_name))[type_name]
            self._encoders[type_name] = encoder
        return encoder

    def _open(self, index: int) -> _OpenFile:
        path = split_path(self.config.path, index)
        path.parent.mkdir(parents=True, exist_ok=True)
        stream = path.open('wb')
        writer = Writer(
            stream,
            chunk_size=self.config.chunk_bytes,
            compression=_MCAP_COMPRESSION[self.config.compression],
        )
        writer.start(profile='ros2', library=LIBRARY)
        self._file = _OpenFile(path, stream, writer)
        self.files.append(path)
        return self._file

    def _channel(self, opened: _OpenFile, topic: str, type_name: str) -> int:
        channel = opened.channels.get(topic)
        if channel is None:
            schema = opened.schemas.get(type_name)
            if schema is None:
                text = complete_definition(type_name).encode()
                schema = opened.writer.register_schema(type_name, SchemaEncoding.ROS2, text)
                opened.schemas[type_name] = schema
            channel = opened.writer.register_channel(topic, MessageEncoding.CDR, schema)
            opened.channels[topic] = channel
        return channel

    def _finish(self, opened: _OpenFile) -> None:
        opened.writer.finish()
        opened.stream.close()
        self._file = None
