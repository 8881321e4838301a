"""balancin_foxglove: the graph's topics live in Foxglove, over the Foxglove WebSocket protocol.

Started by ``balancin_launch --foxglove [PORT]``.  One foxglove-sdk server on ``host``:``port``
(127.0.0.1 by default; another address, e.g. 0.0.0.0, opens the data to the network and is
the user's explicit choice), one channel per topic of ``topics``: encoding ``cdr``, schema
the ROS 2 message definition (``ros2msg``, the recorder's MCAP schema text), and the CDR
bytes as they came off DDS (raw readers taken every ``TAKE_PERIOD``, never deserialised).
Log time = the header stamp (simulation time, as the recorder's bag time: a live run and
its bag share one time line); /diagnostics (stamped by wall clock) and unstamped types
get the latest data stamp.  Best-effort readers: the bridge never slows a publisher; what
DDS drops to it or a slow client's full queue (``BACKLOG``, oldest dropped) is lost to
the view only.
"""

from __future__ import annotations

from typing import NoReturn

import foxglove
import rclpy
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

from balancin_bringup import bagio
from balancin_common import graph
from balancin_common.params import ParameterError, ParameterTable, Spec
from balancin_common.readiness import READY_SPECS, ReadyReporter
from balancin_common.runtime import GraphNode, run_node
from balancin_common.stamps import SeqGaps

NODE_NAME = 'balancin_foxglove'
DEFAULT_PORT = 8765
TAKE_PERIOD = 0.01  # s, wall
#: messages queued per client before the oldest is dropped: about 1 s of the 1 kHz graph
BACKLOG = 20_000
#: the default graph's topics (main filter on the root names, the others under K/)
DEFAULT_TOPICS = tuple(graph.recorded_topics(graph.DEFAULT_FILTERS[1:]))
READER_QOS = QoSProfile(
    reliability=ReliabilityPolicy.BEST_EFFORT, history=HistoryPolicy.KEEP_LAST, depth=1000
)
TOPICS_DOC = 'graph topics to serve, comma list (relative or absolute; empty: the default graph)'
SPECS = [
    Spec('port', DEFAULT_PORT, 'TCP port of the WebSocket server (0 = any free one)', '', 0, 65535),
    Spec('host', '127.0.0.1', 'address the server binds; anything but loopback is public'),
    Spec('topics', '', TOPICS_DOC),
    *READY_SPECS,
]


def graph_topic(name: str) -> graph.Topic:
    """The data topic of graph.TOPICS that ``name`` (absolute, under any namespace or
    filter prefix) is; ParameterError if none."""
    for t in graph.TOPICS:
        if t not in graph.CONTROL and (name == t.name or name.endswith('/' + t.name)):
            return t
    raise ParameterError(f"parameter 'topics': {name} is not a data topic of the graph")


def ros2msg_schema(type_name: str) -> foxglove.Schema:
    """The ``ros2msg`` schema of ``pkg/msg/Name``: the recorder's MCAP definition text."""
    return foxglove.Schema(
        name=type_name, encoding='ros2msg', data=bagio.msgdef(type_name).encode()
    )


def listen(host: str, port: int, context: foxglove.Context):
    """The foxglove-sdk WebSocket server of ``context``; ParameterError if it cannot bind."""
    try:
        return foxglove.start_server(
            name=NODE_NAME, host=host, port=port, context=context, message_backlog_size=BACKLOG
        )
    except Exception as exc:  # noqa: BLE001 - the SDK raises its own error types
        msg = f"parameters 'host'/'port': cannot listen on {host}:{port}: {exc}"
        raise ParameterError(msg) from None


class FoxgloveBridge(GraphNode):
    """Raw readers -> foxglove-sdk channels -> WebSocket clients (module docstring)."""

    def __init__(self, name: str = NODE_NAME, **kwargs):
        super().__init__(name, **kwargs)
        try:
            v = ParameterTable(self, SPECS).values
            names = [t.strip() for t in v['topics'].split(',') if t.strip()] or DEFAULT_TOPICS
            topics = {n: graph_topic(n) for n in map(self.resolve_topic_name, names)}
            self.context_fg = foxglove.Context()
            self.server = listen(v['host'], v['port'], self.context_fg)
        except ParameterError:
            self.destroy_node()
            raise
        # the readers live on a node no executor spins: take_all() empties them in batches
        self.take_node = rclpy.create_node(
            f'_{NODE_NAME}_take',
            namespace=self.get_namespace(),
            context=self.context,
            enable_rosout=False,
            start_parameter_services=False,
        )
        self.streams = []  # (raw subscription, channel, carries its data stamp, SeqGaps)
        for name, t in topics.items():
            # never called: take_all() takes the samples
            sub = self.take_node.create_subscription(t.type, name, print, READER_QOS, raw=True)
            schema = ros2msg_schema(t.type_name)
            channel = foxglove.Channel(
                name, schema=schema, message_encoding='cdr', context=self.context_fg
            )
            own = t.type_name not in bagio.NODE_CLOCK_TYPES and bagio.stamp_kind(t.type_name)
            # one writer per data topic: its sequence gaps count what DDS lost to the bridge
            self.streams.append((sub, channel, bool(own), SeqGaps() if t.per_sample else None))
        self.forwarded = 0
        self.latest = 0  # the latest data stamp [ns]
        self.timer = self.create_timer(TAKE_PERIOD, self.guarded(self.take_all))
        self.ready = (
            ReadyReporter(self, [s[0] for s in self.streams]) if v['report_ready'] else None
        )
        url = f'ws://{v["host"]}:{self.server.port}'
        self.get_logger().info(f'serving {len(self.streams)} topics on {url}')

    def take_all(self) -> int:
        """Hand every queued message of every reader to its channel; return how many."""
        n = 0
        for sub, channel, has_stamp, gaps in self.streams:
            handle = sub.handle
            with handle:
                while (got := handle.take_message(sub.msg_type, True)) is not None:
                    data, info = got
                    if gaps is not None:
                        gaps.update(info['publication_sequence_number'])
                    t = bagio.cdr_stamp_ns(data) if has_stamp else None
                    if t is not None and t >= 0:
                        self.latest = max(self.latest, t)
                    channel.log(data, log_time=self.latest if t is None or t < 0 else t)
                    n += 1
        self.forwarded += n
        return n

    def close_outputs(self) -> None:
        """Stop the server (its clients see the connection close)."""
        self.server.stop()
        lost = sum(s[3].lost for s in self.streams if s[3] is not None)
        self.get_logger().info(
            f'server stopped: {self.forwarded} messages forwarded, {lost} lost before the bridge '
            '(writer sequence gaps)'
        )

    def destroy_node(self):
        take = getattr(self, 'take_node', None)
        if take is not None:
            take.destroy_node()
        return super().destroy_node()


def main(args=None) -> NoReturn:
    """Console script ``balancin_foxglove``."""
    run_node(FoxgloveBridge, args)


if __name__ == '__main__':
    main()
