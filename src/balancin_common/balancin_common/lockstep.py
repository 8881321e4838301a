"""Lockstep: the simulator never runs more than a window ahead of its slowest consumer.

In lockstep mode every consumer of the graph (IMU nodes, filters, recorder)
publishes on ``/balancin/lockstep`` how many simulation samples it has taken
(``diagnostic_msgs/KeyValue``: key = its node name, value = the count), at
least every ``ACK_EVERY`` samples and on a ``ACK_PERIOD`` wall timer while the
count moves.  The simulator publishes sample k only while

    k <= min over consumers (taken) + window,

with ``window`` (``lockstep_window``, default 200) smaller than every queue
depth (1000): no reader history can overflow, so nothing is lost at any
load, and the graph runs as fast as its slowest consumer (``real_time_factor``
stays an upper bound; 0 = no bound).  At the end the simulator waits for
every consumer to take the last sample before it exits, so the drain is exact.

A consumer short of the simulator's count whose count has not moved for
``lockstep_timeout`` wall seconds (killed, or it lost or refused samples and
will never take the last one) is dropped from the gate: the simulator names it
in a warning and in its ``lockstep_dropped`` diagnostics value, and goes on
without it (the other consumers still get every sample).
"""

from __future__ import annotations

import time
from typing import Sequence

from diagnostic_msgs.msg import KeyValue
from rclpy.clock import Clock, ClockType
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

from balancin_common import graph
from balancin_common.params import Spec

ACK_QOS = QoSProfile(
    reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=100
)
ACK_EVERY = 10  # samples
ACK_PERIOD = 0.02  # s, steady clock

# fmt: off
#: the consumer's parameter (the launcher sets it with --lockstep)
ACK_SPEC = Spec('lockstep', False, f'report the samples taken on {graph.LOCKSTEP.name}, so that a lockstep simulator '
                'never runs more than its window ahead of this node', read_only=True)
# fmt: on


class LockstepAcker:
    """A consumer's side: says how many samples it has taken."""

    def __init__(self, node):
        self._name = node.get_fully_qualified_name()
        self._pub = node.create_publisher(KeyValue, graph.LOCKSTEP.name, ACK_QOS)
        self._taken = self._sent = 0
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        node.create_timer(ACK_PERIOD, node.guarded(self._flush), clock=steady)

    def taken(self, count: int) -> None:
        """Record that ``count`` samples have been taken (acks every ACK_EVERY)."""
        self._taken = count
        if count - self._sent >= ACK_EVERY:
            self._flush()

    def _flush(self) -> None:
        if self._taken != self._sent:
            self._sent = self._taken
            self._pub.publish(KeyValue(key=self._name, value=str(self._taken)))


class LockstepGate:
    """The simulator's side: how far it may publish."""

    def __init__(self, node, consumers: Sequence[str], window: int, timeout: float, on_ack=None):
        self.node, self.window, self.timeout = node, window, timeout
        self.taken = {name: 0 for name in consumers}
        self.heard = {name: time.monotonic() for name in consumers}
        self.dropped: list[str] = []
        self._on_ack = on_ack
        node.create_subscription(KeyValue, graph.LOCKSTEP.name, node.guarded(self._ack), ACK_QOS)

    def start(self) -> None:
        """The clock starts now: silence is measured from here, not from construction."""
        now = time.monotonic()
        self.heard = dict.fromkeys(self.taken, now)

    def _ack(self, msg: KeyValue) -> None:
        if msg.key in self.taken and int(msg.value) > self.taken[msg.key]:  # progress only
            self.taken[msg.key] = int(msg.value)
            self.heard[msg.key] = time.monotonic()
            if self._on_ack is not None:
                self._on_ack()

    def slowest(self, published: int) -> int:
        """Samples taken by the slowest consumer, once those stalled short of ``published``
        for ``timeout`` are dropped."""
        now = time.monotonic()
        for name in list(self.taken):
            if self.taken[name] >= published:  # caught up: its silence starts when it falls short
                self.heard[name] = now
            elif now - self.heard[name] > self.timeout:
                self.node.get_logger().warning(
                    f'lockstep: {name} took {self.taken[name]} of {published} samples and has '
                    f'not moved for {self.timeout:g} s: going on without it'
                )
                del self.taken[name]
                self.dropped.append(name)
        return min(self.taken.values(), default=published)

    def allowed(self, published: int) -> int:
        """The highest sample count that may be published now."""
        return self.slowest(published) + self.window
