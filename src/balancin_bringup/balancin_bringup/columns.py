"""A bag's topics as numpy columns: every numeric field of every message, no message objects.

CDR (XCDR1, what rosbag2 records) puts each field at an offset fixed by the type and
the string lengths and sequence counts before it, each primitive aligned to its size
after the 4-byte encapsulation header (an empty sequence's elements are not aligned,
as Fast CDR writes it).  :func:`layout` walks one message along its type (the rosbags
Jazzy store): the offset of every numeric field, and the bytes that fixed them (byte
order, lengths, counts).  Messages of one size with those bytes equal to the
prototype's share its structured dtype; the others get a prototype of their own (a
foreign frame_id, two joints).  A message no walk reads (big-endian CDR) is decoded by
rosbags and re-serialised little-endian: slower, never different.  Columns are named
by ROS path (``header.stamp.sec``, ``status[0].level``); numbers of an array or
sequence are one (N, n) column (``position``, read ``position[0]``); strings are not
columns.
"""

from __future__ import annotations

import struct
from types import SimpleNamespace

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view
from rosbags.interfaces import Nodetype

from balancin_bringup import bagio
from balancin_common.stamps import to_seconds

#: numpy codes of the ROS primitive types (little-endian)
PRIMITIVES = dict(
    bool='u1', byte='u1', char='u1', int8='i1', uint8='u1', int16='<i2', uint16='<u2',
    int32='<i4', uint32='<u4', int64='<i8', uint64='<u8', float32='<f4', float64='<f8',
)  # fmt: skip
#: prototypes tried per message size before each message gets its own walk
MAX_PROTOTYPES = 16
_U32 = struct.Struct('<I')


class LayoutError(ValueError):
    """A message the walk cannot read (truncated, big-endian, a type not in the store)."""


def _align(pos: int, size: int) -> int:
    return pos + (-(pos - 4) % size)


def _count(buf, pos: int, fixed: list) -> tuple[int, int]:
    """(uint32 at the 4-aligned ``pos``, position after it); its bytes go to ``fixed``."""
    pos = _align(pos, 4)
    if pos + 4 > len(buf):
        raise LayoutError('message ends inside a length field')
    fixed.extend(range(pos, pos + 4))
    return _U32.unpack_from(buf, pos)[0], pos + 4


def _walk(msgtype: str, buf, pos: int, prefix: str, fields: list, fixed: list) -> int:
    """Append (path, offset, numpy code, shape) of each numeric field of ``msgtype`` at
    ``pos`` of ``buf`` to ``fields`` (its length and count bytes to ``fixed``); returns
    where it ends."""
    try:
        defs = bagio.typestore().fielddefs[msgtype][1]
    except KeyError:
        raise LayoutError(f'type {msgtype} is not in the Jazzy store') from None
    for name, (kind, arg) in defs:
        path, n, shape = prefix + name, 1, ()
        if kind == Nodetype.SEQUENCE:
            n, pos = _count(buf, pos, fixed)
        elif kind == Nodetype.ARRAY:
            n = arg[1]
        if kind in (Nodetype.ARRAY, Nodetype.SEQUENCE):
            (kind, arg), shape = arg[0], (n,)
        code = PRIMITIVES.get(arg[0]) if kind == Nodetype.BASE else None
        if code is not None:
            size = int(code[-1])
            pos = _align(pos, size) if n else pos
            fields.append((path, pos, code, shape))
            pos += size * n
        elif kind == Nodetype.NAME:
            for i in range(n):
                pos = _walk(arg, buf, pos, f'{path}[{i}].' if shape else path + '.', fields, fixed)
        elif arg[0] == 'string':
            for _ in range(n):
                size, pos = _count(buf, pos, fixed)
                pos += size
        else:
            raise LayoutError(f'{path}: type {arg[0]} is not supported')
        if pos > len(buf):
            raise LayoutError(f'message ends inside {path}')
    return pos


def layout(msgtype: str, data) -> tuple[np.dtype, np.ndarray]:
    """(structured dtype over all ``len(data)`` bytes of the message: its numeric fields
    at their offsets, indices of the bytes that fix the layout) of one CDR message;
    LayoutError if the walk cannot read it (fewer than 8 spare bytes after it)."""
    if len(data) < 4 or data[1] != 1:
        raise LayoutError('not little-endian CDR')
    fields, fixed = [], [0, 1]
    end = _walk(msgtype, data, 4, '', fields, fixed)
    if len(data) - end >= 8:
        raise LayoutError(f'{len(data) - end} bytes after the CDR content')
    names, offsets, codes, shapes = zip(*fields) if fields else ((),) * 4
    formats = [(c, s) if s else c for c, s in zip(codes, shapes)]
    spec = dict(names=names, formats=formats, offsets=offsets, itemsize=len(data))
    return np.dtype(spec), np.array(fixed)


class Table:
    """One topic's messages in bag order: ``t`` bag times [ns] (int64) and ``rec``, a
    structured array of the numeric fields every message has (module docstring);
    ``table['position[0]']`` is an element of an array column."""

    def __init__(self, msgtype: str, t, rec):
        self.msgtype, self.t, self.rec = msgtype, np.asarray(t, np.int64), rec

    def __len__(self) -> int:
        return len(self.rec)

    def __getitem__(self, path: str) -> np.ndarray:
        names = self.rec.dtype.names or ()
        if path in names:
            return self.rec[path]
        base, _, index = path.rpartition('[')
        if base in names and index[:-1].isdigit() and len(self.rec.dtype[base].shape) == 1:
            return self.rec[base][:, int(index[:-1])]
        raise KeyError(f'{path} is not a numeric field of every {self.msgtype} message')

    def seconds(self, stamp: str = 'header.stamp') -> np.ndarray:
        """A stamp column in seconds, as stamps.to_seconds computes it (bit for bit)."""
        sec, nanosec = self[stamp + '.sec'], self[stamp + '.nanosec']
        return to_seconds(SimpleNamespace(sec=sec, nanosec=nanosec))


def _one(msgtype: str, data) -> np.ndarray:
    """The record of one message: walked, else decoded by rosbags and walked re-serialised."""
    try:
        dtype, _ = layout(msgtype, data)
    except LayoutError:
        data = bagio.serialize(bagio.deserialize(data, msgtype), msgtype)
        dtype, _ = layout(msgtype, data)
    return np.frombuffer(data, dtype)


def _same_size(msgtype: str, rows: np.ndarray, data) -> list:
    """[(row indices, records)] of messages of one size ``rows`` (N, size), ``data(i)``
    the bytes of row i: the first row left is the prototype of every row whose layout
    bytes equal its own."""
    out, left = [], np.arange(len(rows))
    for _ in range(MAX_PROTOTYPES):
        if not len(left):
            break
        first = rows[left[0]]
        try:
            dtype, fixed = layout(msgtype, first.tobytes())
        except LayoutError:
            out.append((left[:1], _one(msgtype, data(left[0]))))
            left = left[1:]
            continue
        same = (rows[left][:, fixed] == first[fixed]).all(axis=1)
        out.append((left[same], rows[left[same]].view(dtype)[:, 0]))
        left = left[~same]
    return out + [(np.array([i]), _one(msgtype, data(i))) for i in left]


def table(msgtype: str, pay: bagio.Payloads) -> Table:
    """The :class:`Table` of one topic's messages.  The columns: the fields of the first
    layout that every other layout has alike (a JointState with one joint and one with
    two share no ``position``)."""
    parts = []
    for size in np.unique(pay.size).tolist():
        at = np.flatnonzero(pay.size == size)
        rows = sliding_window_view(pay.buf, size)[pay.start[at]]  # (n, size) copy
        got = _same_size(msgtype, rows, lambda i, at=at: pay.data(at[i]))
        parts += [(at[i], rec) for i, rec in got]
    if len(parts) <= 1:
        return Table(msgtype, pay.t, parts[0][1] if parts else np.empty(0, []))
    first = parts[0][1].dtype
    shared = lambda n: all(r.dtype.fields.get(n, (None,))[0] == first[n] for _, r in parts)
    names = [n for n in first.names if shared(n)]
    rec = np.empty(len(pay), [(n, first[n]) for n in names])
    for at, r in parts:
        for n in names:
            rec[n][at] = r[n]
    return Table(msgtype, pay.t, rec)


def read(path, typed=(), topics=None) -> tuple[bagio.BagReader, dict]:
    """(reader, {topic: Table}) of a bag's topics with messages (all, or those in
    ``topics``); the topics ``typed`` and those of a type the walk cannot read are
    [(bag time [ns], rosbags message)] instead (bagio.read_typed's form); types not in
    the Jazzy store are left out.  Raises bagio.BagError, or rosbags' error on a
    message it cannot decode."""
    with bagio.open_bag(path) as rd:
        pays = rd.payloads(topics)
    out = {}
    for topic, pay in pays.items():
        msgtype = rd.topics[topic].msgtype
        if msgtype not in bagio.typestore().fielddefs:
            continue
        try:
            if topic in typed:
                raise LayoutError('typed')
            out[topic] = table(msgtype, pay)
        except LayoutError:
            msgs = (bagio.deserialize(pay.data(i), msgtype) for i in range(len(pay)))
            out[topic] = list(zip(pay.t.tolist(), msgs))
    return rd, out
