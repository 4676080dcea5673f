"""Read MCAP recordings back, including ones whose writer was killed, and repair those.

A finished file has a summary and an index that seeking readers (Foxglove, rosbag2, the
``mcap`` library's :func:`mcap.reader.make_reader`) use. A file whose writer was killed
ends in the middle of a record, after the last chunk it flushed. :func:`read_messages`
reads any file linearly from the start (MCAP's stream reader) and stops at such a cut,
reporting whether the file was complete; :func:`recover` rewrites the complete messages
of a cut file into a finished one (as the ``mcap recover`` command does). Messages are
decoded with mcap-ros2-support's decoder, built from each channel's ``ros2msg`` schema.
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mcap.exceptions import EndOfFile
from mcap.records import Channel, Footer, Message, Schema
from mcap.stream_reader import StreamReader

from uosc_ros.recording.mcap_writer import McapRecording, RecordingConfig


@dataclass(frozen=True)
class RecordedMessage:
    """One message of a recording."""

    topic: str
    type_name: str  # the schema name, pkg/msg/Type
    log_time_ns: int
    publish_time_ns: int
    data: bytes  # CDR
    message: Any  # decoded (fields as attributes), None when not decoded


def _decompression_errors() -> tuple[type[Exception], ...]:
    """The errors a chunk's decompressor raises on partial or not yet written data."""
    errors: list[type[Exception]] = []
    try:
        import zstandard

        errors.append(zstandard.ZstdError)
    except ImportError:  # the mcap library then reads no zstd chunks either
        pass
    try:
        import lz4.frame  # noqa: F401

        errors.append(RuntimeError)  # lz4.frame reports a bad frame as RuntimeError
    except ImportError:
        pass
    return tuple(errors)


# What reading a cut file, or one whose writer is still at work, can raise.
CUT_ERRORS: tuple[type[Exception], ...] = (EndOfFile, struct.error, *_decompression_errors())


@dataclass(frozen=True)
class RecordingContents:
    """The messages of one file, in file order, and whether the file was finished."""

    messages: list[RecordedMessage]
    complete: bool  # the footer was reached (False: the writer was stopped mid-file)

    def on(self, topic: str) -> list[RecordedMessage]:
        """The messages of ``topic``."""
        return [m for m in self.messages if m.topic == topic]


def read_messages(path: Path, decode: bool = True) -> RecordingContents:
    """Every complete message of the MCAP file ``path``, in file order.

    :param decode: also decode each message (``RecordedMessage.message``).
    :raises mcap.exceptions.McapError: not an MCAP file (or corrupt before any cut).
    """
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    decoders: dict[int, Callable[[bytes], Any]] = {}
    messages: list[RecordedMessage] = []
    complete = False
    with Path(path).open('rb') as stream:
        records = StreamReader(stream).records
        try:
            for record in records:
                if isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Channel):
                    channels[record.id] = record
                elif isinstance(record, Message):
                    channel = channels[record.channel_id]
                    schema = schemas[channel.schema_id]
                    decoded = None
                    if decode:
                        decoder = decoders.get(schema.id)
                        if decoder is None:
                            decoder = _decoder(schema)
                            decoders[schema.id] = decoder
                        decoded = decoder(record.data)
                    messages.append(
                        RecordedMessage(
                            channel.topic,
                            schema.name,
                            record.log_time,
                            record.publish_time,
                            bytes(record.data),
                            decoded,
                        )
                    )
                elif isinstance(record, Footer):
                    complete = True
        except CUT_ERRORS:
            # Cut inside a record, or a chunk whose bytes are not all written yet (a file
            # read while its writer works): what came before it is complete.
            complete = False
    return RecordingContents(messages, complete)


def _decoder(schema: Schema) -> Callable[[bytes], Any]:
    from mcap_ros2._dynamic import generate_dynamic

    return generate_dynamic(schema.name, schema.data.decode())[schema.name]


def recover(source: Path, target: Path) -> int:
    """Write the complete messages of ``source`` (cut or not) to a finished ``target``.

    Returns the number of messages written. Topics, types, stamps and CDR bytes are kept.
    """
    contents = read_messages(source, decode=False)
    with McapRecording(RecordingConfig(Path(target))) as out:
        for m in contents.messages:
            out.write_cdr(m.topic, m.type_name, m.log_time_ns, m.data, m.publish_time_ns)
    return len(contents.messages)
