"""Small helpers shared by the nodes: QoS profiles, message <-> array conversions, and the
process's entry point (:func:`run_node`: init, spin, shut down).

Only this package's nodes import it, so importing the ROS-free core never imports rclpy.
"""

from __future__ import annotations

import os
import signal
import threading
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from numpy.typing import ArrayLike, NDArray
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
)
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from uosc_ros.config import ExecutorKind
from uosc_ros.errors import ConfigError, MalformedInputError
from uosc_ros.supervision.diagnostics import Level

FloatArray = NDArray[np.float64]
NodeT = TypeVar('NodeT', bound=Node)


def sensor_qos() -> QoSProfile:
    """QoS of high-rate measurements (``/joint_states``): best effort, depth 1, volatile.

    Only the newest sample matters on the 1 kHz path; a lost one is replaced 1 ms later.
    """
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=1,
        reliability=ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.VOLATILE,
    )


def fault_mask_qos() -> QoSProfile:
    """QoS of ``/fault_mask``: reliable, transient local, depth 1 (late joiners get it)."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=1,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL,
    )


def command_qos() -> QoSProfile:
    """QoS of torque commands: reliable, depth 1, volatile.

    Reliable so that a lockstep emulator (one physics step per command) never loses a step;
    depth 1 so a slow consumer only ever sees the newest command. A best-effort subscriber
    is still compatible with it.
    """
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=1,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.VOLATILE,
    )


_LEVELS = {
    Level.OK: DiagnosticStatus.OK,
    Level.WARN: DiagnosticStatus.WARN,
    Level.ERROR: DiagnosticStatus.ERROR,
}


def diagnostic_status(
    name: str, hardware_id: str, level: Level, message: str, values: dict[str, str]
) -> DiagnosticStatus:
    """A ``DiagnosticStatus`` with ``level`` and key/value pairs."""
    status = DiagnosticStatus(name=name, hardware_id=hardware_id, message=message)
    status.level = _LEVELS[level]
    status.values = [KeyValue(key=k, value=v) for k, v in values.items()]
    return status


def float64_array(values: ArrayLike, length: int | None = None, name: str = 'array') -> FloatArray:
    """Return ``values`` as a 1-D finite float64 array, checking its length.

    :param values: a sequence (e.g. a message's ``data`` field) or an array.
    :param length: required length, or ``None`` for any length.
    :param name: what to call the array in the error message.
    :raises MalformedInputError: wrong shape or length, or a non-finite entry.
    """
    try:
        array = np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise MalformedInputError(f'{name}: not numeric ({exc})') from exc
    if array.ndim != 1:
        raise MalformedInputError(f'{name}: expected a 1-D array, got shape {array.shape}')
    if length is not None and array.shape[0] != length:
        raise MalformedInputError(f'{name}: expected {length} entries, got {array.shape[0]}')
    if not np.all(np.isfinite(array)):
        raise MalformedInputError(f'{name}: contains NaN or inf')
    return array


def array_to_float64_multiarray(values: ArrayLike) -> Float64MultiArray:
    """Return a ``Float64MultiArray`` holding ``values`` (no layout, flat data)."""
    msg = Float64MultiArray()
    msg.data = np.asarray(values, dtype=np.float64).ravel().tolist()
    return msg


def seconds_to_time(seconds: float) -> Time:
    """Return ``builtin_interfaces/Time`` for a non-negative time in seconds.

    Rounds to the nearest nanosecond so that 1 ms steps stay exact.
    """
    nanoseconds = int(round(seconds * 1e9))
    return Time(sec=nanoseconds // 1_000_000_000, nanosec=nanoseconds % 1_000_000_000)


def time_to_seconds(stamp: Time) -> float:
    """Return a ``builtin_interfaces/Time`` as float seconds."""
    return float(stamp.sec) + 1e-9 * float(stamp.nanosec)


def arrays_to_joint_state(
    joint_names: Sequence[str],
    q: ArrayLike,
    v: ArrayLike | None = None,
    effort: ArrayLike | None = None,
    stamp: Time | None = None,
    frame_id: str = '',
) -> JointState:
    """Return a ``JointState`` with the given names, positions, velocities and efforts.

    :param stamp: header stamp; ``None`` leaves it zero (the caller may set it later).
    """
    msg = JointState()
    if stamp is not None:
        msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    msg.name = list(joint_names)
    msg.position = np.asarray(q, dtype=np.float64).tolist()
    msg.velocity = [] if v is None else np.asarray(v, dtype=np.float64).tolist()
    msg.effort = [] if effort is None else np.asarray(effort, dtype=np.float64).tolist()
    return msg


TRACE_DIR_ENV = 'UOSC_TRACE_DIR'  # directory of the optional per-tick traces (benchmarks)
TRACE_ROWS_ENV = 'UOSC_TRACE_ROWS'  # rows kept per trace (default TRACE_ROWS)
TRACE_ROWS = 200_000  # 200 s at 1 kHz


class TickTrace:
    """A per-tick record in preallocated arrays, written as ``<dir>/<name>.npz`` on ``save``.

    Benchmark instrumentation only (``benchmarks/bench_e2e.py``): a node makes one when the
    environment variable ``UOSC_TRACE_DIR`` is set, so the ROS interfaces stay as they are.
    Recording a row is a few array stores (no allocation); rows past the capacity are
    dropped and counted. The arrays are written to once at construction so that their pages
    are resident from the start and do not show up as memory growth.

    :param path: the ``.npz`` file written by :meth:`save`.
    :param rows: capacity.
    :param columns: name → width (0 for a scalar column) of the int64 columns.
    :param float_columns: name → width of the float64 columns.
    """

    def __init__(
        self,
        path: Path,
        rows: int,
        columns: dict[str, int],
        float_columns: dict[str, int] | None = None,
    ) -> None:
        self.path = path
        self.rows = int(rows)
        self.n = 0
        self.dropped = 0
        self.columns: dict[str, np.ndarray] = {}
        for name, width in columns.items():
            self.columns[name] = np.full((self.rows, width) if width else self.rows, -1, np.int64)
        for name, width in (float_columns or {}).items():
            self.columns[name] = np.full((self.rows, width) if width else self.rows, np.nan)

    def next_row(self) -> int:
        """Index of the row to fill, or -1 (counted as dropped) when the trace is full."""
        i = self.n
        if i >= self.rows:
            self.dropped += 1
            return -1
        self.n = i + 1
        return i

    def save(self) -> None:
        """Write the filled rows (and ``dropped``) to ``path``."""
        self.path.parent.mkdir(parents=True, exist_ok=True)
        data: dict[str, Any] = {name: array[: self.n] for name, array in self.columns.items()}
        data['dropped'] = np.array(self.dropped)
        np.savez(self.path, **data)


def trace_from_env(
    name: str, columns: dict[str, int], float_columns: dict[str, int] | None = None
) -> TickTrace | None:
    """The trace ``$UOSC_TRACE_DIR/<name>.npz`` if that variable is set, else ``None``."""
    directory = os.environ.get(TRACE_DIR_ENV, '')
    if not directory:
        return None
    rows = int(os.environ.get(TRACE_ROWS_ENV, TRACE_ROWS))
    return TickTrace(Path(directory) / f'{name}.npz', rows, columns, float_columns)


EXECUTORS = ExecutorKind.values()  # ('single', 'events')


def make_executor(kind: ExecutorKind | str, context: Any = None) -> Any:
    """rclpy's EventsExecutor for ``kind`` events if available, else single-threaded (a
    string, a script's argument, is parsed: :class:`~uosc_ros.config.ExecutorKind`).

    The EventsExecutor (``rclpy.experimental``, C++) costs about half the CPU per callback
    of the Python ``SingleThreadedExecutor`` (docs/performance.md). Spin either with
    :func:`spin_executor`.
    """
    from rclpy.executors import SingleThreadedExecutor

    if ExecutorKind.parse(kind, 'executor') is ExecutorKind.EVENTS:
        try:
            from rclpy.experimental.events_executor import EventsExecutor

            return EventsExecutor(context=context)
        except Exception:  # not built into this rclpy
            pass
    return SingleThreadedExecutor(context=context)


def stop_on_signals() -> threading.Event:
    """Make SIGINT and SIGTERM (Ctrl-C, ``ros2 launch`` stopping the nodes) a request to
    stop spinning instead of a ``KeyboardInterrupt`` raised inside whatever callback runs.

    Python delivers a signal between two bytecodes of the main thread, which in a node is
    nearly always inside a callback: the interrupt would end a tick half done and rclpy
    would log it as a failed callback, with its traceback. With the handlers from here the
    current callback finishes, :func:`spin_executor` returns at its next turn, and the node
    shuts down in order. Call from the main thread, after the node is built (a signal
    during start-up still interrupts it).
    """
    stop = threading.Event()

    def request_stop(signum: int, frame: object) -> None:
        stop.set()

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, request_stop)
    return stop


def spin_executor(executor: Any, context: Any, stop: threading.Event | None = None) -> None:
    """Spin until ``stop`` is set (:func:`stop_on_signals`), the context shuts down, or a
    callback raises.

    Both executors are spun by repeated ``spin_once`` calls, so that ``stop`` is seen
    within 0.1 s. (``EventsExecutor.spin()`` of rclpy 7.1, Jazzy, never runs a callback in
    these nodes — timers, subscriptions and services all stay silent — while ``spin_once``
    works.)
    """
    import rclpy

    while rclpy.ok(context=context) and not (stop is not None and stop.is_set()):
        executor.spin_once(timeout_sec=0.1)


def run_node(
    name: str,
    build: Callable[[], NodeT],
    start: Callable[[NodeT], Any],
    close: Callable[[NodeT], str | None],
    args: list[str] | None = None,
) -> None:
    """A node process's ``main``: init rclpy, build the node, spin it until a signal
    (:func:`stop_on_signals`) or a shutdown, then close and destroy it and shut rclpy down.

    An invalid configuration is logged as fatal under ``name`` and exits with status 1; an
    exception of a callback that was running when the context shut down is dropped.

    :param build: makes the node (after ``rclpy.init``).
    :param start: adds the built node to an executor, makes any last start-up step, and
        returns the executor to spin.
    :param close: the node's own shutdown, before ``destroy_node``; a line it returns is
        logged under ``name`` afterwards.
    """
    import rclpy

    rclpy.init(args=args)
    node: NodeT | None = None
    try:
        node = build()
        executor = start(node)
        spin_executor(executor, node.context, stop_on_signals())
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except ConfigError as exc:
        rclpy.logging.get_logger(name).fatal(f'invalid configuration: {exc}')
        raise SystemExit(1) from exc
    except Exception:
        if rclpy.ok():  # a callback that was running when SIGINT shut the context down
            raise
    finally:
        if node is not None:
            line = close(node)
            node.destroy_node()  # first: a node's logger after shutdown fails to reach rosout
            if line:
                rclpy.logging.get_logger(name).info(line)
        rclpy.try_shutdown()


class SidePublisher:
    """An optional topic of a 1 kHz loop (monitoring, visualisation), kept off its path.

    The loop publishes its command first, then offers each side topic: :meth:`due` says
    whether this tick's offer should be built and published. It is due every ``every``-th
    offer, at ``phase`` (topics with phases ``0 .. every-1`` spread their publishes over
    the ticks instead of all landing on one), and only while the topic has subscribers; the
    subscriber count (a call into the middleware) is read again every ``recheck`` offers,
    not per tick, so a late subscriber starts receiving within ``recheck`` ticks.

    :param publisher: an rclpy publisher (anything with ``publish`` and
        ``get_subscription_count``).
    :param every: publish every n-th offer (1 = every tick).
    :param phase: offer index (mod ``every``) at which it publishes.
    :param recheck: offers between two reads of the subscriber count.
    """

    def __init__(self, publisher: Any, every: int = 1, phase: int = 0, recheck: int = 100):
        if every < 1 or recheck < 1:
            raise ValueError('every and recheck must be ≥ 1')
        self.publisher = publisher
        self.every = int(every)
        self.phase = int(phase) % self.every
        self.recheck = int(recheck)
        self._offers = 0
        self._listened = False
        self.published = 0

    def due(self) -> bool:
        """Count one offer; True when this one is to be published."""
        n = self._offers
        self._offers = n + 1
        if n % self.recheck == 0:
            self._listened = self.publisher.get_subscription_count() > 0
        return self._listened and n % self.every == self.phase

    def publish(self, msg: Any) -> None:
        """Publish ``msg`` (a message or its serialized bytes)."""
        self.publisher.publish(msg)
        self.published += 1
