"""Start-up readiness: no message of a launched graph is lost to matching.

DDS matches a reader and a writer some time after both exist, each side on its
own, and a volatile reader matched late misses what was published before.  So
every launched node reports *ready*, by publishing its fully qualified name once
on ``/balancin/ready`` (reliable, transient-local), when

* every subscription in its ``inputs`` has a matched publisher, and
* every publisher in its ``outputs`` has its wanted number of matched readers and
  no fewer than the compatible readers of its topic the graph knows of (a count
  alone is met by outside readers, a ``ros2 topic echo``, while a filter's reader
  is still unmatched on the writer's side).

The simulator, the only data source, starts its clock when every node in
``wait_for_nodes`` has reported, or after ``start_timeout`` naming the missing
ones.  A node not ready after ``WARN_AFTER`` s says which matches are missing.
"""

from __future__ import annotations

import time
from typing import Sequence

from rclpy.clock import Clock, ClockType
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import String

from balancin_common import graph
from balancin_common.params import Spec

READY_QOS = QoSProfile(
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
    history=HistoryPolicy.KEEP_LAST,
    depth=100,
)
CHECK_PERIOD = 0.02  # s, steady clock
WARN_AFTER = 5.0  # s


#: the parameters every launched node shares (the launcher sets them)
READY_SPECS = [
    Spec(
        'report_ready',
        False,
        f'publish this node name on {graph.READY.name} once its subscriptions have matched '
        'their publishers and its publishers the readers in wait_for_readers',
        read_only=True,
    ),
    Spec(
        'wait_for_readers',
        '',
        'matched readers each output needs before the node is ready, as '
        '"topic:count,topic:count" (relative names as the node publishes them; empty = none)',
        read_only=True,
    ),
]


def parse_readers(text: str) -> list[tuple[str, int]]:
    """``'imu/data_raw:3,imu/gyro_bias_true:1'`` -> [(topic, count)]; ValueError if malformed."""
    out = []
    for item in filter(None, (x.strip() for x in text.split(','))):
        topic, sep, count = item.rpartition(':')
        if not sep or not topic or not count.isdigit():
            raise ValueError(
                f'parameter \'wait_for_readers\' must be "topic:count,..." with whole counts, '
                f'got {item!r}'
            )
        out.append((topic, int(count)))
    return out


def format_readers(pairs) -> str:
    """The inverse of :func:`parse_readers`."""
    return ','.join(f'{t}:{n}' for t, n in pairs if n > 0)


def wanted_outputs(node, publishers, text: str) -> list[tuple]:
    """(publisher, count) for the ``wait_for_readers`` entries; ValueError for unknown topics."""
    by_name = {p.topic_name: p for p in publishers}
    out = []
    for topic, n in parse_readers(text):
        pub = by_name.get(node.resolve_topic_name(topic))
        if pub is None:
            raise ValueError(
                f"parameter 'wait_for_readers' names {topic!r}, which this node does not "
                f'publish (it publishes {", ".join(sorted(by_name))})'
            )
        out.append((pub, n))
    return out


def _matchable(writer, reader) -> bool:
    """Whether a reader's QoS can match a writer's on the two policies our writers set
    (rclpy's qos_check_compatible refuses every discovered reader: the graph reports
    its infinite deadline and lease differently from a local profile)."""
    reliable, latched = ReliabilityPolicy.RELIABLE, DurabilityPolicy.TRANSIENT_LOCAL
    if reader.reliability == reliable and writer.reliability != reliable:
        return False
    return reader.durability != latched or writer.durability == latched


class ReadyReporter:
    """Publishes this node's name on /balancin/ready once its matches are complete."""

    def __init__(self, node, inputs: Sequence = (), outputs: Sequence[tuple] = ()):
        self.node = node
        self.inputs = list(inputs)
        self.outputs = list(outputs)  # (publisher, wanted matched subscriptions)
        self.ready = False
        self._t0 = time.monotonic()
        self._pub = node.create_publisher(String, graph.READY.name, READY_QOS)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._timer = node.create_timer(CHECK_PERIOD, node.guarded(self._check), clock=steady)

    def needed(self, pub, wanted: int) -> int:
        """Matched subscriptions ``pub`` needs: ``wanted``, or every compatible reader of
        its topic in the graph if there are more (module docstring)."""
        infos = self.node.get_subscriptions_info_by_topic(pub.topic_name)
        known = sum(_matchable(pub.qos_profile, i.qos_profile) for i in infos)
        return max(wanted, known)

    def pending(self) -> list[str]:
        """The matches still missing, in words."""
        out = [
            f'{s.topic_name}: {s.get_publisher_count()} of 1 publishers'
            for s in self.inputs
            if s.get_publisher_count() < 1
        ]
        for p, n in self.outputs:
            need = self.needed(p, n)
            if p.get_subscription_count() < need:
                out.append(f'{p.topic_name}: {p.get_subscription_count()} of {need} subscribers')
        return out

    def _check(self) -> None:
        missing = self.pending()
        if missing:
            if time.monotonic() - self._t0 > WARN_AFTER:
                self.node.warn_throttled(
                    'not_ready', 'not ready yet, waiting for ' + '; '.join(missing), 5.0
                )
            return
        self._timer.cancel()
        self.ready = True
        self._pub.publish(String(data=self.node.get_fully_qualified_name()))


class ReadyWaiter:
    """Collects /balancin/ready reports; tells which of the awaited nodes are missing."""

    def __init__(self, node, names: Sequence[str]):
        self.awaited = list(names)
        self.seen: set[str] = set()
        self._sub = node.create_subscription(
            String, graph.READY.name, lambda m: self.seen.add(m.data), READY_QOS
        )

    def missing(self) -> list[str]:
        """Awaited node names that have not reported ready."""
        return [n for n in self.awaited if n not in self.seen]
