"""balancin_record: record balancin topics into a rosbag2 (MCAP) bag.

``python -m balancin_bringup.recorder --output DIR [--topics T ...] [--all-balancin]
[--all] [--storage mcap|sqlite3] [--ros-args ...]``; docs/tools.md
("balancin_record") describes the selection, QoS, taking and loss counts.

Raw subscriptions (CDR bytes, never deserialised) belong to hidden nodes that no
executor spins, spread over ``--participants`` DDS participants, each with its
own receive socket and thread (/diagnostics, which carries the final counts,
alone on the first).  Every ``--take-period`` s each reader's queue is taken in
one batch, with each sample's writer sequence number and reception time, into
:class:`balancin_bringup.bagio.BagWriter`.  The known graph topics (also under
``--chains``, and ``--estimators``) are subscribed at start-up, before their
publishers exist; other topics are found by a graph scan every ``--scan-period`` s.

Losses: on a single-writer topic, gaps in the sequence numbers count every sample
lost before the take (balancin_common.seqgap).  ``recorded.<topic>`` and
``lost.<topic>`` go on /diagnostics every second, and the final report into the
bag itself (the recorder stops last, so no other reader would record it).  Bag
time is the header stamp (simulation time); the DDS reception times (wall, ns
since the epoch) go to ``recv_times.csv`` in the bag.

Stopping: SIGINT or SIGTERM closes the bag (metadata.yaml, MCAP summary) and
prints the per-topic counts.  The last take (/diagnostics first) ends
``BAG_CLOSE_RESERVE`` before the node's ``stop_by`` (runtime.teardown): the
topics it left messages queued on are named (``not_taken_at_stop``, ERROR) in
the final report and the closing lines, and the report counts what is missing
against the publishers' final counts.  Every ``--flush-period`` s the pending
chunk is written out, so after a SIGKILL the bag keeps everything received up
to the last flush (the readers recover it, see bagio).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from typing import NoReturn

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message
from rclpy.utilities import remove_ros_args

from balancin_bringup import bagio
from balancin_common import graph
from balancin_common.lockstep import LockstepAcker
from balancin_common.readiness import ReadyReporter
from balancin_common.runtime import INPUT_QOS, GraphNode, spin_process, start_node
from balancin_common.stamps import SeqGaps
from balancin_kf.kinds import KINDS

#: the graph contract: relative topic -> type (subscribed before publishers appear)
KNOWN_TOPICS = graph.recorded_topics(KINDS)
IGNORED = ('/rosout', '/parameter_events', *(t.name for t in graph.CONTROL))
#: reader history: what the graph's own readers keep (5 s at 1 kHz), so a recorder
#: starved of CPU for a while catches up instead of losing the oldest samples
DEPTH = INPUT_QOS.depth
#: the keep_last depth written as the publishers' offered QoS (what they use)
OFFERED_DEPTH = 1000
DEFAULT_RELIABILITY = 'best_effort'
#: wall seconds between two batches of takes
TAKE_PERIOD = 0.01
DIAGNOSTICS_PERIOD = 1.0  # s
DIAGNOSTICS_QOS = 10
DIAG_NAME = f'{graph.RECORDER_NODE}: recorder'
BAG_CLOSE_RESERVE = 1.0  # wall s: the last take ends that long before stop_by (runtime)
#: the nodes that own the subscriptions (hidden: the name starts with '_'), one per
#: reader participant: _balancin_recorder_take0, _take1, ...
TAKE_NODE = f'_{graph.RECORDER_NODE}_take'
#: DDS participants (rclpy contexts) the readers are spread over: each brings its own
#: receive socket (buffer) and receive thread; the first is /diagnostics' alone
PARTICIPANTS = 5
MAX_PARTICIPANTS = 16


def balancin_topic(name: str) -> bool:
    """The default selection: balancin topics, IMU topics, /clock, /diagnostics."""
    return (
        'balancin' in name or '/imu/' in name or name in (graph.CLOCK.name, graph.DIAGNOSTICS.name)
    )


class _Stream:
    """One recorded topic: its raw subscription and its loss count."""

    __slots__ = ('name', 'type', 'sub', 'cls', 'gaps', 'single')

    def __init__(self, name, msgtype, sub, cls):
        self.name, self.type, self.sub, self.cls = name, msgtype, sub, cls
        self.gaps = SeqGaps()
        self.single = True  # never seen with more than one writer: gaps are losses


class RecorderNode(GraphNode):
    """Raw subscriptions, taken in batches -> BagWriter (see the module docstring)."""

    # the options of parse_args, by their dest names (main passes them as they are)
    # fmt: off
    def __init__(self, output, topics=None, all_balancin=False, record_all=False, storage='mcap',
                 flush_period=0.5, scan_period=0.2, log=print, reliability=DEFAULT_RELIABILITY,
                 chains=(), estimators=(), ready_topics=None, lockstep=False, lockstep_ignore=(),
                 take_period=TAKE_PERIOD, depth=DEPTH, participants=PARTICIPANTS, **kwargs):
        # fmt: on
        super().__init__(graph.RECORDER_NODE, **kwargs)
        self.reliable = reliability == 'reliable'
        self.depth = int(depth)
        self.log = log
        bag_time = 'header.stamp (simulation time); recv_times.csv: wall receive time'
        custom = {'recorded_by': graph.RECORDER_NODE, 'bag_time': bag_time}
        self.writer = bagio.BagWriter(output, storage, custom_data=custom)
        # the subscriptions live on nodes no executor spins: the take timer empties
        # them in batches, with the message info (sequence numbers) of every sample
        self.take_contexts, self.take_nodes = _take_nodes(self, int(participants))
        try:
            self.streams: dict[str, _Stream] = {}
            self.max_batch = 0  # the most samples one take found queued on one topic
            self.not_taken: set[str] = set()  # topics the bounded last take left queued
            self.explicit = [self.resolve_topic_name(t) for t in (topics or [])]
            self.discover = not self.explicit or all_balancin or record_all
            self.record_all = record_all
            self._closed = False
            self._final = False  # the final report is in the bag: /diagnostics is no longer taken
            self._subscribe_known(chains, estimators)
            self.pub_diag = self.create_publisher(
                DiagnosticArray, graph.DIAGNOSTICS.name, DIAGNOSTICS_QOS
            )
            self.scan_timer = self.create_timer(scan_period, self.guarded(self.scan))
            self.take_timer = self.create_timer(take_period, self.guarded(self.take_all))
            self.flush_timer = self.create_timer(flush_period, self.guarded(self.writer.flush))
            self.diag_timer = self.create_timer(
                DIAGNOSTICS_PERIOD, self.guarded(self.publish_diagnostics)
            )
            self.scan()
            self._readiness(ready_topics, lockstep, lockstep_ignore)
        except BaseException:  # a refused option: no participant may outlive the node
            self._release_take_nodes()
            raise

    def _subscribe_known(self, chains, estimators) -> None:
        """Subscribe the known graph topics wanted, before their publishers exist."""
        known = {self.resolve_topic_name(t): ty for t, ty in KNOWN_TOPICS.items()}
        # chain namespaces (launcher --chain): their topics are known too, so they are
        # subscribed from the start instead of after discovery (which missed seconds)
        for ns in chains:
            for t, ty in KNOWN_TOPICS.items():
                if not t.startswith('/'):
                    known[self.resolve_topic_name(f'/{ns.strip("/")}/{t}')] = ty
        # outside estimators (launcher --estimator): sensor_msgs/Imu, from the start
        for t in estimators:
            known[self.resolve_topic_name(t)] = graph.IMU_RAW.type_name
        wanted = {*self.explicit, *map(self.resolve_topic_name, estimators)}
        if self.discover:
            wanted |= set(known)
        for name in sorted(wanted & known.keys()):
            self._subscribe(name, known[name])

    def _readiness(self, ready_topics, lockstep: bool, lockstep_ignore) -> None:
        """Launched graphs: ready once every expected publisher has matched; lockstep:
        a sample is taken once every per-sample topic delivered it."""
        self._taken = self.acker = self.ready = None
        if ready_topics is None:
            return
        names = [self.resolve_topic_name(t) for t in ready_topics]
        for name in names:
            if name not in self.streams:
                raise bagio.BagError(f'--ready-topics: {name} is not a known graph topic')
        subs = [self.streams[name].sub for name in names]
        self.ready = ReadyReporter(self, subs)
        if lockstep:
            ignored = {self.resolve_topic_name(t) for t in lockstep_ignore}
            per_sample = {s.topic_name for s in subs if graph.per_sample(s.topic_name)}
            self._taken = dict.fromkeys(per_sample - ignored, 0)
            self.acker = LockstepAcker(self)

    def _wants(self, name: str) -> bool:
        if name in self.explicit:
            return True
        if not self.discover or name in IGNORED:
            return False
        return self.record_all or balancin_topic(name)

    def scan(self) -> None:
        for s in self.streams.values():
            if s.single and s.sub.get_publisher_count() > 1:
                s.single = False  # interleaved sequence numbers: no loss count
        for name, types in self.get_topic_names_and_types():
            if name in self.streams or not self._wants(name):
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
            self.warn_throttled('cls:' + name, f'cannot record {name}: type {msgtype} not installed')
            return
        pubs = self.get_publishers_info_by_topic(name)
        # /diagnostics always reliably: it is slow, and it carries the final counts
        reliable = all(map(_reliable, pubs)) and (self.reliable or name == graph.DIAGNOSTICS.name)
        latched = bool(pubs) and all(map(_latched, pubs))
        qos = QoSProfile(
            history=HistoryPolicy.KEEP_LAST,
            depth=self.depth,
            reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
            durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
        )
        # never called: the take nodes are not spun, take_all() takes the samples
        owner = self._owner(name)
        sub = owner.create_subscription(cls, name, _never_called, qos, raw=True)
        self.streams[name] = _Stream(name, msgtype, sub, cls)

    def _owner(self, name: str):
        """The take node of a new reader: /diagnostics on the first, alone (with two or
        more), the other topics in turn on the rest."""
        nodes = self.take_nodes
        if len(nodes) == 1 or name == graph.DIAGNOSTICS.name:
            return nodes[0]
        data = sum(1 for t in self.streams if t != graph.DIAGNOSTICS.name)
        return nodes[1 + data % (len(nodes) - 1)]

    def take_all(self, until: float = math.inf) -> int:
        """Take every queued sample of every topic (/diagnostics first) into the bag,
        until monotonic ``until`` [s]; return how many."""
        total = 0
        for s in sorted(self.streams.values(), key=lambda s: s.name != graph.DIAGNOSTICS.name):
            if self._final and s.name == graph.DIAGNOSTICS.name:
                continue
            n = self._take(s, until)
            if n and self._taken is not None and s.name in self._taken:
                self._taken[s.name] += n
            total += n
        if total and self._taken is not None:
            self.acker.taken(min(self._taken.values()))
        return total

    def _take(self, s: _Stream, until: float) -> int:
        """Take up to one history's worth of ``s`` into the bag (the per-message path);
        past ``until`` the topic goes to ``not_taken`` once a message shows it queued."""
        handle = s.sub.handle
        take, cls, limit = handle.take_message, s.cls, self.depth
        datas, recv, update = [], [], s.gaps.update
        with handle:
            while len(datas) < limit:
                got = take(cls, True)
                if got is None:
                    break
                data, info = got
                datas.append(data)
                recv.append(info['received_timestamp'])
                update(info['publication_sequence_number'])
                if time.monotonic() >= until:
                    self.not_taken.add(s.name)
                    break
        if len(datas) > self.max_batch:
            self.max_batch = len(datas)  # near depth: the history was about to overflow
        if datas:
            if s.name not in self.writer.conns:  # first message: the topic enters the bag
                self._add_topic(s.name, s.type)
            self.writer.write_batch(s.name, datas, recv)
        return len(datas)

    def _add_topic(self, name: str, msgtype: str) -> None:
        """Register ``name`` in the bag with the offered QoS of its publishers."""
        pubs = self.get_publishers_info_by_topic(name)
        offered = [bagio.offered_qos(_reliable(p), _latched(p), OFFERED_DEPTH) for p in pubs]
        offered = offered or [bagio.offered_qos(True, False, OFFERED_DEPTH)]
        hashes = [str(p.topic_type_hash) for p in pubs]
        rihs = next((h for h in hashes if h.startswith('RIHS01_')), None)
        self.writer.add_topic(name, msgtype, offered, rihs)

    def losses(self) -> dict[str, int]:
        """topic -> messages lost before the take (sequence gaps), single-writer topics."""
        return {n: s.gaps.lost for n, s in self.streams.items() if s.single and s.gaps.taken}

    def diagnostics(self) -> DiagnosticArray:
        """recorded.<topic> (messages in the bag) and lost.<topic> (sequence gaps)."""
        lost, counts = self.losses(), self.writer.counts
        pairs = [(f'recorded.{t}', n) for t, n in counts.items()]
        pairs += [(f'lost.{t}', n) for t, n in lost.items()]
        pairs += [
            ('max_batch', self.max_batch),
            ('not_taken_at_stop', ','.join(sorted(self.not_taken))),
        ]
        st = DiagnosticStatus(name=DIAG_NAME, hardware_id=str(self.writer.path))
        st.values = [KeyValue(key=k, value=str(n)) for k, n in pairs]
        total = sum(lost.values())
        st.level = DiagnosticStatus.WARN if total else DiagnosticStatus.OK
        st.message = f'{total} messages lost before the recorder took them'
        if not total:
            st.message = f'{sum(counts.values())} messages recorded'
        if self.not_taken:
            st.level, st.message = DiagnosticStatus.ERROR, f'{st.message}; {self.not_taken_text}'
        arr = DiagnosticArray(status=[st])
        arr.header.stamp = self.get_clock().now().to_msg()
        return arr

    def publish_diagnostics(self) -> None:
        self.pub_diag.publish(self.diagnostics())

    def final_report(self) -> None:
        """Take what is queued, then put the final counts into the bag and on /diagnostics.

        The recorder stops last, so no reader would record its final report: it
        writes it into the bag itself and stops taking /diagnostics (its own
        copy would come back through DDS).
        """
        if self._closed or self._final:
            return
        try:
            self.take_all(self.stop_by - BAG_CLOSE_RESERVE)
            arr = self.diagnostics()
            self._final = True
            if graph.DIAGNOSTICS.name not in self.writer.conns:  # nobody else reported
                self._add_topic(graph.DIAGNOSTICS.name, graph.DIAGNOSTICS.type_name)
            self.writer.write(graph.DIAGNOSTICS.name, serialize_message(arr))
            if rclpy.ok():
                self.pub_diag.publish(arr)
        except Exception as exc:  # noqa: BLE001 - shutting down: report, never raise
            self.log(f'[balancin_recorder] final report failed: {exc}')

    def close(self) -> None:
        """Take what is left, close the bag (idempotent) and print the per-topic counts."""
        if self._closed:
            return
        try:
            self.take_all(self.stop_by - BAG_CLOSE_RESERVE)
        except Exception:  # noqa: BLE001 - the context may be gone already
            pass
        self._closed = True
        self.writer.close()
        counts, lost = self.writer.counts, self.losses()
        lines = [
            f'[balancin_recorder] bag closed: {self.writer.path} '
            f'({sum(counts.values())} messages, {len(counts)} topics, '
            f'{sum(lost.values())} lost before the take, at most {self.max_batch} '
            f'of {self.depth} queued on a topic)'
        ]
        lines += [
            f'  {n:45s} {counts[n]:8d}' + (f'  lost {lost[n]}' if lost.get(n) else '')
            for n in sorted(counts)
        ]
        if self.not_taken:
            lines.append(f'[balancin_recorder] {self.not_taken_text}')
        self.log('\n'.join(lines))

    @property
    def not_taken_text(self) -> str:
        queued = ', '.join(sorted(self.not_taken))
        return f'the last take stopped at the stop deadline with messages queued on {queued}'

    def close_outputs(self) -> None:
        """The bag is closed before the DDS teardown, which may be cut short."""
        self.close()

    def destroy_node(self):
        self.close()
        self._release_take_nodes()
        return super().destroy_node()

    def _release_take_nodes(self) -> None:
        for n in self.take_nodes:
            n.destroy_node()
        for c in self.take_contexts:
            c.try_shutdown()


def _take_nodes(node, participants: int):
    """``participants`` hidden take nodes: the first in ``node``'s context, each other
    one in a context of its own (a DDS participant, same domain and profile)."""
    if not 1 <= participants <= MAX_PARTICIPANTS:
        raise bagio.BagError(
            f'--participants must be in 1..{MAX_PARTICIPANTS} (got {participants})'
        )
    contexts = []
    for _ in range(participants - 1):
        ctx = rclpy.Context()
        ctx.init(initialize_logging=False, domain_id=node.context.get_domain_id())
        contexts.append(ctx)
    kw = dict(namespace=node.get_namespace(), enable_rosout=False, start_parameter_services=False)
    ctxs = enumerate([node.context, *contexts])
    nodes = [rclpy.create_node(f'{TAKE_NODE}{i}', context=ctx, **kw) for i, ctx in ctxs]
    return contexts, nodes


def _reliable(pub) -> bool:
    """A publisher (TopicEndpointInfo) offers reliable delivery."""
    return pub.qos_profile.reliability == ReliabilityPolicy.RELIABLE


def _latched(pub) -> bool:
    """A publisher (TopicEndpointInfo) offers transient-local durability."""
    return pub.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL


def _never_called(_msg) -> None:
    raise AssertionError('the recorder takes its samples in take_all()')


def parse_args(argv=None):
    p = argparse.ArgumentParser(prog='balancin_record', description=__doc__.split('\n\n')[0])
    add = p.add_argument
    # fmt: off
    add('--output', '-o', required=True, metavar='DIR', help='bag directory to create')
    add('--topics', nargs='+', metavar='T', default=[], help='record exactly these topics (relative names use --ros-args __ns)')
    add('--all-balancin', action='store_true', help='also discover every balancin / IMU topic (the default without --topics)')
    add('--all', dest='record_all', action='store_true', help='record every topic except /rosout and /parameter_events')
    add('--chains', nargs='+', metavar='NS', default=[], help='chain namespaces whose graph topics are subscribed from the start')
    add('--storage', choices=('mcap', 'sqlite3'), default='mcap')
    add('--reliability', choices=('best_effort', 'reliable'), default=DEFAULT_RELIABILITY,
        help=f'subscription reliability toward reliable publishers (default {DEFAULT_RELIABILITY}; see docs/tools.md)')
    add('--depth', type=int, default=DEPTH, metavar='N', help=f'keep_last depth of every reader history (default {DEPTH})')
    add('--take-period', type=float, default=TAKE_PERIOD, metavar='S',
        help=f'wall seconds between two batches of takes (default {TAKE_PERIOD})')
    add('--flush-period', type=float, default=0.5, metavar='S',
        help='wall seconds between chunk flushes (data lost on SIGKILL, default 0.5)')
    add('--scan-period', type=float, default=0.2, metavar='S',
        help='wall seconds between graph scans for new topics (default 0.2)')
    add('--estimators', nargs='*', default=[], metavar='TOPIC',
        help='sensor_msgs/Imu outputs of outside estimators, subscribed from the start '
        '(the launcher passes its --estimator topics)')
    add('--ready-topics', nargs='*', default=None, metavar='TOPIC',
        help=f'report on {graph.READY.name} once each of these topics has a matched '
        'publisher (the launcher passes every topic of the graph it starts)')
    add('--lockstep', action='store_true',
        help=f'report the samples taken on {graph.LOCKSTEP.name} (with --ready-topics: a '
        'sample is taken once every per-sample topic, not /clock nor /diagnostics, delivered it)')
    add('--lockstep-ignore', nargs='*', default=[], metavar='TOPIC',
        help='per-sample ready topics that no node publishes in this graph (lockstep skips them)')
    add('--participants', type=int, default=PARTICIPANTS, metavar='N',
        help=f'DDS participants the readers are spread over, each with its own receive '
        f'socket and thread (default {PARTICIPANTS}, range 1-{MAX_PARTICIPANTS})')
    # fmt: on
    a = p.parse_args(argv)
    if min(a.flush_period, a.scan_period, a.take_period) <= 0 or a.depth < 1:
        p.error('--flush-period, --scan-period, --take-period and --depth must be > 0')
    if not 1 <= a.participants <= MAX_PARTICIPANTS:
        p.error(f'--participants must be in 1..{MAX_PARTICIPANTS} (got {a.participants})')
    return a


def main(argv=None) -> NoReturn:
    """Console script ``balancin_record``."""
    full = list(sys.argv if argv is None else ['balancin_record'] + list(argv))
    a = parse_args(remove_ros_args(full)[1:])
    node = start_node(
        lambda: RecorderNode(**vars(a), log=lambda s: print(s, flush=True)),
        full,
        refused=(bagio.BagError,),
        label='[balancin_recorder] error',
    )
    print(
        f'[balancin_recorder] recording to {a.output} '
        f'({len(node.streams)} topics subscribed, discovery '
        f'{"on" if node.discover else "off"})',
        flush=True,
    )
    try:
        spin_process([node])  # ends the process once the bag is closed
    finally:
        node.close()  # should the spin raise


if __name__ == '__main__':
    main()
