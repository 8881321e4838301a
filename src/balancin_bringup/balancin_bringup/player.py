"""balancin_play: replay a rosbag2 bag (MCAP or sqlite3) onto the ROS graph.

Options and exit codes: docs/tools.md (``balancin_play``).  The recorded CDR bytes go out
through raw publishers of the recorded type, reliability and durability (keep_last 1000), in
bag-time order: a message of bag time t once ``rate * (wall - wall_start) >= t - t_start``
(t_start = first bag time + ``--start-offset``); ``--fast``: batches of ``BATCH``, each
followed by ``wait_for_all_acked``, so every reliable subscriber gets every message.
"""

from __future__ import annotations

import argparse
import sys
import time
from typing import NoReturn

from builtin_interfaces.msg import Time
from rclpy.duration import Duration
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.utilities import remove_ros_args
from rosbags.interfaces import QosDurability, QosReliability
from rosgraph_msgs.msg import Clock

from balancin_bringup import bagio
from balancin_common import graph
from balancin_common.runtime import CLOCK_QOS, EXIT_OK, GraphNode, spin_process, start_node
from balancin_common.stamps import split_ns

BATCH = 100


def parse_remaps(items) -> dict:
    out = {}
    for r in items or []:
        if ':=' not in r:
            raise ValueError(f"--remap expects FROM:=TO, got '{r}'")
        a, b = r.split(':=', 1)
        out['/' + a.strip('/')] = '/' + b.strip('/')
    return out


def load(bag, topics=None, start_offset=0.0, skip=()):
    """(reader, [(t_ns, topic, msgtype, data)]) of the selected topics, from the offset."""
    with bagio.open_bag(bag) as rd:
        want = ['/' + t.strip('/') for t in topics] if topics else list(rd.topics)
        unknown = [t for t in want if t not in rd.topics]
        if unknown:
            raise bagio.BagError(
                f'topic(s) {unknown} not in the bag; it has: ' + ', '.join(sorted(rd.topics))
            )
        want = [t for t in want if t not in skip]
        msgs = [(t, topic, ty, d) for topic, ty, t, d in rd.messages(want)]
    if msgs:
        t0 = msgs[0][0] + int(round(start_offset * 1e9))
        msgs = [m for m in msgs if m[0] >= t0]
    return rd, msgs


def _replay_qos(recorded: list) -> QoSProfile:
    """keep_last 1000 with the reliability and durability of the first recorded profile
    (reliable, volatile when there is none)."""
    q = recorded[0] if recorded else None
    best_effort = q is not None and q.reliability == QosReliability.BEST_EFFORT
    latched = q is not None and q.durability == QosDurability.TRANSIENT_LOCAL
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=1000,
        reliability=ReliabilityPolicy.BEST_EFFORT if best_effort else ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )


class PlayerNode(GraphNode):
    """Publishes the messages of a bag (see the module docstring)."""

    def __init__(
        self,
        bag,
        rate=1.0,
        start_offset=0.0,
        topics=None,
        remap=None,
        loop=False,
        clock=False,
        fast=False,
        wait_for_subscribers=0.0,
        log=print,
        **kwargs,
    ):
        super().__init__(graph.PLAYER_NODE, **kwargs)
        self.log = log
        self.rate, self.loop, self.fast = rate, loop, fast
        self.reader, self.msgs = load(
            bag, topics, start_offset, skip=(graph.CLOCK.name,) if clock else ()
        )
        if self.reader.warning:
            self.get_logger().warning(self.reader.warning)
        remap = remap or {}
        self.pubs = {}
        for topic in sorted({m[1] for m in self.msgs}):
            info = self.reader.topics[topic]
            self.pubs[topic] = self.create_publisher(
                bagio.message_class(info.msgtype), remap.get(topic, topic), _replay_qos(info.qos)
            )
        self.pub_clock = (
            self.create_publisher(Clock, graph.CLOCK.name, CLOCK_QOS) if clock else None
        )
        self.i = self.published = self.loops = 0
        self._wait_until = time.monotonic() + wait_for_subscribers
        self._wall0 = self._last_clock = None
        self.timer = self.create_timer(0.002, self.guarded(self._tick))

    def _ready(self) -> bool:
        subscribed = all(p.get_subscription_count() > 0 for p in self.pubs.values())
        return subscribed or time.monotonic() >= self._wait_until

    def _publish(self, m) -> None:
        t, topic, _, data = m
        if self.pub_clock is not None and t != self._last_clock:
            self._last_clock = t
            sec, nsec = split_ns(t)
            self.pub_clock.publish(Clock(clock=Time(sec=sec, nanosec=nsec)))
        self.pubs[topic].publish(data)
        self.published += 1

    def _acked(self, timeout: float) -> bool:
        ok = True
        for p in self.pubs.values():
            ok = p.wait_for_all_acked(Duration(seconds=timeout)) and ok
        return ok

    def _tick(self) -> None:
        if self._wall0 is None:
            if not self._ready():
                return
            self._wall0 = time.monotonic()
        n = len(self.msgs)
        if self.fast:
            end = min(self.i + BATCH, n)
            for k in range(self.i, end):
                self._publish(self.msgs[k])
            self.i = end
            self._acked(5.0)
        elif n:
            t_start = self.msgs[0][0]
            due = t_start + self.rate * (time.monotonic() - self._wall0) * 1e9
            budget = 2000
            while self.i < n and self.msgs[self.i][0] <= due and budget:
                self._publish(self.msgs[self.i])
                self.i += 1
                budget -= 1
        if self.i >= n:
            self._acked(5.0)
            self.loops += 1
            if self.loop and n:
                self.i, self._wall0, self._last_clock = 0, time.monotonic(), None
                return
            self.log(
                f'[balancin_player] done: {self.published} messages on {len(self.pubs)} topics'
            )
            self.timer.cancel()
            self.finish(EXIT_OK)


_S = dict(type=float, default=0.0, metavar='S')
#: balancin_play's options (flag, argparse keywords), each a PlayerNode keyword
OPTIONS = (
    ('--rate', dict(type=float, default=1.0, help='playback speed factor (default 1)')),
    ('--start-offset', dict(_S, help='skip the first S seconds of bag time')),
    ('--topics', dict(nargs='+', metavar='T', help='replay only these topics')),
    ('--remap', dict(nargs='+', metavar='FROM:=TO', default=[], help='rename a bag topic')),
    ('--loop', dict(action='store_true', help='start again at the end')),
    ('--clock', dict(action='store_true', help='publish /clock from the bag time')),
    ('--fast', dict(action='store_true', help='ignore timing: as fast as subscribers acknowledge')),
    ('--wait-for-subscribers', dict(_S, help="wait up to S wall s for every topic's subscriber")),
)


def parse_args(argv=None):
    p = argparse.ArgumentParser(prog='balancin_play', description=__doc__.split('\n\n')[0])
    p.add_argument('bag', help='bag directory (or .mcap / .db3 file)')
    for flag, kw in OPTIONS:
        p.add_argument(flag, **kw)
    a = p.parse_args(argv)
    if not a.rate > 0:
        p.error('--rate must be > 0')
    if a.start_offset < 0 or a.wait_for_subscribers < 0:
        p.error('--start-offset and --wait-for-subscribers must be >= 0')
    try:
        a.remap = parse_remaps(a.remap)
    except ValueError as exc:
        p.error(str(exc))
    return a


def main(argv=None) -> NoReturn:
    """Console script ``balancin_play``."""
    full = list(sys.argv if argv is None else ['balancin_play'] + list(argv))
    a = parse_args(remove_ros_args(full)[1:])
    opts = {k: getattr(a, k) for k in (f[2:].replace('-', '_') for f, _ in OPTIONS)}
    node = start_node(
        lambda: PlayerNode(a.bag, **opts, log=lambda s: print(s, flush=True)),
        full,
        refused=(bagio.BagError,),
        label='[balancin_player] error',
    )
    print(
        f'[balancin_player] playing {a.bag}: {len(node.msgs)} messages on {len(node.pubs)} topics',
        flush=True,
    )
    spin_process([node])


if __name__ == '__main__':
    main()
