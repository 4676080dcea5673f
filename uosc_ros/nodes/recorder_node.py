"""ROS 2 node ``uosc_recorder`` (``ros2 run uosc_ros recorder``): chosen topics to MCAP.

Subscriptions are serialized (``raw=True``): the CDR bytes go to the file as received, never
deserialized, so recording costs the publishers nothing beyond one more DDS reader. They are
not dispatched by the executor one message at a time (about 60 µs of Python per message,
over half a core at the ~9 kHz a run publishes): every ``drain_period`` a timer takes all
that has arrived on every subscription (up to ``queue_depth`` each). Each message is
stamped with the middleware's reception time (``log_time``) and the publisher's source
time (``publish_time``), both system time [ns].

Topics are found as they appear (the graph is polled every ``discovery_period``); each is
subscribed with its publishers' QoS where all of them agree (reliable and transient local
only if every publisher is, as rosbag2 does), so late-joining latched topics
(``/robot_description``, ``/fault_mask``) are recorded too. The file is flushed every
``flush_period`` and on shutdown (SIGINT, SIGTERM), when it is finished with its summary and
index; a SIGKILL loses at most the last ``flush_period`` (``uosc_ros.recording.mcap_read``
reads and repairs such a file).

Parameters: ``output`` (file path; empty: ``uosc_<date>_<time>.mcap`` in the working
directory; an existing file is never overwritten), ``topics`` (absolute names or shell
patterns; default ``uosc_ros.recording.topics.DEFAULT_TOPICS``), ``max_file_bytes`` (split
size, 0: one file), ``chunk_bytes``, ``compression`` (zstd | lz4 | none),
``flush_period`` [s], ``discovery_period`` [s], ``drain_period`` [s], ``queue_depth``,
``max_rate`` [Hz] (per topic, by reception time; 0: every message; 100 keeps a 1 kHz topic
at 100 Hz).
"""

from __future__ import annotations

import importlib
from pathlib import Path
from typing import Any

from rcl_interfaces.msg import ParameterDescriptor
from rclpy.callback_groups import CallbackGroup
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from uosc_ros.errors import ConfigError, UoscError
from uosc_ros.nodes.ros_util import run_node
from uosc_ros.recording.mcap_writer import Compression, McapRecording, RecordingConfig
from uosc_ros.recording.topics import DEFAULT_TOPICS, default_output, selected, validate_entries

NODE_NAME = 'uosc_recorder'
PARAMETERS: dict[str, tuple[Any, str]] = {
    'output': ('', 'MCAP file path; empty: uosc_<date>_<time>.mcap in the working directory'),
    'topics': (list(DEFAULT_TOPICS), 'absolute topic names or shell patterns to record'),
    'max_file_bytes': (1 << 30, '[bytes] start a new file at this size; 0: one file'),
    'chunk_bytes': (1 << 20, '[bytes] uncompressed size of an MCAP chunk'),
    'compression': ('zstd', 'chunk compression: zstd, lz4 or none'),
    'flush_period': (1.0, '[s] write the chunk in progress to the file this often'),
    'discovery_period': (0.5, '[s] look for new matching topics this often'),
    'drain_period': (0.005, '[s] take the arrived messages of every topic this often'),
    'queue_depth': (100, 'messages kept per subscription between two drains'),
    'max_rate': (
        0.0,
        '[Hz] per topic: keep a message only 1/max_rate after the last kept '
        '(reception time); 0: every message',
    ),
}


def message_class(type_name: str) -> Any:
    """The Python class of ``pkg/msg/Type``."""
    package, kind, name = type_name.split('/')
    return getattr(importlib.import_module(f'{package}.{kind}'), name)


def subscription_qos(publisher_profiles: list[QoSProfile], depth: int) -> QoSProfile:
    """Reliable / transient local only when every publisher offers it, else best effort /
    volatile (a stricter request than a publisher's offer would match nothing)."""
    reliable = all(p.reliability == ReliabilityPolicy.RELIABLE for p in publisher_profiles)
    latched = all(p.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in publisher_profiles)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )


class PolledGroup(CallbackGroup):
    """Entities the executor never waits on or runs: the recorder takes their messages."""

    def can_execute(self, entity: object) -> bool:
        return False

    def beginning_execution(self, entity: object) -> bool:
        return False

    def ending_execution(self, entity: object) -> None:
        pass


def _never_called(data: bytes) -> None:  # pragma: no cover
    raise AssertionError('polled subscriptions are not dispatched')


class RecorderNode(Node):
    """Records the matching topics to an MCAP recording (see the module)."""

    def __init__(self) -> None:
        super().__init__(NODE_NAME)
        values = {
            name: self.declare_parameter(
                name, default, ParameterDescriptor(description=text, read_only=True)
            ).value
            for name, (default, text) in PARAMETERS.items()
        }
        try:
            self.entries = validate_entries(values['topics'])
            compression = Compression(values['compression'])
            config = RecordingConfig(
                Path(values['output']) if values['output'] else default_output(),
                max_file_bytes=int(values['max_file_bytes']),
                chunk_bytes=int(values['chunk_bytes']),
                compression=compression,
            )
        except ValueError as exc:
            raise ConfigError(str(exc)) from exc
        if config.path.exists():
            raise ConfigError(f'{config.path} exists; not overwriting it')
        periods = ('flush_period', 'discovery_period', 'drain_period')
        if min(float(values[name]) for name in periods) <= 0.0:
            raise ConfigError(f'{", ".join(periods)} must be positive')
        self.depth = int(values['queue_depth'])
        if self.depth < 1:
            raise ConfigError('queue_depth must be at least 1')
        max_rate = float(values['max_rate'])
        if max_rate < 0.0:
            raise ConfigError('max_rate must be >= 0')
        self._min_interval = round(1e9 / max_rate) if max_rate else 0  # [ns]
        self._last_kept: dict[str, int] = {}  # topic -> reception time of the last kept [ns]
        self.recording = McapRecording(config)
        self.received: dict[str, int] = {}  # topic -> messages received
        self._recorded: dict[str, tuple[str, Any]] = {}  # topic -> (type name, subscription)
        self._failed: set[str] = set()  # topics whose type cannot be recorded
        self._polled = PolledGroup()
        self.create_timer(float(values['drain_period']), self._drain)
        self.create_timer(float(values['flush_period']), self._flush)
        self.create_timer(float(values['discovery_period']), self._discover)
        self.get_logger().info(f'recording {self.entries} to {config.path}')
        self._discover()

    def _discover(self) -> None:
        for topic, types in self.get_topic_names_and_types():
            if topic in self._recorded or topic in self._failed:
                continue
            if not selected(topic, self.entries):
                continue
            publishers = self.get_publishers_info_by_topic(topic)
            if not publishers:
                continue  # only subscribers so far: their QoS says nothing of the data
            type_name = types[0]
            try:
                msg_type = message_class(type_name)
            except (ImportError, AttributeError, ValueError) as exc:
                self._failed.add(topic)
                self.get_logger().error(f'not recording {topic}: no type {type_name} ({exc})')
                continue
            qos = subscription_qos([p.qos_profile for p in publishers], self.depth)
            subscription = self.create_subscription(
                msg_type, topic, _never_called, qos, callback_group=self._polled, raw=True
            )
            self._recorded[topic] = (type_name, subscription)
            self.received[topic] = 0
            self.get_logger().info(
                f'recording {topic} [{type_name}] ({qos.reliability.name.lower()}, '
                f'{qos.durability.name.lower()})'
            )

    def _drain(self) -> None:
        """Take and write what arrived on every subscription (at most ``depth`` each)."""
        for topic, (type_name, subscription) in list(self._recorded.items()):
            with subscription.handle:
                for _ in range(self.depth):
                    taken = subscription.handle.take_message(subscription.msg_type, True)
                    if taken is None:
                        break
                    data, info = taken
                    received = int(info['received_timestamp'])
                    self.received[topic] += 1
                    if self._min_interval:
                        if received - self._last_kept.get(topic, -self._min_interval) < (
                            self._min_interval
                        ):
                            continue
                        self._last_kept[topic] = received
                    source = int(info.get('source_timestamp') or received)
                    try:
                        self.recording.write_cdr(topic, type_name, received, data, source)
                    except UoscError as exc:  # e.g. no .msg file for the type
                        self._stop_topic(topic, str(exc))
                        break

    def _flush(self) -> None:
        self._drain()
        self.recording.flush()

    def _stop_topic(self, topic: str, reason: str) -> None:
        self._failed.add(topic)
        entry = self._recorded.pop(topic, None)
        if entry is not None:
            self.destroy_subscription(entry[1])
        self.get_logger().error(f'stopped recording {topic}: {reason}')

    def close(self) -> str:
        """Take what is left, finish the file(s); return what was written, for the log."""
        self._drain()
        self.recording.close()
        files = ', '.join(str(p) for p in self.recording.files) or 'no file (nothing received)'
        return f'wrote {self.recording.message_count} messages to {files}'


def _start(node: RecorderNode) -> SingleThreadedExecutor:
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    return executor


def main(args: list[str] | None = None) -> None:
    """Entry point of ``ros2 run uosc_ros recorder``."""
    run_node(NODE_NAME, RecorderNode, _start, RecorderNode.close, args)


if __name__ == '__main__':
    main()
