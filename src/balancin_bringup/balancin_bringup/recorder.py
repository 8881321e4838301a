"""balancin_record: record balancin topics into a rosbag2 (MCAP) bag.

``python -m balancin_bringup.recorder --output DIR [--topics T ...] [--all-balancin]
[--all] [--storage mcap|sqlite3] [--ros-args ...]``

Subscribes with ``raw=True`` (CDR bytes, never deserialised) and writes them
through :mod:`balancin_bringup.bagio`.  Without ``--topics`` (or with
``--all-balancin``) every topic whose name contains ``balancin`` or ``/imu/``,
plus ``/clock`` and ``/diagnostics``, is recorded; the graph is re-scanned
every ``--scan-period`` s so topics that appear later (other namespaces) are
picked up.  The known topics of the balancin graph in the recorder's own
namespace are subscribed at start-up, before their publishers exist, so
nothing published after the "recording" line is missed.

QoS: keep_last 1000, best effort by default (``--reliability reliable`` for
reliable readers): in the multi-process graph reliable readers of the
recorder were seen to stop receiving a topic for good in mid-run (and with it
other readers of that writer), best-effort readers never; on loopback a
best-effort reader that keeps up loses nothing (tested at 1 kHz).  The
offered QoS of the publishers is what the bag records.

Bag time = the message's header stamp (simulation time; see bagio).  The wall
receive time of every message goes to ``recv_times.csv`` in the bag.

Stopping: SIGINT or SIGTERM closes the bag (metadata.yaml, MCAP summary) and
prints the per-topic counts.  Every ``--flush-period`` s the pending chunk is
written out, so after a SIGKILL the bag keeps everything received up to the
last flush (the readers recover it, see bagio).
"""

from __future__ import annotations

import argparse
import signal
import sys
import time

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.utilities import remove_ros_args

from balancin_bringup import bagio
from balancin_common import graph
from balancin_common.lockstep import LockstepAcker
from balancin_common.readiness import ReadyReporter
from balancin_common.runtime import EXIT_OK, GraphNode, make_executor, spin_until_done, start_node

#: the graph contract: relative topic -> type (subscribed before publishers appear)
KNOWN_TOPICS = graph.recorded_topics()
IGNORED = ('/rosout', '/parameter_events', *(t.name for t in graph.CONTROL))
DEPTH = 1000


def balancin_topic(name: str) -> bool:
    """The default selection: balancin topics, IMU topics, /clock, /diagnostics."""
    return (
        'balancin' in name or '/imu/' in name or name in (graph.CLOCK.name, graph.DIAGNOSTICS.name)
    )


class RecorderNode(GraphNode):
    """Raw subscriptions -> BagWriter (see the module docstring)."""

    def __init__(
        self,
        output,
        topics=None,
        all_balancin=False,
        record_all=False,
        storage='mcap',
        flush_period=0.5,
        scan_period=0.2,
        log=print,
        reliability='best_effort',
        chains=(),
        ready_topics=None,
        lockstep=False,
        lockstep_ignore=(),
        **kwargs,
    ):
        super().__init__(graph.RECORDER_NODE, **kwargs)
        self.reliable = reliability == 'reliable'
        self.log = log
        self.writer = bagio.BagWriter(
            output,
            storage,
            custom_data={
                'recorded_by': graph.RECORDER_NODE,
                'bag_time': 'header.stamp (simulation time); recv_times.csv: wall receive time',
            },
        )
        self.subs: dict[str, object] = {}
        self.explicit = [self.resolve_topic_name(t) for t in (topics or [])]
        self.discover = not self.explicit or all_balancin or record_all
        self.record_all = record_all
        wanted = set(self.explicit)
        if self.discover:
            wanted |= {self.resolve_topic_name(t) for t in KNOWN_TOPICS}
        known = {self.resolve_topic_name(t): ty for t, ty in KNOWN_TOPICS.items()}
        # chain namespaces (launcher --chain): their topics are known too, so they are
        # subscribed from the start instead of after discovery (which missed seconds)
        for ns in chains:
            for t, ty in KNOWN_TOPICS.items():
                if not t.startswith('/'):
                    known[self.resolve_topic_name(f'/{ns.strip("/")}/{t}')] = ty
        if self.discover:
            wanted |= set(known)
        for name in sorted(wanted):
            if name in known:
                self._subscribe(name, known[name])
        self.scan_timer = self.create_timer(scan_period, self.guarded(self._scan))
        self.flush_timer = self.create_timer(flush_period, self.guarded(self.writer.flush))
        self._closed = False
        self._scan()
        # lockstep: a sample is taken once every per-sample topic delivered it
        self._taken = None
        self.acker = None
        # launched graphs: ready once every expected publisher has matched
        self.ready = None
        if ready_topics is not None:
            for name in map(self.resolve_topic_name, ready_topics):
                if name not in self.subs:
                    raise bagio.BagError(f'--ready-topics: {name} is not a known graph topic')
            subs = [self.subs[self.resolve_topic_name(t)] for t in ready_topics]
            self.ready = ReadyReporter(self, subs)
            if lockstep:
                ignored = {self.resolve_topic_name(t) for t in lockstep_ignore}
                per_sample = {s.topic_name for s in subs} - {graph.DIAGNOSTICS.name} - ignored
                self._taken = dict.fromkeys(per_sample, 0)
                self.acker = LockstepAcker(self)

    def _wants(self, name: str) -> bool:
        if name in self.explicit:
            return True
        if not self.discover or name in IGNORED:
            return False
        return self.record_all or balancin_topic(name)

    def _scan(self) -> None:
        for name, types in self.get_topic_names_and_types():
            if name in self.subs or not self._wants(name):
                continue
            if len(types) > 1:
                self.warn_throttled(
                    'types:' + name, f'{name} has several types {types}; recording {types[0]}'
                )
            self._subscribe(name, types[0])

    def _subscribe(self, name: str, msgtype: str) -> None:
        try:
            cls = bagio.message_class(msgtype)
        except (ImportError, AttributeError, ValueError):
            self.warn_throttled(
                'cls:' + name, f'cannot record {name}: type {msgtype} not installed'
            )
            return
        pubs = self.get_publishers_info_by_topic(name)
        reliable = all(p.qos_profile.reliability == ReliabilityPolicy.RELIABLE for p in pubs)
        latched = bool(pubs) and all(
            p.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in pubs
        )
        qos = QoSProfile(
            history=HistoryPolicy.KEEP_LAST,
            depth=DEPTH,
            reliability=ReliabilityPolicy.RELIABLE
            # /diagnostics always reliably: it is slow, and it carries the final counts
            if reliable and (self.reliable or name == graph.DIAGNOSTICS.name)
            else ReliabilityPolicy.BEST_EFFORT,
            durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
        )
        writer = self.writer

        def on_msg(data, _name=name, _type=msgtype):
            if _name not in writer.conns:  # first message: the topic enters the bag
                self._add_topic(_name, _type)
            writer.write(_name, data, recv_ns=time.time_ns())
            if self._taken is not None and _name in self._taken:
                self._taken[_name] += 1
                self.acker.taken(min(self._taken.values()))

        on_msg.__name__ = f'record {name}'
        self.subs[name] = self.create_subscription(cls, name, self.guarded(on_msg), qos, raw=True)

    def _add_topic(self, name: str, msgtype: str) -> None:
        """Register ``name`` in the bag with the offered QoS of its publishers."""
        pubs = self.get_publishers_info_by_topic(name)
        offered = [
            bagio.offered_qos(
                p.qos_profile.reliability == ReliabilityPolicy.RELIABLE,
                p.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL,
                DEPTH,
            )
            for p in pubs
        ] or [bagio.offered_qos(True, False, DEPTH)]
        rihs = next(
            (str(p.topic_type_hash) for p in pubs if str(p.topic_type_hash).startswith('RIHS01_')),
            None,
        )
        self.writer.add_topic(name, msgtype, offered, rihs)

    def close(self) -> None:
        """Close the bag (idempotent) and print the per-topic counts."""
        if self._closed:
            return
        self._closed = True
        self.writer.close()
        counts = self.writer.counts
        total = sum(counts.values())
        lines = [
            f'[balancin_recorder] bag closed: {self.writer.path} '
            f'({total} messages, {len(counts)} topics)'
        ]
        lines += [f'  {n:45s} {counts[n]:8d}' for n in sorted(counts)]
        self.log('\n'.join(lines))

    def destroy_node(self):
        self.close()
        return super().destroy_node()


def parse_args(argv=None):
    p = argparse.ArgumentParser(prog='balancin_record', description=__doc__.split('\n\n')[0])
    p.add_argument('--output', '-o', required=True, metavar='DIR', help='bag directory to create')
    p.add_argument(
        '--topics',
        nargs='+',
        metavar='T',
        default=[],
        help='record exactly these topics (relative names use --ros-args __ns)',
    )
    p.add_argument(
        '--all-balancin',
        action='store_true',
        help='also discover every balancin / IMU topic (the default without --topics)',
    )
    p.add_argument(
        '--all',
        dest='record_all',
        action='store_true',
        help='record every topic except /rosout and /parameter_events',
    )
    p.add_argument(
        '--chains',
        nargs='+',
        metavar='NS',
        default=[],
        help='chain namespaces whose graph topics are subscribed from the start',
    )
    p.add_argument('--storage', choices=('mcap', 'sqlite3'), default='mcap')
    p.add_argument(
        '--reliability',
        choices=('best_effort', 'reliable'),
        default='best_effort',
        help='subscription reliability (default best_effort: a recorder that falls behind '
        'loses samples instead of slowing reliable writers; what it lost is counted against '
        'the publishers in the report; --lockstep records reliably, see docs/tools.md)',
    )
    p.add_argument(
        '--flush-period',
        type=float,
        default=0.5,
        metavar='S',
        help='wall seconds between chunk flushes (data lost on SIGKILL, default 0.5)',
    )
    p.add_argument(
        '--scan-period',
        type=float,
        default=0.2,
        metavar='S',
        help='wall seconds between graph scans for new topics (default 0.2)',
    )
    p.add_argument(
        '--ready-topics',
        nargs='*',
        default=None,
        metavar='TOPIC',
        help=f'report on {graph.READY.name} once each of these topics has a matched '
        'publisher (the launcher passes every topic of the graph it starts)',
    )
    p.add_argument(
        '--lockstep',
        action='store_true',
        help=f'report the samples taken on {graph.LOCKSTEP.name} (with --ready-topics: a '
        'sample is taken once every topic but /diagnostics delivered it)',
    )
    p.add_argument(
        '--lockstep-ignore',
        nargs='*',
        default=[],
        metavar='TOPIC',
        help='ready topics that do not carry one message per sample (lockstep skips them)',
    )
    a = p.parse_args(argv)
    if a.flush_period <= 0 or a.scan_period <= 0:
        p.error('--flush-period and --scan-period must be > 0')
    return a


def main(argv=None) -> int:
    """Console script ``balancin_record``."""
    full = list(sys.argv if argv is None else ['balancin_record'] + list(argv))
    a = parse_args(remove_ros_args(full)[1:])
    node = start_node(
        lambda: RecorderNode(
            a.output,
            a.topics,
            a.all_balancin,
            a.record_all,
            a.storage,
            a.flush_period,
            a.scan_period,
            log=lambda s: print(s, flush=True),
            reliability=a.reliability,
            chains=a.chains,
            ready_topics=a.ready_topics,
            lockstep=a.lockstep,
            lockstep_ignore=a.lockstep_ignore,
        ),
        full,
        refused=(bagio.BagError,),
        label='[balancin_recorder] error',
    )
    print(
        f'[balancin_recorder] recording to {a.output} '
        f'({len(node.subs)} topics subscribed, discovery '
        f'{"on" if node.discover else "off"})',
        flush=True,
    )
    # after the first SIGINT/SIGTERM a second one must not interrupt closing the bag
    orig_destroy = node.destroy_node

    def destroy():
        for s in (signal.SIGINT, signal.SIGTERM):
            signal.signal(s, signal.SIG_IGN)
        return orig_destroy()

    node.destroy_node = destroy
    try:
        code = spin_until_done(make_executor(), [node])
    finally:
        node.close()
    raise SystemExit(code if code is not None else EXIT_OK)


if __name__ == '__main__':
    main()
