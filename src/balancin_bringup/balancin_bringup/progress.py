"""One-line progress of a running graph, as ``ros2 bag`` and colcon show it.

:class:`ProgressLine` draws ``sim 42.0/120.0 s | 3.0x real time | ETA 26 s |
4200 samples`` on one terminal line that updates in place; every other line of
output (the nodes' logs) is written above it.  When the stream is not a
terminal it draws nothing and passes lines through unchanged, so logs and CI
output stay clean.

:class:`ClockWatcher` is the source: a node of its own (own rclpy context, no
signal handlers) with a best-effort ``/clock`` reader (it never slows the
simulator down) that keeps the latest simulation time; samples so far are
that time x the output rate.
"""

from __future__ import annotations

import threading
import time

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rosgraph_msgs.msg import Clock

from balancin_common import graph
from balancin_common.stamps import to_seconds

CLEAR = '\r\x1b[K'


def format_progress(sim_t: float, total: float, wall: float, samples: int) -> str:
    """The progress text: simulated time [s] of ``total`` (0 = unbounded), factor, ETA."""
    rtf = sim_t / wall if wall > 0 else 0.0
    parts = [
        f'sim {sim_t:.1f}/{total:.1f} s' if total > 0 else f'sim {sim_t:.1f} s',
        f'{rtf:.1f}x real time',
    ]
    if total > 0 and rtf > 0:
        parts.append(f'ETA {max(total - sim_t, 0.0) / rtf:.0f} s')
    parts.append(f'{samples} samples')
    return ' | '.join(parts)


class ProgressLine:
    """A status line kept at the bottom of a terminal stream (nothing on a pipe)."""

    def __init__(self, stream, enabled: bool | None = None):
        self.stream = stream
        self.enabled = stream.isatty() if enabled is None else enabled
        self._status = ''
        self._lock = threading.Lock()

    def write_line(self, text: str) -> None:
        """Write one line of log output above the status line."""
        with self._lock:
            if self.enabled and self._status:
                self.stream.write(CLEAR + text + (self._status if text.endswith('\n') else ''))
            else:
                self.stream.write(text)
            self.stream.flush()

    def status(self, text: str) -> None:
        """Replace the status line (drawn only on a terminal)."""
        if not self.enabled:
            return
        with self._lock:
            self._status = text
            self.stream.write(CLEAR + text)
            self.stream.flush()

    def finish(self) -> None:
        """Leave the last status on its own line."""
        if self.enabled and self._status:
            with self._lock:
                self.stream.write('\n')
                self.stream.flush()
                self._status = ''


class ClockWatcher:
    """Follows /clock in a background thread (own context and executor)."""

    def __init__(self, rate: float, namespace: str = ''):
        self.rate = rate
        self.sim_t = 0.0
        self._stop = threading.Event()
        self.started_at: float | None = None
        self._ctx = rclpy.Context()
        rclpy.init(context=self._ctx, signal_handler_options=SignalHandlerOptions.NO)
        self._node = rclpy.create_node(
            'balancin_progress', namespace=namespace or None, context=self._ctx
        )
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)
        self._node.create_subscription(Clock, graph.CLOCK.name, self._on_clock, qos)
        self._executor = SingleThreadedExecutor(context=self._ctx)
        self._executor.add_node(self._node)
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        while not self._stop.is_set():
            self._executor.spin_once(timeout_sec=0.1)

    def _on_clock(self, msg: Clock) -> None:
        if self.started_at is None:
            self.started_at = time.monotonic()
        self.sim_t = to_seconds(msg.clock)

    def text(self, total: float) -> str:
        """The progress text now (``waiting for the clock`` before the first sample)."""
        if self.started_at is None:
            return 'waiting for the simulation clock (the graph is matching)'
        return format_progress(
            self.sim_t, total, time.monotonic() - self.started_at, round(self.sim_t * self.rate)
        )

    def close(self) -> None:
        """Stop the thread and release the context."""
        self._stop.set()
        self._thread.join(timeout=2.0)
        self._executor.shutdown()
        self._node.destroy_node()
        self._ctx.try_shutdown()
