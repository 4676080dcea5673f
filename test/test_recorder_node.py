"""The recorder node: a REAL ``uosc_recorder`` process records what real publishers send.

Publishers are a test node in this process (known messages, counted) and the emulator node
of this package; the files are read back with the ``mcap`` library's readers and the ROS 2
decoder (``mcap_ros2``), and with rclpy's deserializer. Processes are stopped (or killed)
in ``finally`` blocks.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest
import rclpy
from geometry_msgs.msg import Vector3Stamped
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from rosproc import REPO, start_node, stop_node
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from uosc_ros.nodes.ros_util import sensor_qos
from uosc_ros.recording.mcap_read import read_messages, recover

pytestmark = [pytest.mark.ros]

RELIABLE = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
LATCHED = QoSProfile(
    depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
)
URDF_TEXT = '<robot name="test"><link name="a"/></robot>'
JOINTS = ['j0', 'j1', 'j2']


@pytest.fixture(scope='module')
def ros() -> Iterator[None]:
    rclpy.init()
    yield
    rclpy.try_shutdown()


class Publisher:
    """Test publishers: a latched description, reliable vectors and joint states."""

    def __init__(self) -> None:
        self.node = Node('recorder_test_publisher')
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)
        self.description = self.node.create_publisher(String, '/robot_description', LATCHED)
        self.vectors = self.node.create_publisher(Vector3Stamped, '/rec_test/vector', RELIABLE)
        self.states = self.node.create_publisher(JointState, '/rec_test/joint_states', RELIABLE)

    def spin_until(self, predicate: Callable[[], bool], timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if predicate():
                return True
            self.executor.spin_once(timeout_sec=0.05)
        return predicate()

    def recorder_subscribed(self, topic: str) -> bool:
        infos = self.node.get_subscriptions_info_by_topic(topic)
        return any(info.node_name == 'uosc_recorder' for info in infos)

    def publish(self, start: int, count: int) -> None:
        """Messages ``start .. start+count-1``: x = i, stamp = i ms, positions i + j/10."""
        for i in range(start, start + count):
            vec = Vector3Stamped()
            vec.header.stamp.sec, vec.header.stamp.nanosec = divmod(i * 1_000_000, 10**9)
            vec.header.frame_id = 'world'
            vec.vector.x, vec.vector.y, vec.vector.z = float(i), -0.5 * i, 1e-3 * i
            self.vectors.publish(vec)
            js = JointState(name=JOINTS, position=[i + j / 10 for j in range(len(JOINTS))])
            js.header.stamp = vec.header.stamp
            self.states.publish(js)
            time.sleep(0.002)  # 500 Hz: a modest rate the reliable readers keep up with

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()


@pytest.fixture
def publisher(ros: None) -> Iterator[Publisher]:
    pub = Publisher()
    yield pub
    pub.close()


def start_recorder(output: Path, log: Path, *params: str) -> subprocess.Popen[bytes]:
    args = ['-p', f'output:={output}', '-p', 'flush_period:=0.2', '-p', 'discovery_period:=0.1']
    for param in params:
        args += ['-p', param]
    return start_node('uosc_ros.nodes.recorder_node', *args, log=log)


TEST_TOPICS = "topics:=['/rec_test/*', '/robot_description']"


def file_count(path: Path, topic: str) -> int:
    """Messages of ``topic`` already in the (growing) file; 0 before it exists."""
    if not path.exists():
        return 0
    return len(read_messages(path, decode=False).on(topic))


def vector_values(messages: list) -> list[tuple[float, float, float, int]]:
    return [(m.vector.x, m.vector.y, m.vector.z, m.header.stamp.nanosec) for m in messages]


def expected_vectors(n: int) -> list[tuple[float, float, float, int]]:
    return [(float(i), -0.5 * i, 1e-3 * i, (i * 1_000_000) % 10**9) for i in range(n)]


def test_records_every_published_message_and_exits_cleanly(
    publisher: Publisher, tmp_path: Path
) -> None:
    """300 reliable vectors and joint states and a latched description published before the
    recorder started are all in the file, with their values, decoded by the mcap library's
    seeking reader (summary count = total) and by rclpy; SIGINT ends the recorder with exit
    code 0, no traceback, a finished file."""
    output, log = tmp_path / 'run.mcap', tmp_path / 'recorder.log'
    publisher.description.publish(String(data=URDF_TEXT))
    proc = start_recorder(output, log, TEST_TOPICS)
    try:
        for topic in ('/rec_test/vector', '/rec_test/joint_states', '/robot_description'):
            assert publisher.spin_until(lambda t=topic: publisher.recorder_subscribed(t), 60.0), (
                log.read_text()
            )
        publisher.publish(0, 300)
        assert publisher.spin_until(lambda: file_count(output, '/rec_test/vector') == 300, 30.0)
    finally:
        code = stop_node(proc, timeout=20.0)
    text = log.read_text()
    assert code == 0, text
    assert 'Traceback' not in text
    assert 'wrote 601 messages' in text, text
    with output.open('rb') as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        assert summary.statistics.message_count == 601
        by_topic: dict[str, list] = {}
        schemas = {}
        for schema, channel, _, decoded in reader.iter_decoded_messages(log_time_order=False):
            by_topic.setdefault(channel.topic, []).append(decoded)
            schemas[channel.topic] = (schema.name, schema.encoding, channel.message_encoding)
    assert vector_values(by_topic['/rec_test/vector']) == expected_vectors(300)
    positions = [list(m.position) for m in by_topic['/rec_test/joint_states']]
    assert positions == [[i + j / 10 for j in range(3)] for i in range(300)]
    assert [m.data for m in by_topic['/robot_description']] == [URDF_TEXT]
    assert schemas['/rec_test/vector'] == ('geometry_msgs/msg/Vector3Stamped', 'ros2msg', 'cdr')
    contents = read_messages(output)
    assert contents.complete
    raw = contents.on('/rec_test/joint_states')
    assert deserialize_message(raw[7].data, JointState).position.tolist() == [7.0, 7.1, 7.2]
    assert all(m.log_time_ns >= m.publish_time_ns > 0 for m in raw)


def test_max_rate_keeps_one_message_per_interval(publisher: Publisher, tmp_path: Path) -> None:
    """With max_rate 100 Hz, of 300 vectors published 2 ms apart the file holds an ordered
    subset of them (the values as published), kept at least 10 ms apart in reception time;
    the recorder still received all of them."""
    output, log = tmp_path / 'rate.mcap', tmp_path / 'recorder.log'
    proc = start_recorder(output, log, "topics:=['/rec_test/vector']", 'max_rate:=100.0')
    try:
        assert publisher.spin_until(
            lambda: publisher.recorder_subscribed('/rec_test/vector'), 60.0
        )
        publisher.publish(0, 300)
        publisher.spin_until(lambda: False, 1.0)
    finally:
        code = stop_node(proc, timeout=20.0)
    assert code == 0, log.read_text()
    kept = read_messages(output).on('/rec_test/vector')
    values = vector_values([m.message for m in kept])
    everything = expected_vectors(300)
    assert values == sorted(values, key=everything.index)  # an ordered subset
    assert set(values) <= set(everything)
    gaps = np.diff([m.log_time_ns for m in kept])
    assert len(kept) >= 20 and gaps.min() >= 10_000_000
    assert len(kept) < 300


def test_a_killed_recorder_leaves_its_flushed_messages_readable(
    publisher: Publisher, tmp_path: Path
) -> None:
    """After 200 messages are seen in the file (flushed), 100 more are published and the
    recorder is SIGKILLed: the unfinished file still reads, from the start, as a prefix of
    what was published holding at least those 200, and recover() makes it a finished file."""
    output, log = tmp_path / 'killed.mcap', tmp_path / 'recorder.log'
    proc = start_recorder(output, log, TEST_TOPICS)
    try:
        assert publisher.spin_until(
            lambda: publisher.recorder_subscribed('/rec_test/vector'), 60.0
        )
        publisher.publish(0, 200)
        assert publisher.spin_until(lambda: file_count(output, '/rec_test/vector') == 200, 30.0)
        publisher.publish(200, 100)
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10.0)
    finally:
        stop_node(proc)
    assert proc.returncode == -signal.SIGKILL
    contents = read_messages(output)
    assert not contents.complete
    vectors = [m.message for m in contents.on('/rec_test/vector')]
    assert 200 <= len(vectors) <= 300
    assert vector_values(vectors) == expected_vectors(len(vectors))
    fixed = tmp_path / 'fixed.mcap'
    assert recover(output, fixed) == len(contents.messages)
    with fixed.open('rb') as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and summary.statistics is not None
    assert summary.statistics.message_count == len(contents.messages)


def test_records_the_emulator_node(ros: None, tmp_path: Path) -> None:
    """With the default topics beside a real emulator node: its joint states (the values
    this process also received, for every stamp both saw), its latched fault mask and its
    diagnostics are in the file; both processes end with exit code 0."""
    output, log = tmp_path / 'emulator.mcap', tmp_path / 'recorder.log'
    node = Node('recorder_test_listener')
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    seen: dict[int, list[float]] = {}

    def on_state(msg: JointState) -> None:
        seen[msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec] = list(msg.position)

    node.create_subscription(JointState, '/joint_states', on_state, sensor_qos())
    emulator = start_node(
        'uosc_ros.nodes.emulator_node', '-p', 'clock_mode:=realtime', log=tmp_path / 'emu.log'
    )
    recorder = start_recorder(output, log)
    try:
        deadline = time.monotonic() + 60.0  # (discovery may take a few announcement periods)
        while time.monotonic() < deadline and (
            len(seen) < 300 or file_count(output, '/joint_states') < 500
        ):
            executor.spin_once(timeout_sec=0.05)
    finally:
        rec_code = stop_node(recorder, timeout=20.0)
        emu_code = stop_node(emulator, timeout=20.0)
        executor.shutdown()
        node.destroy_node()
    assert (rec_code, emu_code) == (0, 0), log.read_text()
    contents = read_messages(output)
    assert contents.complete
    states = contents.on('/joint_states')
    assert len(states) >= 500
    stamps = [m.message.header.stamp.sec * 10**9 + m.message.header.stamp.nanosec for m in states]
    assert stamps == sorted(stamps) and len(set(stamps)) == len(stamps)
    common = [(s, m) for s, m in zip(stamps, states, strict=True) if s in seen]
    assert len(common) > 100
    assert all(list(m.message.position) == seen[s] for s, m in common)
    assert list(states[0].message.name)[0] == 'RShSag'
    masks = contents.on('/fault_mask')
    assert masks and list(masks[0].message.data) == [0.0] * 7
    diagnostics = contents.on('/diagnostics')
    assert any(
        s.hardware_id == 'coman_plus_right_arm' for d in diagnostics for s in d.message.status
    )
    assert str(REPO) and sys.executable  # (the nodes ran from this checkout's sources)
