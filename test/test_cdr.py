"""The CDR codecs of the 1 kHz messages against rclpy's own serialization.

The chain of evidence: an independent XCDR1 writer written here from the format's rules
(:func:`reference_joint_state`, :func:`reference_float64_array`) agrees with
``rclpy.serialization.serialize_message`` on every byte that is not padding (rclpy leaves
padding uninitialised and its buffer has slack at the end); the codec's encoders agree
with that writer on every byte, padding included (zero); ``deserialize_message`` reads the
encoders' bytes back to the same message; the decoders read rclpy's bytes (garbage padding
and all) and the reference's big-endian bytes to the fields ``deserialize_message`` gives.
Malformed buffers: whatever rclpy cannot deserialize, the decoders reject with
``MalformedInputError``, and whatever it can, they read to the same fields.
"""

from __future__ import annotations

import struct
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from uosc_ros.errors import MalformedInputError
from uosc_ros.nodes.cdr import (
    Float64ArrayDecoder,
    Float64ArrayEncoder,
    JointStateDecoder,
    JointStateEncoder,
    decode_float64_array,
    decode_joint_state,
)

JOINTS = ['RShSag', 'RShLat', 'RShYaw', 'RElbj', 'RForearmPlate', 'RWrj1', 'RWrj2']
# Reproducible: the same 150 examples on every run and machine (derandomize), and no example
# database carrying a failure found once into later runs (or into another checkout's).
SETTINGS = settings(
    max_examples=150,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.too_slow],
)

names_st = st.text(st.characters(blacklist_characters='\x00', codec='utf-8'), max_size=12)
floats_st = st.floats(allow_nan=True, allow_infinity=True, width=64)
stamp_st = st.tuples(st.integers(-(2**31), 2**31 - 1), st.integers(0, 2**32 - 1))


class Reference:
    """A plain XCDR1 writer: fields in order, each aligned to its size from byte 4."""

    def __init__(self, order: str = '<', pad: int = 0) -> None:
        self.order, self.pad = order, pad
        self.data = bytearray(b'\x00\x01\x00\x00' if order == '<' else b'\x00\x00\x00\x00')
        self.padding: list[int] = []

    def align(self, n: int) -> None:
        while (len(self.data) - 4) % n:
            self.padding.append(len(self.data))
            self.data.append(self.pad)

    def prim(self, fmt: str, value: float) -> None:
        self.align(struct.calcsize(fmt))
        self.data += struct.pack(self.order + fmt, value)

    def string(self, text: str) -> None:
        raw = text.encode('utf-8') + b'\x00'
        self.prim('I', len(raw))
        self.data += raw

    def doubles(self, values: list[float]) -> None:
        self.prim('I', len(values))
        for value in values:
            self.prim('d', value)


def reference_joint_state(msg: JointState, order: str = '<', pad: int = 0) -> Reference:
    ref = Reference(order, pad)
    ref.prim('i', msg.header.stamp.sec)
    ref.prim('I', msg.header.stamp.nanosec)
    ref.string(msg.header.frame_id)
    ref.prim('I', len(msg.name))
    for name in msg.name:
        ref.string(name)
    for values in (msg.position, msg.velocity, msg.effort):
        ref.doubles(list(values))
    return ref


def reference_float64_array(msg: Float64MultiArray, order: str = '<', pad: int = 0) -> Reference:
    ref = Reference(order, pad)
    ref.prim('I', len(msg.layout.dim))
    for dim in msg.layout.dim:
        ref.string(dim.label)
        ref.prim('I', dim.size)
        ref.prim('I', dim.stride)
    ref.prim('I', msg.layout.data_offset)
    ref.doubles(list(msg.data))
    return ref


def same_meaningful_bytes(ours: bytes, ref: Reference, rclpy_bytes: bytes) -> None:
    """``rclpy_bytes`` is ``ref`` on every non-padding byte, then only slack."""
    assert len(rclpy_bytes) >= len(ref.data)
    keep = np.ones(len(ref.data), bool)
    keep[ref.padding] = False
    theirs = np.frombuffer(rclpy_bytes[: len(ref.data)], np.uint8)
    assert np.array_equal(theirs[keep], np.frombuffer(bytes(ref.data), np.uint8)[keep])
    assert ours == bytes(ref.data)  # the codec: every byte, zero padding


def bits(values: object) -> bytes:
    return np.asarray(values, dtype='<f8').tobytes()


def js_tuple(x: Any) -> tuple[object, ...]:
    """Every field of a JointState message or of decoded fields, floats as their bits."""
    if isinstance(x, JointState):
        head = (x.header.stamp.sec, x.header.stamp.nanosec, x.header.frame_id, list(x.name))
        floats = (x.position, x.velocity, x.effort)
    else:
        head = (x.stamp_sec, x.stamp_nanosec, x.frame_id, list(x.name))
        floats = (x.position, x.velocity, x.effort)
    return head + tuple(bits(f) for f in floats)


def assert_joint_state_fields(fields: Any, msg: Any) -> None:
    assert js_tuple(fields) == js_tuple(msg)


def joint_state(stamp: tuple[int, int], frame: str, names: list[str],
                arrays: list[list[float]]) -> JointState:  # fmt: skip
    msg = JointState()
    msg.header.stamp.sec, msg.header.stamp.nanosec = stamp
    msg.header.frame_id = frame
    msg.name = names
    msg.position, msg.velocity, msg.effort = arrays
    return msg


@SETTINGS
@given(
    names=st.lists(names_st, min_size=1, max_size=9),
    frame=names_st,
    stamp=stamp_st,
    data=st.data(),
)
def test_joint_state_encoder_is_rclpy_serialization(
    names: list[str], frame: str, stamp: tuple[int, int], data: st.DataObject
) -> None:
    """For any names, frame, stamp and float values (NaN, ±inf, −0 included) the encoder's
    bytes are rclpy's on every field byte (padding zero, no slack), rclpy reads them back
    to the same message, and the decoder reads rclpy's own bytes to every field."""
    n = len(names)
    arrays = [data.draw(st.lists(floats_st, min_size=n, max_size=n)) for _ in range(3)]
    msg = joint_state(stamp, frame, names, arrays)
    ours = JointStateEncoder(names, frame).encode(*stamp, *arrays)
    same_meaningful_bytes(ours, reference_joint_state(msg), serialize_message(msg))
    back = deserialize_message(ours, JointState)
    assert back.name == names and back.header.frame_id == frame
    assert_joint_state_fields(decode_joint_state(ours), back)
    for decoder in (JointStateDecoder(names, frame), JointStateDecoder(JOINTS)):
        assert_joint_state_fields(decoder.decode(serialize_message(msg)), msg)
        assert_joint_state_fields(decoder.decode(ours), msg)


@SETTINGS
@given(
    order=st.permutations(JOINTS),
    extra=st.lists(names_st, max_size=3),
    lengths=st.tuples(*[st.integers(0, 10)] * 3),
    frame=names_st,
    stamp=stamp_st,
    data=st.data(),
)
def test_joint_state_decoder_reads_any_message(
    order: list[str],
    extra: list[str],
    lengths: tuple[int, int, int],
    frame: str,
    stamp: tuple[int, int],
    data: st.DataObject,
) -> None:
    """Other joint orders, extra joints, arrays of any length (the wrong ones included: the
    supervisor rejects those) and any frame: the decoder gives rclpy's fields, for rclpy's
    bytes and for big-endian CDR, which rclpy reads to the same message."""
    names = list(order) + extra
    arrays = [data.draw(st.lists(floats_st, min_size=k, max_size=k)) for k in lengths]
    msg = joint_state(stamp, frame, names, arrays)
    decoder = JointStateDecoder(JOINTS)
    assert_joint_state_fields(decoder.decode(serialize_message(msg)), msg)
    big = bytes(reference_joint_state(msg, '>', pad=0xA5).data)
    assert_joint_state_fields(deserialize_message(big, JointState), msg)
    assert_joint_state_fields(decoder.decode(big), msg)


def test_joint_state_fast_path_equals_general_path() -> None:
    """The template comparison (own bytes, and rclpy's with garbage padding) returns what
    the field-by-field parser returns, with the decoder's name list; a message with the
    same names but arrays of other lengths is parsed field by field, not read as the
    template's."""
    rng = np.random.default_rng(3)
    q, v, e = rng.normal(size=(3, 7))
    encoder, decoder = JointStateEncoder(JOINTS), JointStateDecoder(JOINTS)
    msg = joint_state((12, 345), '', JOINTS, [q.tolist(), v.tolist(), e.tolist()])
    for buf in (encoder.encode(12, 345, q, v, e), serialize_message(msg)):
        fast, general = decoder.decode(buf), decode_joint_state(buf)
        assert fast.name is decoder.joint_names
        assert fast[:4] == general[:4]
        for a, b in zip(fast[4:], general[4:], strict=True):
            assert bits(a) == bits(b)
        assert fast.stamp_seconds == 12 + 345e-9
    # The decoder's names, then arrays of other lengths (no efforts, one effort more, one
    # velocity short): the template's prefix matches, the counts do not; the general parser
    # reads them.
    longer = [*e.tolist(), 1.0]
    for arrays in (
        [q.tolist(), v.tolist(), []],
        [q.tolist(), v.tolist(), longer],
        [q.tolist(), v[:6].tolist(), e.tolist()],
    ):
        buf = serialize_message(joint_state((12, 345), '', JOINTS, arrays))
        fast, general = decoder.decode(buf), decode_joint_state(buf)
        assert [len(a) for a in fast[4:]] == [len(a) for a in arrays]
        for a, b in zip(fast[4:], general[4:], strict=True):
            assert bits(a) == bits(b)


@SETTINGS
@given(
    dims=st.lists(
        st.tuples(names_st, st.integers(0, 2**32 - 1), st.integers(0, 2**32 - 1)), max_size=3
    ),  # fmt: skip
    offset=st.integers(0, 2**32 - 1),
    values=st.lists(floats_st, max_size=12),
)
def test_float64_array_codec_is_rclpy_serialization(
    dims: list[tuple[str, int, int]], offset: int, values: list[float]
) -> None:
    """Float64MultiArray with any layout and data: the decoder reads rclpy's bytes and
    big-endian CDR to every field; without layout the encoder's bytes are rclpy's."""
    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label=a, size=b, stride=c) for a, b, c in dims]
    msg.layout.data_offset = offset
    msg.data = values
    for buf in (serialize_message(msg), bytes(reference_float64_array(msg, '>', 0x5A).data)):
        for fields in (Float64ArrayDecoder(7).decode(buf), decode_float64_array(buf)):
            assert [tuple(d) for d in fields.dim] == dims
            assert fields.data_offset == offset
            assert bits(fields.data) == bits(values)
    if values:
        plain = Float64MultiArray(data=values)
        ours = Float64ArrayEncoder(len(values)).encode(values)
        same_meaningful_bytes(ours, reference_float64_array(plain), serialize_message(plain))
        assert bits(deserialize_message(ours, Float64MultiArray).data) == bits(values)
        assert bits(Float64ArrayDecoder(len(values)).decode(ours).data) == bits(values)
        if len(values) > 1:  # a decoder for fewer values still reads all of them
            assert bits(Float64ArrayDecoder(len(values) - 1).decode(ours).data) == bits(values)


def test_encoders_reject_wrong_lengths() -> None:
    """An array that is not of the codec's length is an error, not a short message."""
    encoder = JointStateEncoder(JOINTS)
    with pytest.raises(MalformedInputError):
        encoder.encode(0, 0, np.zeros(6), np.zeros(7), np.zeros(7))
    with pytest.raises(MalformedInputError):
        encoder.encode(0, 2**32, np.zeros(7), np.zeros(7), np.zeros(7))
    with pytest.raises(MalformedInputError):
        Float64ArrayEncoder(7).encode(np.zeros(8))
    with pytest.raises(ValueError):
        JointStateEncoder(['a\x00b'])


def rclpy_reads(buf: bytes, msg_type: type) -> Any:
    try:
        return deserialize_message(buf, msg_type)
    except Exception:
        return None


def full_message() -> JointState:
    rng = np.random.default_rng(1)
    arrays = [rng.normal(size=7).tolist() for _ in range(3)]
    return joint_state((7, 8), 'base', JOINTS, arrays)


def test_truncated_buffers_are_rejected() -> None:
    """Every prefix shorter than the message, for both messages and both decoders, is a
    ``MalformedInputError`` (rclpy cannot read them either); so are non-bytes and unknown
    encapsulations (XCDR2 among them)."""
    js = bytes(reference_joint_state(full_message()).data)
    fa = Float64ArrayEncoder(7).encode(np.arange(7.0))
    cases = [
        (js, JointState, (JointStateDecoder(JOINTS).decode, decode_joint_state)),
        (fa, Float64MultiArray, (Float64ArrayDecoder(7).decode, decode_float64_array)),
    ]
    for full, msg_type, decoders in cases:
        for cut in range(len(full)):
            assert rclpy_reads(full[:cut], msg_type) is None
            for decode in decoders:
                with pytest.raises(MalformedInputError):
                    decode(full[:cut])
        for bad in (b'\x00\x06' + full[2:], b'\x01\x00' + full[2:], 'text', None):
            for decode in decoders:
                with pytest.raises(MalformedInputError):
                    decode(bad)  # type: ignore[arg-type]


def meaningful(ref: Reference, buf: bytes) -> bool:
    """``buf`` holds ``ref`` on every non-padding byte (a reading that accounts for it)."""
    if len(buf) < len(ref.data):
        return False
    keep = np.ones(len(ref.data), bool)
    keep[ref.padding] = False
    theirs = np.frombuffer(buf[: len(ref.data)], np.uint8)[keep]
    return bool(np.array_equal(theirs, np.frombuffer(bytes(ref.data), np.uint8)[keep]))


@SETTINGS
@given(data=st.data())
def test_corrupted_buffers_agree_with_rclpy(data: st.DataObject) -> None:
    """Random byte changes and cuts in a valid JointState or Float64MultiArray: when rclpy
    cannot read the result, the decoders raise ``MalformedInputError``; when they read it,
    they give rclpy's fields. When they reject what rclpy reads, rclpy's reading is partial
    (for a nested sequence that overflows the buffer rclpy returns what it had read): its
    message does not serialize back to the buffer."""
    msg = full_message()
    good_js = bytes(reference_joint_state(msg).data)
    good_fa = Float64ArrayEncoder(7).encode(np.arange(7.0))
    for good, msg_type in ((good_js, JointState), (good_fa, Float64MultiArray)):
        buf = bytearray(good)
        for _ in range(data.draw(st.integers(1, 4))):
            at = data.draw(st.integers(0, len(buf) - 1))
            buf[at] = data.draw(st.sampled_from([0, 1, 2, 7, 0x80, 0xFF]))
        if data.draw(st.booleans()):
            buf = buf[: data.draw(st.integers(0, len(buf)))]
        raw = bytes(buf)
        theirs = rclpy_reads(raw, msg_type)
        if msg_type is JointState:
            decoders: tuple[Any, ...] = (JointStateDecoder(JOINTS).decode, decode_joint_state)
        else:
            decoders = (Float64ArrayDecoder(7).decode, decode_float64_array)
        for decode in decoders:
            try:
                fields: Any = decode(raw)
            except MalformedInputError:
                if theirs is not None:
                    ref = (
                        reference_joint_state(theirs)
                        if isinstance(theirs, JointState)
                        else reference_float64_array(theirs)
                    )
                    assert not meaningful(ref, raw)
                continue
            assert theirs is not None
            if msg_type is JointState:
                assert_joint_state_fields(fields, theirs)
            else:
                assert bits(fields.data) == bits(theirs.data)
                assert fields.data_offset == theirs.layout.data_offset
                dims = [(d.label, d.size, d.stride) for d in theirs.layout.dim]
                assert [tuple(d) for d in fields.dim] == dims
