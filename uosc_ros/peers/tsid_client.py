"""Client of the TSID peer: runs ``tsid_server.py`` in ``.venv-tsid`` and talks to it per tick.

TSID 1.7.1 needs Pinocchio 3.4 and the package runs on Pinocchio 4, so TSID cannot be
imported here; :class:`TsidPeer` starts the server with the interpreter of ``.venv-tsid``
(built by ``scripts/setup_tsid_env.sh``) and exchanges one binary request and reply per
tick over its stdin/stdout (layout in ``uosc_ros.peers.tsid_server``). The peer solves the
same end-effector task (3-D, or the 6-D pose) with the same gains (eq. 11) as the
package's controller.
"""

from __future__ import annotations

import io
import os
import select
import subprocess
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import cast

import numpy as np

from uosc_ros.config import COMAN_JOINTS
from uosc_ros.errors import MalformedInputError, UoscError
from uosc_ros.model import RobotModel
from uosc_ros.resources import urdf_path
from uosc_ros.types import ControllerStep, TaskTarget

REPO_ROOT = Path(__file__).resolve().parents[2]
SERVER = Path(__file__).resolve().with_name('tsid_server.py')
SETUP_SCRIPT = REPO_ROOT / 'scripts' / 'setup_tsid_env.sh'
STATUS_NAMES = {0: 'ok', 1: 'qp_failed', 2: 'malformed', 3: 'exception', 4: 'relaxed'}


class TsidUnavailableError(UoscError, RuntimeError):
    """The TSID environment is missing or the server did not start."""


def tsid_venv() -> Path:
    """The TSID virtual environment: ``$UOSC_TSID_VENV`` or ``<repo>/.venv-tsid``."""
    return Path(os.environ.get('UOSC_TSID_VENV', REPO_ROOT / '.venv-tsid'))


def tsid_python() -> Path:
    """The interpreter of the TSID environment.

    :raises TsidUnavailableError: the environment does not exist.
    """
    python = tsid_venv() / 'bin' / 'python'
    if not python.exists():
        raise TsidUnavailableError(
            f'no TSID environment at {tsid_venv()}: run scripts/setup_tsid_env.sh '
            '(it builds .venv-tsid with tsid==1.7.1 and pin==3.4.0)'
        )
    return python


def ensure_tsid_env(timeout: float = 900.0) -> Path:
    """Build the TSID environment if needed (``scripts/setup_tsid_env.sh``); return its python.

    :raises TsidUnavailableError: the script failed.
    """
    env = dict(os.environ, UOSC_TSID_VENV=str(tsid_venv()))
    result = subprocess.run(
        ['bash', str(SETUP_SCRIPT)], capture_output=True, text=True, timeout=timeout, env=env
    )
    if result.returncode != 0:
        raise TsidUnavailableError(
            f'scripts/setup_tsid_env.sh failed ({result.returncode}): {result.stderr[-2000:]}'
        )
    return tsid_python()


@dataclass(frozen=True)
class TsidSettings:
    """What the TSID peer solves: the package's end-effector task with the same gains.

    :param urdf: URDF of the arm (empty: the packaged COMAN+ right arm).
    :param joints: joint order of every array; must be the URDF's moving joints in order.
    :param kp: [1/s²], ``kv`` [1/s]: gains of the task reference, eq. 11.
    :param kvj: [1/s], ``kpj`` [1/s²]: posture-task gains (acceleration level).
    :param posture: posture reference; empty means the first measured q.
    :param posture_weight: weight of the posture task against 1.0 for the end effector.
    :param bounds: ``'posvelacc'`` adds TSID's joint position/velocity/acceleration
        bounds on actuated joints, ``'none'`` only the torque bounds.
    :param dt: control period [s], used by the joint bounds.
    :param task: ``'position'`` (3 linear rows) or ``'pose'`` (6 rows, the orientation with
        ``kp_orientation``, ``kv_orientation``; every target must carry a rotation).
    :param mask: ``pose`` only: the six rows' mask (1 kept, 0 free: TSID's ``setMask``, in
        the world-aligned frame as ``task.rows``); empty: all six.
    """

    urdf: str = ''
    joints: tuple[str, ...] = COMAN_JOINTS
    ee_frame: str = 'RBall'
    kp: float = 400.0
    kv: float = 40.0
    kvj: float = 40.0
    kpj: float = 0.0
    posture: tuple[float, ...] = ()
    posture_weight: float = 1e-5
    bounds: str = 'posvelacc'
    dt: float = 1e-3
    task: str = 'position'  # 'pose': TaskSE3Equality on all six rows (targets need R_d)
    kp_orientation: float = 400.0  # [1/s²] pose
    kv_orientation: float = 40.0  # [1/s] pose
    mask: tuple[float, ...] = ()  # pose: TSID's setMask of the six rows (1 kept); (): all


class TsidPeer:
    """TSID solving the end-effector task of the package, one :meth:`step` per tick.

    :param settings: the task, gains and bounds.
    :param python: interpreter to run the server with (default: ``.venv-tsid``).
    :param timeout: seconds to wait for the server to start.
    """

    def __init__(
        self,
        settings: TsidSettings | None = None,
        python: str | Path | None = None,
        timeout: float = 60.0,
    ) -> None:
        s = self.settings = settings or TsidSettings()
        joints = s.joints
        urdf = s.urdf or str(urdf_path())
        self.k = k = len(joints)
        interpreter = Path(python) if python is not None else tsid_python()
        options = {
            'urdf': urdf,
            'ee-frame': s.ee_frame,
            'joints': ','.join(joints),
            'kp': repr(float(s.kp)),
            'kv': repr(float(s.kv)),
            'kvj': repr(float(s.kvj)),
            'kpj': repr(float(s.kpj)),
            'posture-weight': repr(float(s.posture_weight)),
            'bounds': s.bounds,
            'dt': repr(float(s.dt)),
            'task': s.task,
            'kp-orientation': repr(float(s.kp_orientation)),
            'kv-orientation': repr(float(s.kv_orientation)),
        }
        if s.posture:
            options['posture'] = ','.join(repr(float(p)) for p in s.posture)
        if s.mask:
            options['mask'] = ','.join(repr(float(m)) for m in s.mask)
        # --name=value: a value starting with '-' must not read as an option.
        cmd = [str(interpreter), str(SERVER)] + [
            f'--{name}={value}' for name, value in options.items()
        ]
        # stderr to a file: a pipe nobody reads could fill up and block the server.
        self._stderr = tempfile.TemporaryFile()
        self._proc = subprocess.Popen(
            cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=self._stderr, bufsize=0
        )
        self.pose = s.task == 'pose'
        self._request = np.zeros(3 * k + 10 + (15 if self.pose else 0), dtype='<f8')
        self._reply_bytes = bytearray(8 * (k + 2))
        self._reply = np.frombuffer(self._reply_bytes, dtype='<f8')
        self.status = 'not_started'
        self.round_trip_time = 0.0  # [s] of the last step, pipes included
        header = self._read(8, timeout)
        if header is None or int(np.frombuffer(header, dtype='<f8')[0]) != k:
            self.close()
            raise TsidUnavailableError(f'TSID server did not start: {self.server_log()}')
        # The server accepted the arm: the same joints, so the model builds too.
        self.effort = RobotModel(urdf, s.ee_frame, list(joints)).limits.effort

    def _read(self, n: int, timeout: float | None = None) -> bytes | None:
        """Exactly ``n`` bytes of the server's stdout, or None at EOF or after ``timeout``."""
        assert self._proc.stdout is not None
        if timeout is not None:
            ready, _, _ = select.select([self._proc.stdout], [], [], timeout)
            if not ready:
                return None
        data = b''
        while len(data) < n:
            chunk = self._proc.stdout.read(n - len(data))
            if not chunk:
                return None
            data += chunk
        return data

    def server_log(self) -> str:
        """What the server wrote to stderr so far (its last 4 kB)."""
        self._stderr.seek(0)
        return self._stderr.read().decode(errors='replace')[-4000:]

    def step(
        self,
        q: np.ndarray,
        v: np.ndarray,
        target: TaskTarget,
        mask: np.ndarray,
        t: float,
        effort: np.ndarray | None = None,
    ) -> ControllerStep:
        """TSID's torque for measured (q, q̇), a task target and a fault mask, as a
        :class:`~uosc_ros.types.Controller`: ``tau`` clipped to the effort
        limits and 0 on failed joints, ``tau_raw`` TSID's reply, the compute time measured
        inside the server, ``status`` how it answered (``'ok'``, ``'relaxed'``, ...).

        :raises MalformedInputError: wrong shapes or non-finite inputs.
        :raises TsidUnavailableError: the server died.
        """
        raw, compute = self.solve(q, v, target, mask, t)
        tau = np.clip(raw, -self.effort, self.effort)
        tau[np.asarray(mask) != 0.0] = 0.0
        return ControllerStep(tau, raw, compute, self.status)

    def solve(
        self, q: np.ndarray, v: np.ndarray, target: TaskTarget, mask: np.ndarray, t: float = 0.0
    ) -> tuple[np.ndarray, float]:
        """TSID's raw torque [N·m] (k,) and its compute time [s] (see :meth:`step`)."""
        k = self.k
        req = self._request
        try:
            req[:k] = q
            req[k : 2 * k] = v
            req[2 * k : 2 * k + 3] = target.x
            req[2 * k + 3 : 2 * k + 6] = target.xd[:3]
            req[2 * k + 6 : 2 * k + 9] = target.xdd[:3]
            req[2 * k + 9 : 3 * k + 9] = mask
            if self.pose:
                self._set_orientation(target, req[3 * k + 10 :])
        except ValueError as exc:
            raise MalformedInputError(f'TSID request: {exc}') from exc
        req[3 * k + 9] = t
        if not np.all(np.isfinite(req)):
            raise MalformedInputError('TSID request contains NaN or Inf')
        fault = req[2 * k + 9 : 3 * k + 9]
        if not np.all((fault == 0.0) | (fault == 1.0)):
            raise MalformedInputError(f'fault mask values must be 0 or 1, got {fault.tolist()}')
        assert self._proc.stdin is not None and self._proc.stdout is not None
        t0 = time.perf_counter()
        try:
            self._proc.stdin.write(req.tobytes())
            got = cast(io.RawIOBase, self._proc.stdout).readinto(self._reply_bytes)
        except (BrokenPipeError, OSError) as exc:
            raise TsidUnavailableError(f'TSID server died: {self.server_log()}') from exc
        if got != len(self._reply_bytes):
            tail = self._read(len(self._reply_bytes) - (got or 0))
            if tail is None:
                raise TsidUnavailableError(f'TSID server died: {self.server_log()}')
            self._reply_bytes[got or 0 :] = tail
        self.round_trip_time = time.perf_counter() - t0
        self.status = STATUS_NAMES.get(int(self._reply[k + 1]), 'unknown')
        return self._reply[:k].copy(), float(self._reply[k])

    @staticmethod
    def _set_orientation(target: TaskTarget, out: np.ndarray) -> None:
        """R_d (column-major), ω_d, ω̇_d of a pose target into the request's tail."""
        if target.rotation is None:
            raise MalformedInputError('the pose task needs targets with a rotation')
        out[:9] = target.rotation.flatten(order='F')
        for sl, given in ((slice(9, 12), target.xd), (slice(12, 15), target.xdd)):
            out[sl] = given[3:] if given.shape[0] == 6 else 0.0

    def close(self) -> int | None:
        """Close the server's stdin (it exits on EOF) and wait for it; return its exit code."""
        proc = self._proc
        if proc.stdin is not None and not proc.stdin.closed:
            try:
                proc.stdin.close()
            except OSError:
                pass
        try:
            code = proc.wait(timeout=10.0)
        except subprocess.TimeoutExpired:
            proc.kill()
            code = proc.wait()
        if proc.stdout is not None:
            proc.stdout.close()
        return code

    def __enter__(self) -> TsidPeer:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
        self._stderr.close()
