"""rosbag2 writing and reading for the balancin tools (pure Python: rosbags, no rclpy).

The bag format, its bag time and what survives a SIGKILL: docs/tools.md (``balancin_record``,
bag format).  Bag time is the message's ``header.stamp`` (or leading
``builtin_interfaces/Time``, ``/clock``); a message without one, stamped by its node's own
clock (``NODE_CLOCK_TYPES``) or more than ``STAMP_WINDOW`` from the latest accepted stamp
gets that latest stamp (0 before the clock starts).  A closed MCAP bag is read from its
summary's chunk indexes and the chunks' message indexes (:meth:`BagReader.payloads`, numpy
over whole channels); rosbags reads sqlite3 bags and MCAP files without indexes; a SIGKILLed
bag (no ``metadata.yaml``, no MCAP summary) is scanned record by record, keeping the complete
chunks (``complete = False``, ``warning``), and :func:`repair` writes a closed copy.
"""

from __future__ import annotations

import functools
import importlib
import shutil
import struct
from dataclasses import dataclass, field
from io import BytesIO
from operator import itemgetter
from pathlib import Path

import numpy as np
from mcap.reader import make_reader
from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.rosbag2.storage_mcap import (
    Channel,
    McapReader,
    McapWriter,
    decompress,
    write_channel,
    write_string,
)

from balancin_common.stamps import NS_PER_S

#: RMW_DURATION_INFINITE as rosbag2 writes it in the QoS YAML
INFINITE = QosTime(9223372036, 854775807)
RECV_FILE = 'recv_times.csv'
MCAP_MAGIC = b'\x89MCAP0\r\n'
#: types whose header stamp is the publishing node's clock, not the data's time base
NODE_CLOCK_TYPES = frozenset({'diagnostic_msgs/msg/DiagnosticArray'})

#: MCAP message record: opcode, length, channel id, sequence, log time, publish time
_MSG_HEAD = struct.Struct('<BQHIQQ')
#: any MCAP record's opcode and length; a message record's body up to its log time
_RECORD, _MSG_BODY = struct.Struct('<BQ'), struct.Struct('<HIQ')
#: a leading builtin_interfaces/Time after the CDR encapsulation header
_STAMP_LE, _STAMP_BE = struct.Struct('<iI'), struct.Struct('>iI')
CHUNK_BYTES = 1 << 20
#: stamps further than this from the bag clock are on another time base [ns]
STAMP_WINDOW = 60 * NS_PER_S

#: stamp_kind of a type whose first field has one of these types
_STAMP_FIELDS = {'std_msgs/msg/Header': 'header', 'builtin_interfaces/msg/Time': 'time'}


class BagError(Exception):
    """A bag that cannot be used, with a message fit for the user."""


@functools.cache
def typestore():
    """The rosbags type store with the ROS 2 Jazzy message definitions (cached)."""
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


def offered_qos(reliable: bool = True, transient_local: bool = False, depth: int = 1000) -> Qos:
    """One offered QoS profile in rosbags' form (keep_last ``depth``)."""
    return Qos(
        QosHistory.KEEP_LAST,
        depth,
        QosReliability.RELIABLE if reliable else QosReliability.BEST_EFFORT,
        QosDurability.TRANSIENT_LOCAL if transient_local else QosDurability.VOLATILE,
        INFINITE,
        INFINITE,
        QosLiveliness.AUTOMATIC,
        INFINITE,
        False,
    )


def stamp_kind(msgtype: str) -> str | None:
    """'header' / 'time' if the type's first field carries a stamp, else None."""
    try:
        _, fields = typestore().fielddefs[msgtype]
    except KeyError:
        return None
    ftype = fields[0][1] if fields else ()
    return _STAMP_FIELDS.get(ftype[1] if len(ftype) > 1 else None)


def cdr_stamp_ns(data: bytes) -> int | None:
    """The leading builtin_interfaces/Time of a CDR message, in ns (None if too short).

    Both a Header and a bare Time start with int32 sec, uint32 nanosec right
    after the 4-byte encapsulation header, in the byte order that header names.
    """
    if len(data) < 12:
        return None
    sec, nsec = (_STAMP_LE if data[1] == 1 else _STAMP_BE).unpack_from(data, 4)
    return sec * NS_PER_S + nsec


def message_class(msgtype: str):
    """The rclpy message class of 'pkg/msg/Name' (for publishers/subscriptions)."""
    pkg, kind, name = msgtype.split('/')
    return getattr(importlib.import_module(f'{pkg}.{kind}'), name)


def deserialize(data: bytes, msgtype: str):
    """CDR bytes -> rosbags message object (fields as in ROS).

    Trailing padding is accepted: rclpy/Fast CDR may align an empty trailing
    float64 sequence to 8 bytes, which rosbags' strict size check rejects.
    """
    ts = typestore()
    msgdef = ts.get_msgdef(msgtype)
    if len(data) < 4:
        raise ValueError(f'{len(data)} bytes are not a CDR message')
    func = msgdef.deserialize_cdr_le if data[1] == 1 else msgdef.deserialize_cdr_be
    msg, _ = func(memoryview(data)[4:], 0, msgdef.cls, ts)
    return msg


def serialize(msg, msgtype: str) -> bytes:
    """rosbags message object -> CDR bytes."""
    return bytes(typestore().serialize_cdr(msg, msgtype))


# --------------------------------------------------------------------------- writing
class _McapChannelHash(McapWriter):
    """rosbags' MCAP writer, with rosbag2's channel metadata: QoS and type hash."""

    def add_connection(self, connection, offered_qos_profiles: str) -> None:
        metadata = BytesIO()
        for key, value in (
            ('offered_qos_profiles', offered_qos_profiles),
            ('topic_type_hash', connection.digest or ''),
        ):
            write_string(metadata, key)
            write_string(metadata, value)
        c = connection
        fmt = c.ext.serialization_format
        self.channels.append(Channel(c.id, c.msgtype, c.topic, fmt, metadata.getvalue()))
        self.channel_stats[connection.id] = 0
        write_channel(self.chunk.bio, self.channels[-1], self.schemas)


class _Rosbag2Writer(Writer):
    STORAGE_PLUGINS = {**Writer.STORAGE_PLUGINS, StoragePlugin.MCAP: _McapChannelHash}


def msgdef(msgtype: str) -> str:
    """The ROS 2 definition text of ``msgtype``: what MCAP schemas and Foxglove channels carry."""
    return typestore().generate_msgdef(msgtype, ros_version=2)[0]


class BagWriter:
    """A rosbag2 bag being written; messages are raw CDR bytes.

    ``write`` is cheap (the bytes go into the pending chunk); call ``flush``
    periodically (the recorder does, every ``flush_period``) so that a killed
    process leaves everything up to the last flush readable.
    """

    def __init__(
        self, path, storage: str = 'mcap', version: int = 9, custom_data: dict | None = None
    ):
        plugin = {'mcap': StoragePlugin.MCAP, 'sqlite3': StoragePlugin.SQLITE3}.get(storage)
        if plugin is None:
            raise BagError(f"unknown storage '{storage}' (valid: mcap, sqlite3)")
        self.path = Path(path)
        if self.path.exists():
            raise BagError(f'{self.path} exists already; not overwriting a bag')
        self.storage = storage
        self._w = _Rosbag2Writer(self.path, version=version, storage_plugin=plugin)
        for k, v in (custom_data or {}).items():
            self._w.set_custom_data(str(k), str(v))
        self._w.open()
        # MCAP without compression: append message records directly (what
        # McapWriter.write does, without its per-call BytesIO)
        self._fast = (
            self._w.storage
            if isinstance(self._w.storage, McapWriter) and not self._w.storage.compression
            else None
        )
        self.conns: dict[str, object] = {}
        self.counts: dict[str, int] = {}
        self._kind: dict[str, str | None] = {}
        self.last_stamp = 0
        self._seen = False
        self._recv = open(self.path / RECV_FILE, 'w', buffering=1 << 16)
        self._recv.write('topic,bag_time_ns,recv_wall_ns\n')
        self.closed = False

    def add_topic(self, topic: str, msgtype: str, qos=None, rihs01: str | None = None):
        """Register ``topic`` (once); ``qos`` is a list of :func:`offered_qos` profiles."""
        if topic in self.conns:
            return self.conns[topic]
        ts = typestore()
        if msgtype in ts.fielddefs:
            text, rihs01 = msgdef(msgtype), rihs01 or ts.hash_rihs01(msgtype)
        else:  # a type unknown to the Jazzy store: no definition, keep the graph's hash
            text, rihs01 = '', rihs01 or 'RIHS01_' + '0' * 64
        qos = list(qos or [offered_qos()])
        conn = self._w.add_connection(
            topic, msgtype, msgdef=text, rihs01=rihs01, offered_qos_profiles=qos
        )
        self.conns[topic] = conn
        self.counts[topic] = 0
        self._kind[topic] = None if msgtype in NODE_CLOCK_TYPES else stamp_kind(msgtype)
        return conn

    def _fast_append(self, cid: int, times: list, datas: list) -> None:
        """MCAP fast path: messages of one channel into the open chunk, with the
        chunk, file and writer statistics; closes the chunk past CHUNK_BYTES
        (checked once per call, so a batch can overshoot it by its own size)."""
        st, w = self._fast, self._w
        chunk = st.chunk
        lo, hi = min(times), max(times)
        chunk.message_start_time = min(chunk.message_start_time, lo)
        chunk.message_end_time = max(chunk.message_end_time, hi)
        st.message_start_time = min(st.message_start_time, lo)
        st.message_end_time = max(st.message_end_time, hi)
        w.min_timestamp = min(w.min_timestamp, lo)
        w.max_timestamp = max(w.max_timestamp, hi)
        n = len(datas)
        st.channel_stats[cid] += n
        w.counts[cid] += n
        bio, index, pack = chunk.bio, chunk.msgs[cid], _MSG_HEAD.pack
        pos = bio.tell()
        parts = []
        for t, data in zip(times, datas):
            index.append((t, pos))
            parts += (pack(0x05, 22 + len(data), cid, 0, t, t), data)
            pos += 31 + len(data)  # opcode, length, then the 22-byte message header
        bio.write(b''.join(parts))
        if pos > CHUNK_BYTES:
            st.close_chunk()

    def write(
        self, topic: str, data: bytes, t_ns: int | None = None, recv_ns: int | None = None
    ) -> int:
        """Append one serialized message; returns its bag time [ns] (``t_ns``, default: its
        stamp or the latest stamp seen, module docstring)."""
        if t_ns is None:
            t_ns = self._bag_times(topic, [data])[0]
        conn = self.conns[topic]
        if self._fast is not None:
            self._fast_append(conn.id, [int(t_ns)], [data])
        else:
            self._w.write(conn, int(t_ns), data)
        self.counts[topic] += 1
        if recv_ns is not None:
            self._recv.write(f'{topic},{t_ns},{recv_ns}\n')
        return t_ns

    def write_batch(self, topic: str, datas: list, recv_ns: list | None = None) -> None:
        """Append serialized messages of one topic, in order, as :meth:`write` does for
        each; the recorder's path (lookups and chunk statistics once per batch)."""
        if self._fast is None or not datas:
            for i, data in enumerate(datas):
                self.write(topic, data, recv_ns=None if recv_ns is None else recv_ns[i])
            return
        cid = self.conns[topic].id
        times = self._bag_times(topic, datas)
        self._fast_append(cid, times, datas)
        self.counts[topic] += len(datas)
        if recv_ns is not None:
            self._recv.write(''.join(f'{topic},{t},{r}\n' for t, r in zip(times, recv_ns)))

    def _bag_times(self, topic: str, datas: list) -> list[int]:
        """The bag time of each message of ``datas`` (one topic), in order."""
        last, seen = self.last_stamp, self._seen
        if not self._kind.get(topic):
            return [last] * len(datas)
        times = []
        for data in datas:
            t = cdr_stamp_ns(data)
            if t is not None and t >= 0 and (not seen or abs(t - last) <= STAMP_WINDOW):
                seen, last = True, max(last, t)
                times.append(t)
            else:
                times.append(last)
        self.last_stamp, self._seen = last, seen
        return times

    def flush(self) -> None:
        """Make everything written so far survive a killed process."""
        st = self._w.storage
        if st is None:
            return
        if hasattr(st, 'close_chunk'):  # MCAP
            if st.chunk.bio.tell():
                st.close_chunk()
            st.bio.flush()
        elif hasattr(st, 'conn'):  # sqlite3
            st.conn.commit()
        self._recv.flush()

    def close(self) -> None:
        """Finish the storage file and write metadata.yaml (idempotent)."""
        if self.closed:
            return
        self.closed = True
        self._recv.close()
        self._w.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


# --------------------------------------------------------------------------- reading
@dataclass
class Payloads:
    """One topic's CDR messages in bag-time order: bag times ``t`` [ns] (int64) and
    message i = ``buf[start[i] : start[i] + size[i]]`` (``buf`` uint8, shared)."""

    t: np.ndarray
    buf: np.ndarray
    start: np.ndarray
    size: np.ndarray

    @classmethod
    def of(cls, datas: list, t=None) -> Payloads:
        """The payloads of a list of messages (bag times ``t``, default 0)."""
        size = np.fromiter(map(len, datas), np.int64, len(datas))
        t = np.zeros(len(datas), np.int64) if t is None else np.asarray(t, np.int64)
        buf = np.frombuffer(b''.join(datas), np.uint8)
        return cls(t, buf, np.cumsum(size) - size, size)

    def __len__(self) -> int:
        return len(self.t)

    def data(self, i: int) -> bytes:
        return self.buf[self.start[i] : self.start[i] + self.size[i]].tobytes()


@dataclass
class Topic:
    """One topic of a bag."""

    name: str
    msgtype: str
    count: int
    qos: list = field(default_factory=list)


class BagReader:
    """Messages of a bag (closed or cut off), in bag-time order.

    Attributes: ``topics`` {name: Topic}, ``complete`` (False for a bag that was
    not closed), ``warning`` (what was lost, or '').
    """

    def __init__(self, path):
        self.path = Path(path)
        self.complete = True
        self.warning = ''
        self.topics: dict[str, Topic] = {}
        self._messages = None  # scanned MCAP: list of (t, topic, data)
        self._mcap_files: list[Path] = []
        self._index: dict | None = None  # closed MCAP: {topic: Payloads} (_mcap_index)
        self._reader = None
        self._open()

    def _open(self):
        from rosbags.rosbag2 import Reader

        p = self.path
        if not p.exists():
            raise BagError(f'no such bag: {p}')
        if p.is_dir() and not (p / 'metadata.yaml').exists():
            files = sorted(p.glob('*.mcap')) + sorted(p.glob('*.db3'))
            if not files:
                raise BagError(f'{p} is not a rosbag2 bag (no metadata.yaml, no .mcap/.db3 file)')
            p = files[0]
            self.complete = False
        try:
            if p.suffix == '.mcap' and not self.complete:
                self._recover_mcap(p)
                return
            self._reader = Reader(p)
            self._reader.open()
        except BagError:
            raise
        except Exception as exc:  # noqa: BLE001 - rosbags raises several types
            if p.is_file() and p.suffix == '.mcap':
                self.complete = False
                self._recover_mcap(p)
                return
            raise BagError(f'cannot read bag {self.path}: {exc}') from None
        if not self.complete:
            self.warning = (
                f'bag {self.path} was not closed (no metadata.yaml); '
                'read the committed messages of the database'
            )
        for c in self._reader.connections:
            qos = list(getattr(c.ext, 'offered_qos_profiles', []))
            self.topics.setdefault(c.topic, Topic(c.topic, c.msgtype, 0, qos)).count += c.msgcount
        storages = getattr(self._reader.storage, 'storages', [self._reader.storage])
        if all(isinstance(st, McapReader) for st in storages):
            self._mcap_files = [Path(st.path) for st in storages]

    def _recover_mcap(self, file: Path):
        """Read an MCAP without a usable summary: every complete record (_McapScan)."""
        scan, size = _scan(file)
        self._messages = scan.sorted()
        for topic, msgtype in scan.channels.values():
            self.topics.setdefault(topic, Topic(topic, msgtype, 0))
        for _, topic, _ in self._messages:
            self.topics[topic].count += 1
        last = self._messages[-1][0] * 1e-9 if self._messages else float('nan')
        self.warning = (
            f'bag {self.path} was not closed properly (killed recorder?): recovered '
            f'{len(self._messages)} messages up to bag time {last:.3f} s; '
            f'{size - scan.good} trailing bytes (the unfinished chunk) are lost'
            + (f' [{scan.stop_reason}]' if scan.stop_reason else '')
        )

    def _indexed(self) -> dict:
        """{topic: Payloads} of a closed MCAP bag from its indexes ({} without them)."""
        if self._index is None:
            try:
                self._index = (_mcap_index(self._mcap_files) if self._mcap_files else None) or {}
            except Exception:  # noqa: BLE001 - a corrupt index: rosbags' reader says what is wrong
                self._index = {}
        return self._index

    def payloads(self, topics=None) -> dict[str, Payloads]:
        """{topic: Payloads} of the topics with messages (all, or those in ``topics``);
        a closed MCAP bag's from its message indexes, no per-message Python."""
        if self._indexed():
            return {k: v for k, v in self._index.items() if topics is None or k in topics}
        raw: dict = {}
        for topic, _, t, data in self.messages(topics):
            raw.setdefault(topic, ([], []))
            raw[topic][0].append(t)
            raw[topic][1].append(data)
        return {topic: Payloads.of(datas, t) for topic, (t, datas) in raw.items()}

    def messages(self, topics=None):
        """Yield (topic, msgtype, bag_time_ns, cdr_bytes) in bag-time order (ties in
        file order, as rosbags yields them)."""
        want = None if topics is None else set(topics)
        if self._indexed():
            yield from _merged(self.payloads(want), self.topics)
            return
        if self._messages is not None:
            for t, topic, data in self._messages:
                if want is None or topic in want:
                    yield topic, self.topics[topic].msgtype, t, data
            return
        conns = [c for c in self._reader.connections if want is None or c.topic in want]
        if not conns:
            return
        for c, t, data in self._reader.messages(connections=conns):
            yield c.topic, c.msgtype, t, bytes(data)

    def recv_times(self, topics=None) -> dict:
        """{topic: {bag_time_ns: recv_wall_ns}} from recv_times.csv (empty if absent), of
        every topic or of those in ``topics``; a last line cut off by a kill is left out."""
        f = _bag_dir(self.path) / RECV_FILE
        want = tuple(t + ',' for t in (self.topics if topics is None else topics))
        out: dict = {}
        for line in f.read_text().split('\n')[1:-1] if f.is_file() else ():
            if line.startswith(want):
                try:
                    topic, t, recv = line.split(',')
                    out.setdefault(topic, {})[int(t)] = int(recv)
                except ValueError:
                    continue
        return out

    def close(self):
        if self._reader is not None:
            self._reader.close()
            self._reader = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class _McapScan:
    """The complete records of an MCAP file, scanned one by one (a killed recorder's
    bag): ``channels`` {id: (topic, schema name)}, ``msgs`` [(log time, channel id,
    payload)] in file order, ``good`` (where the last complete top-level record ends)
    and ``stop_reason`` (why the scan stopped early, or '')."""

    def __init__(self, data: bytes):
        self.schemas, self.channels, self.msgs = {}, {}, []
        self.good, self.stop_reason = len(MCAP_MAGIC), ''
        try:
            self._parse(data, len(MCAP_MAGIC), len(data), True)
        except (struct.error, IndexError, ValueError) as exc:
            self.stop_reason = f'corrupt record ({exc})'

    def sorted(self) -> list:
        """(log time, topic, payload) of the messages of known channels, in log-time
        order (ties in file order)."""
        topic = {cid: name for cid, (name, _) in self.channels.items()}
        return [
            (t, topic[c], data) for t, c, data in sorted(self.msgs, key=itemgetter(0)) if c in topic
        ]

    def _parse(self, buf: bytes, start: int, stop: int, top: bool) -> None:
        i, msgs, head, body = start, self.msgs, _RECORD.unpack_from, _MSG_BODY.unpack_from
        while i < stop:
            if i + 9 > stop:
                self.stop_reason = 'truncated record header'
                return
            op, ln = head(buf, i)
            body0, body1 = i + 9, i + 9 + ln
            if body1 > stop:
                self.stop_reason = f'truncated record (opcode 0x{op:02x})'
                return
            if op == 0x05:  # message: channel id, sequence, log time, publish time, data
                cid, _, log_time = body(buf, body0)
                msgs.append((log_time, cid, buf[body0 + 22 : body1]))
            elif op in (0x0F, 0x02) and top:  # data end, footer
                self.good, self.stop_reason = body1, ''
                return
            else:
                self._record(buf, op, body0, body1, top)
            i = body1
            if top:
                self.good = i
        self.stop_reason = ''

    def _record(self, buf: bytes, op: int, body0: int, body1: int, top: bool) -> None:
        if op == 0x03:  # schema
            (sid,) = struct.unpack_from('<H', buf, body0)
            name, j = _mstr(buf, body0 + 2)
            _mstr(buf, j)  # encoding
            self.schemas[sid] = name
        elif op == 0x04:  # channel
            cid, sid = struct.unpack_from('<HH', buf, body0)
            topic, _ = _mstr(buf, body0 + 4)
            self.channels[cid] = (topic, self.schemas.get(sid, ''))
        elif op == 0x06 and top:  # chunk
            _s, _e, usize, crc = struct.unpack_from('<QQQI', buf, body0)
            comp, j = _mstr(buf, body0 + 28)
            (csize,) = struct.unpack_from('<Q', buf, j)
            raw = decompress(buf[j + 8 : j + 8 + csize], comp, usize, crc)
            self._parse(raw, 0, len(raw), False)


def _mcap_index(files: list[Path]) -> dict[str, Payloads] | None:
    """{topic: Payloads} of closed MCAP files, from the chunk indexes of their summaries
    and the chunks' message indexes: numpy over every message of a channel at once.
    None when a file has no summary or its indexes do not hold every message."""
    regions, found, base = [], [], 0
    for file in files:
        data = file.read_bytes()
        summary = make_reader(BytesIO(data)).get_summary()
        if summary is None or summary.statistics is None:
            return None
        n = 0
        for ci in summary.chunk_indexes:
            j = ci.chunk_start_offset + 9
            _s, _e, usize, crc = struct.unpack_from('<QQQI', data, j)
            comp, j = _mstr(data, j + 28)
            (csize,) = struct.unpack_from('<Q', data, j)
            for cid, o in ci.message_index_offsets.items():
                (ln,) = struct.unpack_from('<I', data, o + 11)
                idx = np.frombuffer(data, '<u8', ln // 8, o + 15).reshape(-1, 2).astype(np.int64)
                found.append((summary.channels[cid].topic, idx[:, 0], idx[:, 1] + base))
                n += len(idx)
            regions.append(decompress(data[j + 8 : j + 8 + csize], comp, usize, crc))
            base += usize
        if n != summary.statistics.message_count:
            return None
    buf = np.frombuffer(b''.join(regions), np.uint8)
    out = {}
    for topic in dict.fromkeys(topic for topic, _, _ in found):
        t = np.concatenate([t for k, t, _ in found if k == topic])
        at = np.concatenate([a for k, _, a in found if k == topic])
        order = np.lexsort((at, t))
        t, at = t[order], at[order]
        if not (buf[at] == 0x05).all():
            return None
        size = buf[at[:, None] + np.arange(1, 9)].view('<u8')[:, 0].astype(np.int64) - 22
        out[topic] = Payloads(t, buf, at + 31, size)
    return out


def _merged(pay: dict[str, Payloads], topics: dict):
    """(topic, msgtype, t, data) of every message of ``pay`` (one shared buffer) in
    (bag time, file position) order."""
    if not pay:
        return
    names, parts = list(pay), list(pay.values())
    which = np.concatenate([np.full(len(p), k) for k, p in enumerate(parts)])
    t, at = (np.concatenate([getattr(p, f) for p in parts]) for f in ('t', 'start'))
    end = at + np.concatenate([p.size for p in parts])
    buf = parts[0].buf
    for k, ti, a, b in zip(*(x[np.lexsort((at, t))].tolist() for x in (which, t, at, end))):
        yield names[k], topics[names[k]].msgtype, ti, buf[a:b].tobytes()


def _scan(file: Path) -> tuple[_McapScan, int]:
    """(the scan of an MCAP file, its size in bytes); BagError if it is not MCAP."""
    data = file.read_bytes()
    if not data.startswith(MCAP_MAGIC):
        raise BagError(f'{file} is not an MCAP file (bad magic); the bag is corrupt')
    return _McapScan(data), len(data)


def _bag_dir(path) -> Path:
    """The bag directory of ``path`` (a bag directory or its storage file)."""
    path = Path(path)
    return path if path.is_dir() else path.parent


def _mstr(buf, j):
    (n,) = struct.unpack_from('<I', buf, j)
    return bytes(buf[j + 4 : j + 4 + n]).decode(), j + 4 + n


def open_bag(path) -> BagReader:
    """Open a bag directory (or a .mcap/.db3 file); raises :class:`BagError`."""
    return BagReader(path)


def read_typed(path, topics=None) -> tuple[BagReader, dict]:
    """{topic: [(bag_time_ns, message), ...]} deserialized, and the reader."""
    out: dict = {}
    with open_bag(path) as rd:
        for topic, msgtype, t, data in rd.messages(topics):
            out.setdefault(topic, []).append((t, deserialize(data, msgtype)))
    return rd, out


def repair(src, dst) -> BagReader:
    """Copy a (possibly cut off) bag into a new, properly closed MCAP bag ``dst``."""
    with open_bag(src) as rd, BagWriter(dst) as w:
        for t in rd.topics.values():
            w.add_topic(t.name, t.msgtype, t.qos or None)
        for topic, _, t, data in rd.messages():
            w.write(topic, data, t_ns=t)
    if (_bag_dir(src) / RECV_FILE).is_file():
        shutil.copyfile(_bag_dir(src) / RECV_FILE, Path(dst) / RECV_FILE)
    return rd


def main(argv=None) -> int:
    """``python -m balancin_bringup.bagio info|repair BAG [DST]``."""
    import argparse

    p = argparse.ArgumentParser(
        prog='python -m balancin_bringup.bagio', description='inspect or repair a balancin bag'
    )
    p.add_argument('command', choices=('info', 'repair'))
    p.add_argument('bag')
    p.add_argument('dst', nargs='?', help='repair: output bag directory (new)')
    a = p.parse_args(argv)
    try:
        if a.command == 'info':
            with open_bag(a.bag) as rd:
                if rd.warning:
                    print('WARNING: ' + rd.warning)
                for t in sorted(rd.topics.values(), key=lambda t: t.name):
                    print(f'{t.name:45s} {t.msgtype:35s} {t.count:8d}')
        else:
            if not a.dst:
                p.error('repair needs DST')
            rd = repair(a.bag, a.dst)
            print(f'wrote {a.dst}' + (f' ({rd.warning})' if rd.warning else ''))
    except BagError as exc:
        print(f'error: {exc}', flush=True)
        return 1
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
