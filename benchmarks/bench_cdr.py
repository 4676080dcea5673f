"""Cost of the 1 kHz messages in and out of Python: the CDR codec against rclpy's own path.

For a 7-joint ``sensor_msgs/JointState`` and a 7-value ``std_msgs/Float64MultiArray``:
encode/decode with :mod:`uosc_ros.nodes.cdr` (preallocated template, NumPy views) against
``rclpy.serialization.serialize_message`` / ``deserialize_message`` (what a typed publisher
and subscription do on top of the middleware) and the typed message fill of the old node
code (three ``tolist()`` field assignments). Minimum over 5 repeats of 20 000 calls, µs.

    python benchmarks/bench_cdr.py
"""

from __future__ import annotations

import os
import sys
import timeit
from collections.abc import Callable
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
if __package__ in (None, ''):  # run as a script from a source checkout
    sys.path.insert(0, str(REPO))

from rclpy.serialization import deserialize_message, serialize_message  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float64MultiArray  # noqa: E402

from uosc_ros.nodes.cdr import (  # noqa: E402
    Float64ArrayDecoder,
    Float64ArrayEncoder,
    JointStateDecoder,
    JointStateEncoder,
    decode_joint_state,
)
from uosc_ros.nodes.ros_util import arrays_to_joint_state  # noqa: E402

JOINTS = ['RShSag', 'RShLat', 'RShYaw', 'RElbj', 'RForearmPlate', 'RWrj1', 'RWrj2']


def per_call_us(fn: Callable[[], object], n: int = 20_000) -> float:
    return min(timeit.repeat(fn, number=n, repeat=5)) / n * 1e6


def main() -> int:
    rng = np.random.default_rng(0)
    q, v, e = rng.normal(size=(3, 7))
    msg = arrays_to_joint_state(JOINTS, q, v, e)
    typed = serialize_message(msg)  # rclpy's bytes: uninitialised padding, slack at the end
    encoder, decoder = JointStateEncoder(JOINTS), JointStateDecoder(JOINTS)
    ours = encoder.encode(1, 2, q, v, e)

    def typed_fill() -> None:
        msg.position, msg.velocity, msg.effort = q.tolist(), v.tolist(), e.tolist()

    cmd = Float64MultiArray(data=q.tolist())
    cmd_typed = serialize_message(cmd)
    cmd_encoder, cmd_decoder = Float64ArrayEncoder(7), Float64ArrayDecoder(7)
    cmd_ours = cmd_encoder.encode(q)
    rows = [
        ('JointState: encode (stamp + 21 floats into the template)',
         lambda: encoder.encode(1, 2, q, v, e)),
        ('JointState: typed fill (3 × tolist) + serialize_message',
         lambda: (typed_fill(), serialize_message(msg))),
        ('JointState: decode, own bytes (template match, views)', lambda: decoder.decode(ours)),
        ("JointState: decode, rclpy's bytes (piecewise match)", lambda: decoder.decode(typed)),
        ('JointState: decode, field by field (other names)', lambda: decode_joint_state(ours)),
        ('JointState: deserialize_message', lambda: deserialize_message(typed, JointState)),
        ('Float64MultiArray: encode', lambda: cmd_encoder.encode(q)),
        ('Float64MultiArray: data = tolist() + serialize_message',
         lambda: (setattr(cmd, 'data', q.tolist()), serialize_message(cmd))),
        ('Float64MultiArray: decode', lambda: cmd_decoder.decode(cmd_ours)),
        ('Float64MultiArray: deserialize_message',
         lambda: deserialize_message(cmd_typed, Float64MultiArray)),
    ]  # fmt: skip
    print(f'load {os.getloadavg()[0]:.2f}\n\n| operation | µs per call |\n| --- | --- |')
    for label, fn in rows:
        print(f'| {label} | {per_call_us(fn):.2f} |')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
