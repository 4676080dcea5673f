"""uosc_ros.recording (ROS-free): schemas from the installed .msg files, MCAP files that the
mcap library's own reader and rclpy's deserializer read back, size splits, cut files.

Independent references: rclpy's C serializer/deserializer (``rclpy.serialization``) for the
CDR bytes, the generated message classes' field types for the schema dependencies, and the
``mcap`` library's seeking reader (summary, index) for the files.
"""

from __future__ import annotations

import shutil
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Point, Vector3Stamped
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String
from visualization_msgs.msg import Marker, MarkerArray

from uosc_ros.recording.mcap_read import read_messages, recover
from uosc_ros.recording.mcap_writer import (
    Compression,
    McapRecording,
    RecordingClosedError,
    RecordingConfig,
    split_path,
)
from uosc_ros.recording.msgdefs import DELIMITER, complete_definition, normalise_type_name
from uosc_ros.recording.topics import default_output, selected, validate_entries


def type_name(msg: Any) -> str:
    module = type(msg).__module__.split('.')  # e.g. geometry_msgs.msg._vector3_stamped
    return f'{module[0]}/msg/{type(msg).__name__}'


def dependencies(cls: Any, found: set[str] | None = None) -> set[str]:
    """Every message type ``cls`` uses, from the generated class's own field types."""
    found = set() if found is None else found
    for field_type in cls.get_fields_and_field_types().values():
        base = field_type.split('<')[-1].split('[')[0].rstrip('>')
        if '/' not in base:
            continue
        name = normalise_type_name(base)
        if name not in found:
            found.add(name)
            package, _, short = name.split('/')
            module = __import__(f'{package}.msg', fromlist=[short])
            dependencies(getattr(module, short), found)
    return found


def sample_messages() -> list[Any]:
    vec = Vector3Stamped()
    vec.header.frame_id = 'world'
    vec.header.stamp.sec, vec.header.stamp.nanosec = 12, 345
    vec.vector.x, vec.vector.y, vec.vector.z = 1.5, -2.25, 3e-9
    js = JointState(name=['RShSag', 'RShLat'], position=[0.56, -0.2], velocity=[0.1, 0.0])
    js.effort = [1.0, -2.0]
    marker = Marker(ns='arm', id=3, type=Marker.LINE_STRIP, action=Marker.ADD)
    marker.points = [Point(x=0.1, y=0.2, z=0.3), Point(x=-1.0, y=0.0, z=2.0)]
    marker.pose.orientation.w = 1.0
    markers = MarkerArray(markers=[marker, Marker(ns='arm', id=4, type=Marker.SPHERE)])
    status = DiagnosticStatus(name='c', hardware_id='coman_plus_arm', level=DiagnosticStatus.WARN)
    status.values = [KeyValue(key='ticks', value='10')]
    diag = DiagnosticArray(status=[status])
    return [vec, js, markers, diag, Float64MultiArray(data=[1.0, 0.0, 2.5]), String(data='<r/>')]


def test_schema_text_is_the_complete_definition() -> None:
    """For each recorded type the schema holds its own .msg first, then exactly the types
    the generated class uses (transitively), each once after the 80-'=' delimiter."""
    for msg in sample_messages():
        name = type_name(msg)
        text = complete_definition(name)
        blocks = text.split(DELIMITER + '\n')
        listed = [block.splitlines()[0] for block in blocks[1:]]
        assert all(line.startswith('MSG: ') for line in listed)
        names = [line[len('MSG: ') :] for line in listed]
        assert len(names) == len(set(names))
        assert set(names) == dependencies(type(msg)), name


def test_messages_round_trip_through_rclpy_deserialize(tmp_path: Path) -> None:
    """A message written as an object comes back, through rclpy's own deserializer, equal to
    the original; one written as rclpy-serialized CDR comes back byte for byte, with the
    publish time it was given (an object's publish time is its log time); both read by the
    mcap library's seeking reader with the ROS 2 decoder and its summary count."""
    path = tmp_path / 'r.mcap'
    messages = sample_messages()
    serialized = [serialize_message(msg) for msg in messages]  # (padding bytes vary by call)
    with McapRecording(RecordingConfig(path)) as rec:
        for i, msg in enumerate(messages):
            rec.write_message(f'/obj/{i}', type_name(msg), 1000 + i, msg)
            rec.write_cdr(f'/cdr/{i}', type_name(msg), 2000 + i, serialized[i], 1500 + i)
    contents = read_messages(path)
    assert contents.complete
    for i, msg in enumerate(messages):
        (obj,) = contents.on(f'/obj/{i}')
        (cdr,) = contents.on(f'/cdr/{i}')
        assert deserialize_message(obj.data, type(msg)) == msg
        assert cdr.data == serialized[i]
        assert deserialize_message(cdr.data, type(msg)) == msg
        assert (obj.log_time_ns, cdr.log_time_ns) == (1000 + i, 2000 + i)
        assert (obj.publish_time_ns, cdr.publish_time_ns) == (1000 + i, 1500 + i)
        assert obj.type_name == type_name(msg)
    with path.open('rb') as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        assert summary.statistics.message_count == 2 * len(messages)
        decoded = {ch.topic: m for _, ch, _, m in reader.iter_decoded_messages()}
    assert decoded['/obj/0'].vector.y == -2.25
    assert list(decoded['/cdr/1'].position) == [0.56, -0.2]
    assert decoded['/obj/2'].markers[0].points[1].z == 2.0
    assert decoded['/cdr/3'].status[0].hardware_id == 'coman_plus_arm'
    assert decoded['/obj/5'].data == '<r/>'


@pytest.mark.parametrize('compression', list(Compression))
def test_size_splits_are_each_complete_files(tmp_path: Path, compression: Compression) -> None:
    """With max_file_bytes the messages spread over several files, each finished (seeking
    reader with summary) with its own schema; together they hold every message in order."""
    config = RecordingConfig(
        tmp_path / 'split.mcap', max_file_bytes=8192, chunk_bytes=2048, compression=compression
    )
    noise = np.random.default_rng(0).normal(size=(400, 8)).tolist()  # (compresses little)
    with McapRecording(config) as rec:
        for i in range(400):
            rec.write_message(
                '/f', 'std_msgs/msg/Float64MultiArray', i, {'data': [float(i), *noise[i]]}
            )
    assert len(rec.files) >= 3
    assert rec.files == [split_path(config.path, i) for i in range(len(rec.files))]
    assert rec.files[1].name == 'split_1.mcap'
    values = []
    for path in rec.files:
        with path.open('rb') as f:
            reader = make_reader(f, decoder_factories=[DecoderFactory()])
            assert reader.get_summary() is not None
            values += [m.data[0] for _, _, _, m in reader.iter_decoded_messages()]
    assert values == [float(i) for i in range(400)]


def test_a_cut_file_reads_up_to_its_last_flush_and_recovers(tmp_path: Path) -> None:
    """A copy of a file taken after a flush and more writes (what a SIGKILL leaves: no
    summary, a chunk in progress never written) reads back to exactly the flushed messages;
    recover() turns it into a finished file the seeking reader indexes."""
    path = tmp_path / 'live.mcap'
    rec = McapRecording(RecordingConfig(path))
    for i in range(120):
        rec.write_message('/f', 'std_msgs/msg/Float64MultiArray', i, {'data': [float(i)]})
    rec.flush()
    for i in range(120, 150):
        rec.write_message('/f', 'std_msgs/msg/Float64MultiArray', i, {'data': [float(i)]})
    cut = tmp_path / 'cut.mcap'
    shutil.copy(path, cut)
    rec.close()
    contents = read_messages(cut)
    assert not contents.complete
    assert [m.message.data[0] for m in contents.messages] == [float(i) for i in range(120)]
    fixed = tmp_path / 'fixed.mcap'
    assert recover(cut, fixed) == 120
    with fixed.open('rb') as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and summary.statistics is not None
    assert summary.statistics.message_count == 120
    assert read_messages(path).complete and len(read_messages(path).messages) == 150


def test_bad_use_is_a_clear_error(tmp_path: Path) -> None:
    """A topic written with two types, an unknown type, and a write after close raise."""
    rec = McapRecording(RecordingConfig(tmp_path / 'e.mcap'))
    rec.write_message('/t', 'std_msgs/msg/String', 0, {'data': 'a'})
    with pytest.raises(ValueError, match='recorded as std_msgs/msg/String'):
        rec.write_message('/t', 'std_msgs/msg/Float64', 1, {'data': 1.0})
    with pytest.raises(LookupError, match='NoSuchType'):
        rec.write_message('/u', 'std_msgs/msg/NoSuchType', 1, {})
    with pytest.raises(ValueError, match='not a ROS 2 message type'):
        rec.write_message('/v', 'no type', 1, {})
    rec.close()
    with pytest.raises(RecordingClosedError):
        rec.write_message('/t', 'std_msgs/msg/String', 2, {'data': 'b'})
    with pytest.raises(ValueError):
        RecordingConfig(tmp_path / 'x.mcap', max_file_bytes=-1)


def test_topic_selection_and_default_name(tmp_path: Path) -> None:
    """Exact names match only themselves, patterns match below them; relative entries are
    refused; the default file name carries the date and time."""
    entries = ['/joint_states', '/uosc_controller/disturbance/*']
    assert selected('/joint_states', entries)
    assert not selected('/joint_states_extra', entries)
    assert selected('/uosc_controller/disturbance/x_u2', entries)
    assert not selected('/uosc_controller/ee_position', entries)
    with pytest.raises(ValueError):
        validate_entries(['joint_states'])
    with pytest.raises(ValueError):
        validate_entries([])
    when = datetime(2026, 8, 22, 9, 5, 7)
    assert default_output(when, tmp_path) == tmp_path / 'uosc_20260822_090507.mcap'


def test_runner_samples_decode_to_the_arrays_given(tmp_path: Path) -> None:
    """The offline runner's samples (built from NumPy arrays and a simulated time) come back
    through rclpy's deserializer as the messages the nodes publish, with the same values and
    stamps, in a file the mcap reader indexes."""
    from geometry_msgs.msg import PointStamped, PoseStamped
    from std_msgs.msg import Float64

    from uosc_ros.recording import samples

    rng = np.random.default_rng(3)
    q, v, tau, cmd = (rng.normal(size=7) for _ in range(4))
    a, x = rng.normal(size=3), rng.normal(size=3)
    stamp = 12 * 10**9 + 345_678_901  # [ns] simulated time
    names = ['RShSag', 'RShLat', 'RShYaw', 'RElbj', 'RForearmPlate', 'RWrj1', 'RWrj2']
    written = [
        samples.joint_state('/joint_states', stamp, names, q, v, tau),
        samples.float64_array('/effort_controller/commands', stamp, cmd),
        samples.vector3_stamped('/uosc_controller/disturbance/x_u2', stamp, a),
        samples.point_stamped('/uosc_controller/ee_position', stamp, x),
        samples.pose_stamped('/uosc_controller/ee_pose', stamp, x),
        samples.float64('/uosc_controller/qp/cost', stamp, 0.25),
    ]
    path = tmp_path / 'runner.mcap'
    with McapRecording(RecordingConfig(path)) as rec:
        for sample in written:
            rec.write(sample)
    got = {m.topic: m for m in read_messages(path).messages}
    js = deserialize_message(got['/joint_states'].data, JointState)
    assert list(js.name) == names
    assert js.position.tolist() == q.tolist() and js.effort.tolist() == tau.tolist()
    assert (js.header.stamp.sec, js.header.stamp.nanosec) == (12, 345_678_901)
    assert got['/joint_states'].log_time_ns == stamp
    commands = deserialize_message(got['/effort_controller/commands'].data, Float64MultiArray)
    assert commands.data.tolist() == cmd.tolist()
    vec = deserialize_message(got['/uosc_controller/disturbance/x_u2'].data, Vector3Stamped)
    assert [vec.vector.x, vec.vector.y, vec.vector.z] == a.tolist()
    assert vec.header.frame_id == 'world'
    point = deserialize_message(got['/uosc_controller/ee_position'].data, PointStamped)
    assert [point.point.x, point.point.y, point.point.z] == x.tolist()
    pose = deserialize_message(got['/uosc_controller/ee_pose'].data, PoseStamped)
    assert pose.pose.orientation.w == 1.0 and pose.pose.position.z == x[2]
    assert deserialize_message(got['/uosc_controller/qp/cost'].data, Float64).data == 0.25
    with path.open('rb') as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and summary.statistics is not None
    assert summary.statistics.message_count == len(written)


def test_a_file_cut_anywhere_reads_to_a_prefix_of_its_messages(tmp_path: Path) -> None:
    """What a reader sees of a file the recorder is still writing: the finished file cut at
    every 97th byte (inside a record's header, inside a chunk's compressed data, between
    records), or with zeros after the cut (its length already there, its bytes not yet: a
    chunk's data that the zstd decoder rejects as a partial frame), reads without raising,
    to a prefix of the messages, and as incomplete; the whole file reads complete."""
    path = tmp_path / 'whole.mcap'
    with McapRecording(RecordingConfig(path, chunk_bytes=2048)) as rec:
        for i in range(400):
            rec.write_message('/f', 'std_msgs/msg/Float64MultiArray', i, {'data': [float(i)]})
    data = path.read_bytes()
    everything = [float(i) for i in range(400)]
    cut = tmp_path / 'cut.mcap'
    lengths = set()
    for size in range(16, len(data), 97):
        # cut there, or the rest not yet written: the file as long as it will be, zeros
        # beyond the cut (a reader that races the writer's page copies can see that)
        for image in (data[:size], data[:size] + bytes(len(data) - size)):
            cut.write_bytes(image)
            contents = read_messages(cut)
            values = [m.message.data[0] for m in contents.messages]
            assert not contents.complete and values == everything[: len(values)], size
            lengths.add(len(values))
    assert len(lengths) > 3  # the cuts fell inside different chunks
    assert read_messages(path).complete and len(read_messages(path).messages) == 400
