"""What a grid's results were computed with: the code's version, the machine, the threads.

The code version is a hash of the package's sources and data (``*.py``, the configuration,
the URDFs) as installed where it runs, so a worker of a cluster that runs other code is
told apart from one that runs the same, whatever git says (:func:`code_version`).
"""

from __future__ import annotations

import hashlib
import os
import platform
import subprocess
from dataclasses import asdict, dataclass
from functools import lru_cache
from pathlib import Path

import uosc_ros
from uosc_ros.resources import share_dir

SUFFIXES = ('.py', '.yaml', '.urdf')


def _files(root: Path) -> list[Path]:
    return sorted(p for p in root.rglob('*') if p.suffix in SUFFIXES and p.is_file()
                  and '__pycache__' not in p.parts)  # fmt: skip


@lru_cache(maxsize=1)
def code_version() -> str:
    """sha256 (16 hex digits) over the package's files and the share directory's config
    and URDFs, by relative path and content."""
    digest = hashlib.sha256()
    package = Path(uosc_ros.__file__).resolve().parent
    share = share_dir()
    for root, label in ((package, 'uosc_ros'), (share / 'config', 'config'),
                        (share / 'urdf', 'urdf')):  # fmt: skip
        for path in _files(root) if root.is_dir() else []:
            digest.update(f'{label}/{path.relative_to(root)}\0'.encode())
            digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


def git_revision() -> str:
    """``git describe --always --dirty`` of the source tree, or '' outside a checkout."""
    root = Path(uosc_ros.__file__).resolve().parent.parent
    try:
        out = subprocess.run(['git', 'describe', '--always', '--dirty'], cwd=root,
                             capture_output=True, text=True, timeout=10, check=False)  # fmt: skip
    except (OSError, subprocess.SubprocessError):
        return ''
    return out.stdout.strip() if out.returncode == 0 else ''


@dataclass(frozen=True)
class Provenance:
    """Stored with every grid's results."""

    code_version: str
    git: str
    machine: str  # host name, processor, cores
    python: str
    timing: dict[str, object]  # the plan clock: its mode and coefficients
    seed: int | None
    executor: str  # serial, a local cluster of N workers, or the scheduler's address
    threads: dict[str, str]  # the client's thread variables (the workers' are all 1)

    def as_dict(self) -> dict[str, object]:
        return asdict(self)


def machine() -> str:
    """Host name, processor and core count of this machine."""
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path('/proc/cpuinfo').read_text().splitlines():
            if line.startswith('model name'):
                cpu = line.split(':', 1)[1].strip()
                break
    except OSError:
        pass
    return f'{platform.node()} · {cpu} · {os.cpu_count()} cores'
