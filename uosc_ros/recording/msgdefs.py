"""Complete ROS 2 message definitions (``ros2msg``) from the installed ``.msg`` files.

An MCAP file of the ROS 2 profile carries, for each message type, its schema in the
``ros2msg`` encoding (rosbag2's ``docs/message_definition_encoding.md``): the type's own
``.msg`` text first, then every type it uses, recursively, each after a two-line delimiter
(80 ``=`` characters, then ``MSG: <package>/msg/<Type>``). This module builds that text
from the ``.msg`` files the message packages install under ``share/<package>/msg/`` — in
a ROS install (found through ``AMENT_PREFIX_PATH``) and in the PyPI wheels (this
interpreter's prefix) alike — without rclpy.
"""

from __future__ import annotations

import os
import re
import sys
from functools import cache
from pathlib import Path

from uosc_ros.errors import UoscError

DELIMITER = '=' * 80
PRIMITIVES = frozenset(
    'bool byte char float32 float64 int8 uint8 int16 uint16 int32 uint32 int64 uint64 '
    'string wstring'.split()
)
_TYPE_NAME = re.compile(r'^([A-Za-z][A-Za-z0-9_]*)/(?:msg/)?([A-Za-z][A-Za-z0-9_]*)$')


class MessageDefinitionNotFoundError(UoscError, LookupError):
    """No ``.msg`` file for a type in any of the searched ``share`` directories."""


def normalise_type_name(type_name: str) -> str:
    """``pkg/msg/Type`` for ``pkg/msg/Type`` or ``pkg/Type``.

    :raises ValueError: not a message type name.
    """
    match = _TYPE_NAME.match(type_name.strip())
    if match is None:
        raise ValueError(f'not a ROS 2 message type name: {type_name!r}')
    return f'{match.group(1)}/msg/{match.group(2)}'


def share_prefixes() -> list[Path]:
    """Install prefixes searched for ``share/<package>``: ``AMENT_PREFIX_PATH``, then
    this interpreter's prefix (where the PyPI message wheels install)."""
    prefixes = [Path(p) for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    prefixes.append(Path(sys.prefix))
    return prefixes


def msg_file(type_name: str) -> Path:
    """The ``.msg`` file of ``type_name``.

    :raises MessageDefinitionNotFoundError: in no searched prefix.
    """
    package, _, name = normalise_type_name(type_name).split('/')
    searched = []
    for prefix in share_prefixes():
        candidate = prefix / 'share' / package / 'msg' / f'{name}.msg'
        if candidate.is_file():
            return candidate
        searched.append(str(candidate.parent))
    raise MessageDefinitionNotFoundError(f'no {name}.msg of {package} in {searched}')


def field_types(msg_text: str, package: str) -> list[str]:
    """The non-primitive field types of a ``.msg`` text, as ``pkg/msg/Type``, in order.

    Comments are skipped, and so are constants and defaults, which are always of a primitive
    type; array suffixes (``[]``, ``[N]``, ``[<=N]``) and string bounds (``string<=N``) are
    removed; a type without a package is of ``package`` (the ``.msg`` convention).
    """
    found: list[str] = []
    for raw in msg_text.splitlines():
        line = raw.split('#', 1)[0].strip()
        if not line:
            continue
        base = line.split()[0].split('[', 1)[0].split('<=', 1)[0]
        if base in PRIMITIVES:
            continue
        qualified = base if '/' in base else f'{package}/{base}'
        name = normalise_type_name(qualified)
        if name not in found:
            found.append(name)
    return found


@cache
def complete_definition(type_name: str) -> str:
    """The ``ros2msg`` schema text of ``type_name``: its ``.msg``, then every dependency
    (depth first, each once) after the delimiter and ``MSG: pkg/msg/Type``.

    :raises MessageDefinitionNotFoundError: a type's ``.msg`` file is not installed.
    """
    root = normalise_type_name(type_name)
    parts: list[str] = []
    seen: set[str] = set()
    pending = [root]
    while pending:
        name = pending.pop(0)
        if name in seen:
            continue
        seen.add(name)
        text = msg_file(name).read_text()
        if name == root:
            parts.append(text.rstrip('\n'))
        else:
            parts.append(f'{DELIMITER}\nMSG: {name}\n{text.rstrip(chr(10))}')
        pending[:0] = [dep for dep in field_types(text, name.split('/')[0]) if dep not in seen]
    return '\n'.join(parts) + '\n'
