"""What every balancin node shares: guarded callbacks, QoS, throttled warnings, main().

Every callback of a :class:`GraphNode` runs through :meth:`GraphNode.guarded`, which
closes off two failures of rclpy 7.1.6's EventsExecutor (docs/dds-and-executors.md,
Executors): an exception is logged and ends the process with code 1 (the executor would
spin at 100 % CPU, deaf to SIGTERM), and once a stop was asked for, a node finished or
the spin's slice passed, it wakes the bounded spin, which would otherwise run until the
executor's backlog is gone: a stop takes one callback.
"""

from __future__ import annotations

import functools
import math
import signal
import sys
import time
import traceback
from typing import NoReturn

import rclpy
from diagnostic_msgs.msg import KeyValue
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rclpy.task import Future
from threadpoolctl import threadpool_limits

from balancin_common import dds, graph, process_exit
from balancin_common.params import ParameterError

# The profiles and why (docs/dds-and-executors.md, QoS): reliable, as imu_tools'
# subscribers need; one second of 1 kHz data per publisher, five per graph reader (a
# reader's history is the only buffer that survives CPU starvation); /clock as deep as
# the data, for the recorder.  Never subscribe with a MESSAGE_LOST handler: it can
# deadlock the reader (docs/dds-and-executors.md#a-deadlock-on-sample_lost); stamp gaps
# count every lost sample instead (stamps.InputMonitor).
_RELIABLE = dict(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)
SENSOR_QOS = QoSProfile(**_RELIABLE, depth=1000, durability=DurabilityPolicy.VOLATILE)
INPUT_QOS = QoSProfile(**_RELIABLE, depth=5000, durability=DurabilityPolicy.VOLATILE)
CLOCK_QOS = QoSProfile(**_RELIABLE, depth=1000)
EXIT_OK, EXIT_FAILURE, EXIT_BAD_PARAMETER = 0, 1, 2
EXIT_INTERRUPTED = 130  # stopped by SIGINT before it ran (the shell's 128 + 2)
SPIN_SLICE = 0.1  # s, wall: one bounded spin between checks of the stop flag
FINAL_REPORT_WAIT = 1.0  # s
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


class GraphNode(Node):
    """A node with a ``done`` future that ends its process with an exit code."""

    def __init__(self, name: str, **kwargs):
        super().__init__(name, **kwargs)
        self.done = Future()
        self._last_warn: dict[str, float] = {}
        self._final_report = False  # set while the last /diagnostics is published
        self.stop_by = math.inf  # monotonic s: the stop's own waits end by then (teardown)
        self.spin_control: _StopFlag | None = None  # set by spin_until_done

    def finish(self, code: int = EXIT_OK) -> None:
        """Ask ``run_node`` to stop spinning and exit with ``code``."""
        if not self.done.done():
            self.done.set_result(code)
        if self.spin_control is not None:
            self.spin_control.wake_spin()

    def guarded(self, fn):
        """Wrap a callback: an exception is logged and ends the process (code 1)."""

        @functools.wraps(fn)
        def wrapper(*args, **kwargs):
            if self.done.done():
                return None
            try:
                return fn(*args, **kwargs)
            except Exception:  # noqa: BLE001 - a callback must never kill the executor
                name = getattr(fn, '__name__', fn)
                self.get_logger().error(f'callback {name} failed:\n{traceback.format_exc()}')
                self.finish(EXIT_FAILURE)
                return None
            finally:
                control = self.spin_control
                if control is not None and control.due():
                    control.wake_spin()  # stop asked for, or the spin's time is up

        return wrapper

    def final_report(self) -> None:
        """Publish the node's last /diagnostics (final counts) before it goes away.

        Nodes with counters override :meth:`publish_diagnostics` and send through
        :meth:`send_diagnostics`, which marks this report ``final: true``; the report
        waits up to ``FINAL_REPORT_WAIT`` (and not past ``stop_by``) for reliable
        readers (a recorder) to acknowledge it.
        """
        pub = getattr(self, 'pub_diag', None)
        if pub is None or not hasattr(self, 'publish_diagnostics') or not rclpy.ok():
            return
        try:
            self._final_report = True
            self.publish_diagnostics()
            wait = min(FINAL_REPORT_WAIT, self.stop_by - time.monotonic())
            pub.wait_for_all_acked(Duration(seconds=max(0.0, wait)))
        except Exception:  # noqa: BLE001 - shutting down: never block or raise here
            pass

    def close_outputs(self) -> None:
        """Close what this node writes outside DDS (the recorder: its bag), after its final
        report and before the DDS teardown, which may be cut short (:func:`teardown`)."""

    def send_diagnostics(self, arr) -> None:
        """Publish a DiagnosticArray on ``pub_diag``; the final report's statuses carry
        ``final: true`` (graph.FINAL_REPORT_KEY), so a reader of the bag knows their
        counts are complete."""
        if self._final_report:
            for st in arr.status:
                st.values.append(KeyValue(key=graph.FINAL_REPORT_KEY, value='true'))
        self.pub_diag.publish(arr)

    def warn_missing(self, monitor, before: int, stream: str) -> None:
        """Warn (throttled) when ``monitor`` (stamps.InputMonitor) counts more samples of
        ``stream`` missing than ``before``."""
        k = monitor.missing - before
        if k:
            self.warn_throttled(
                'missing',
                f'{k} {stream} samples missing before t={monitor.ref / monitor.unit:.6f} s '
                f'(stamp gap at 1/rate); {monitor.missing} so far',
            )

    def warn_throttled(self, key: str, message: str, period: float = 2.0) -> None:
        """Log ``message`` at most once per ``period`` wall seconds per ``key``."""
        now = time.monotonic()
        if now - self._last_warn.get(key, -1e9) >= period:
            self._last_warn[key] = now
            self.get_logger().warning(message)


def make_executor():
    """The executor every balancin process spins: rclpy's EventsExecutor."""
    return EventsExecutor()


def spin_until_done(executor, nodes, drain: float = 0.0, teardown_limit=None) -> int:
    """Spin ``nodes`` until one finishes or shutdown is requested; return the exit code.

    ``drain`` [s, wall]: when a node finishes cleanly (the simulator at its
    duration), the others keep being spun that long, so what they still have
    queued is taken and published (as the launcher's drain does for separate
    processes).  A signal or a failing node stops at once.

    Then :func:`teardown`; ``teardown_limit`` [s, wall] bounds its DDS part
    (``process_exit.arm_deadline``), for a process's own ``main`` only.
    """
    # A stop flag for signals, each node's own ``done`` polled between bounded
    # waits: chaining futures through done-callbacks does not wake
    # EventsExecutor.spin_until_future_complete (seen: it spun forever), and a
    # future completed inside a callback is not always noticed by an unbounded
    # wait (seen: 1 run in 2 hung).
    stop = _StopFlag()
    # signalled between start_node and now; taken, so that a later spin starts afresh
    stop.requested, _EARLY_STOP.requested = _EARLY_STOP.requested, False
    for n in nodes:
        n.spin_control = stop
        executor.add_node(n)
    # SIGINT/SIGTERM only set a flag (_StopFlag): rclpy's own handler would raise
    # KeyboardInterrupt inside whatever callback is running (logged as FATAL)
    previous = {sig: signal.signal(sig, lambda *_: stop.set()) for sig in STOP_SIGNALS}
    code = EXIT_FAILURE  # unless the spin ends without an exception
    try:
        code = _spin_and_drain(executor, nodes, stop, drain)
    except (KeyboardInterrupt, ExternalShutdownException):
        code = EXIT_OK
    finally:
        # the flag handlers stay through the teardown: a second Ctrl-C during the final
        # reports must not raise KeyboardInterrupt in them (the deadlines bound a hang);
        # a process that ends after it (a limit) never gets the old ones back
        try:
            teardown(executor, nodes, code, teardown_limit)
        finally:
            for sig, handler in previous.items() if teardown_limit is None else ():
                signal.signal(sig, handler)
    return code


def _spin_and_drain(executor, nodes, stop, drain: float) -> int:
    """Spin until a node finishes or ``stop``; after a clean finish, ``drain`` [s] more for
    the others.  The exit code: the finished node's, else the drained one's, else 0."""
    finished = _spin(executor, nodes, stop)
    if finished is None:
        return EXIT_OK
    code = finished.done.result()
    if code == EXIT_OK and drain > 0.0:
        late = _spin(executor, [n for n in nodes if n is not finished], stop, drain)
        code = late.done.result() if late is not None else EXIT_OK
    return code


def teardown(executor, nodes, code: int, limit=None) -> None:
    """Stop ``executor``; each node's final report, then :meth:`GraphNode.close_outputs`;
    then the DDS part: destroy the nodes and shut the context down.

    The final reports and ``close_outputs`` (the recorder's last take and its bag) end
    their waits by ``stop_by``, STOP_LIMIT - STOP_MARGIN from now (process_exit).
    ``limit`` [s, wall], for a process's own ``main``: the process exits 1 if they are
    not done within STOP_LIMIT (``process_exit.arm_stop_deadline``), and it ends at
    the latest ``limit`` after the DDS part starts: by SIGALRM after a clean stop, with
    exit code 1 if ``code`` is a failure (``process_exit.arm_deadline``).  None: no
    limit (a process that goes on, such as a test's).
    """
    executor.shutdown()
    if limit is not None:
        names = ', '.join(n.get_fully_qualified_name() for n in nodes)
        process_exit.arm_stop_deadline(process_exit.STOP_LIMIT, names)
    stop_by = time.monotonic() + process_exit.STOP_LIMIT - process_exit.STOP_MARGIN
    for n in nodes:
        n.spin_control, n.stop_by = None, stop_by
        n.final_report()
    for n in nodes:
        n.close_outputs()
    if limit is not None:
        process_exit.arm_deadline(limit, code)
    for n in nodes:
        n.destroy_node()
    rclpy.try_shutdown()


class _StopFlag:
    """Set by the signal handler, polled by ``_spin``.  ``wake`` is the Future the
    executor's bounded waits are on: a callback completes it (:meth:`wake_spin`)
    when the spin must end although the executor still has events queued.  The
    signal handler only sets the flag: completing a Future there could deadlock
    on its lock, which the interrupted main thread may hold."""

    def __init__(self):
        self.requested = False
        self.wake = Future()
        self.deadline = math.inf  # monotonic s at which the current spin must end

    def set(self) -> None:
        self.requested = True

    def due(self) -> bool:
        """True once the current spin should end: a stop, or its deadline passed."""
        return self.requested or time.monotonic() >= self.deadline

    def wake_spin(self) -> None:
        """End the current bounded spin (called in the executor's thread only)."""
        if not self.wake.done():
            self.wake.set_result(True)

    def rearm(self) -> None:
        """A fresh ``wake`` for the next bounded spin, once the last one fired."""
        if self.wake.done():
            self.wake = Future()


#: set by a SIGINT/SIGTERM after start_node built the nodes and before their spin
_EARLY_STOP = _StopFlag()


def _spin(executor, nodes, stop, seconds=None):
    """Spin until a node of ``nodes`` is done (returned), ``stop`` is set or
    ``seconds`` [wall] have passed (None: no limit; then None is returned)."""
    end = None if seconds is None else time.monotonic() + seconds
    while True:
        finished = next((n for n in nodes if n.done.done()), None)
        if finished is not None or stop.requested or not rclpy.ok():
            return finished
        if end is not None and time.monotonic() >= end:
            return None
        stop.rearm()
        slice_end = time.monotonic() + SPIN_SLICE
        stop.deadline = slice_end if end is None else min(slice_end, end)
        executor.spin_until_future_complete(stop.wake, timeout_sec=SPIN_SLICE)


def init(args=None) -> None:
    """rclpy.init without rclpy's signal handlers (see :func:`spin_until_done`), in a
    process limited to one BLAS thread (:func:`limit_blas_threads`)."""
    limit_blas_threads()
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)


def limit_blas_threads() -> None:
    """One BLAS thread in this process, whatever the environment says.

    A node's linear algebra is on 2x2 to 4x4 matrices, one sample at a time, and
    NumPy's OpenBLAS starts a worker per core that busy-waits after each call,
    taking CPU from the node's own thread (docs/dds-and-executors.md, Executors).
    """
    threadpool_limits(limits=1, user_api='blas')


def start_node(factory, args=None, refused=(ParameterError,), label='[ERROR] invalid parameter'):
    """DDS defaults, init, build the node; a ``refused`` error exits with code 2.
    A SIGINT from the start (not a KeyboardInterrupt mid-build: in a numba compile's ctypes
    callback it prints a traceback), or a SIGTERM after the build, stops the spin that follows.

    The message (for parameters: naming the parameter and its valid range) is
    printed after ``label`` on stderr.
    """
    signal.signal(signal.SIGINT, lambda *_: _EARLY_STOP.set())  # no KeyboardInterrupt mid-build
    dds.apply_defaults()
    init(args)
    try:
        nodes = factory()
    except refused as exc:
        print(f'{label}: {exc}', file=sys.stderr, flush=True)
        rclpy.try_shutdown()
        raise SystemExit(EXIT_BAD_PARAMETER) from None
    for sig in STOP_SIGNALS:  # built: a stop now waits for the spin
        signal.signal(sig, lambda *_: _EARLY_STOP.set())
    return nodes


def run_node(factory, args=None) -> NoReturn:
    """Standard ``main`` of one node: :func:`run_nodes` with ``factory``'s node."""
    run_nodes(lambda: [factory()], args)


def run_nodes(build, args=None, drain: float = 0.0) -> NoReturn:
    """``main`` of the nodes ``build()`` returns: :func:`start_node`, then
    :func:`spin_process`; a refused parameter ends the process with code 2."""
    try:
        nodes = start_node(build, args)
    except SystemExit as exc:
        process_exit.exit_now(exc.code)
    except KeyboardInterrupt:  # stopped while starting (the launcher stopping the graph)
        rclpy.try_shutdown()
        process_exit.exit_now(EXIT_INTERRUPTED)
    spin_process(nodes, drain)


def spin_process(nodes, drain: float = 0.0) -> NoReturn:
    """The end of a process's ``main``: :func:`spin_until_done` on :func:`make_executor`,
    with the teardown bounded by ``process_exit.TEARDOWN_LIMIT``, then end the process
    with the exit code (``process_exit.exit_now``)."""
    limit = process_exit.TEARDOWN_LIMIT
    process_exit.exit_now(spin_until_done(make_executor(), nodes, drain, teardown_limit=limit))
