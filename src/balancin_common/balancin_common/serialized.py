"""Publish a fixed-layout message as CDR bytes with only its numbers rewritten.

``Publisher.publish(msg)`` converts the Python message to its C struct field by
field before the middleware serialises it; ``publish(data: bytes)`` sends bytes
as they are.  The graph's hot messages keep one layout per publisher (fixed
strings and sequence lengths; only stamps and numbers change), so
``CdrTemplate(prototype, fields)`` serialises ``prototype`` once with rclpy's own
serializer (the byte layout is the middleware's), finds each numeric field's
offset by serialising it with every field set to its own probe value (two probe
sets must agree), and ``pack(*values)`` writes the values at those offsets
(little-endian CDR).  When the offsets are ambiguous (a string containing a
probe's bytes) pack() sets the fields and serialises instead: slower, never wrong.
:class:`CdrReader` is the inverse, for raw subscriptions.

Every message is cut where its CDR content ends (:func:`serialize`), as
``publish(msg)`` sends it: ``serialize_message`` counts the 8-byte alignment of an
*empty* float64 sequence that Fast CDR never writes, and rosbags refuses such
messages (docs/interfaces.md, "Interface decisions").
"""

from __future__ import annotations

import functools
import struct
from typing import Sequence

from rclpy.serialization import deserialize_message, serialize_message

#: the stamp of a std_msgs/Header, the first patched fields of most messages
STAMP = ('header.stamp.sec', 'header.stamp.nanosec')
VECTOR3 = ('x', 'y', 'z')
#: struct code of the integer fields by name (ROS int32 sec, uint32 nanosec); else float64
_INT_CODES = {'sec': 'i', 'nanosec': 'I'}
_PROBES = (1.0000000000000002e-299, -3.0000000000000004e299)


def cdr_length(data: bytes, msg_type) -> int:
    """Where the CDR content of ``data`` (a serialised ``msg_type``) ends: the shortest
    prefix rclpy's deserialize_message accepts (Fast CDR fails on a buffer that stops
    before the last field), searched from the end since the spare bytes are few."""
    n = len(data)
    while n > 4:
        try:
            deserialize_message(data[: n - 1], msg_type)
        except Exception:  # noqa: BLE001 - rclpy's RMWError: the content needs byte n-1
            break
        n -= 1
    return n


def serialize(msg) -> bytes:
    """``serialize_message(msg)`` cut where its CDR content ends: the bytes a typed
    ``publish(msg)`` hands to Fast DDS, accepted by rclpy, rosbags and mcap-ros2-support."""
    data = serialize_message(msg)
    return data[: cdr_length(data, type(msg))]


def _resolve(msg, path: str):
    """(parent object, attribute or index) of a dotted path with optional [i]."""
    *parents, last = path.split('.')
    obj = functools.reduce(getattr, parents, msg)
    if last.endswith(']'):
        name, index = last[:-1].split('[')
        return getattr(obj, name), int(index)
    return obj, last


def _get(msg, path):
    parent, key = _resolve(msg, path)
    return parent[key] if isinstance(key, int) else getattr(parent, key)


def _set(msg, path, value):
    parent, key = _resolve(msg, path)
    if isinstance(key, int):
        parent[key] = value
    else:
        setattr(parent, key, value)


def fields_of(prefix: str, names=VECTOR3) -> tuple:
    """('prefix.x', 'prefix.y', 'prefix.z') and the like."""
    return tuple(f'{prefix}.{n}' for n in names)


def expand(prototype, fields: Sequence[str]) -> list:
    """Field paths with every array or sequence field (no index) expanded to
    its elements: 'orientation_covariance' -> 'orientation_covariance[0]' ..."""
    out = []
    for path in fields:
        value = _get(prototype, path)
        if isinstance(value, (str, bytes)):
            raise TypeError(f'{path}: strings are part of the fixed layout, not patchable')
        if isinstance(value, (int, float)):
            out.append(path)
        else:
            out.extend(f'{path}[{i}]' for i in range(len(value)))
    return out


def locate(prototype, paths: Sequence[str], base: bytes) -> list:
    """[(offset, struct code)] of every path in ``base`` (the serialised ``prototype``):
    each probe's bytes must occur exactly once, aligned to its size, and a second probe
    set must give the same offsets; ValueError otherwise."""
    if base[1] != 1:  # encapsulation: CDR_LE
        raise ValueError('only little-endian CDR is supported')
    original = [_get(prototype, p) for p in paths]
    codes = [_INT_CODES.get(p.rsplit('.', 1)[-1], 'd') for p in paths]
    for p, v, c in zip(paths, original, codes):
        if c == 'd' and not isinstance(v, float):
            raise TypeError(f'{p}: not a float64 or a stamp field')
    found = []
    for trial in (1, 2):
        probes = [
            (0x5A5A5A5A - 64 * trial - i) if c != 'd' else _PROBES[trial - 1] * (1 + i)
            for i, c in enumerate(codes)
        ]
        try:
            for p, v in zip(paths, probes):
                _set(prototype, p, v)
            data = serialize(prototype)
        finally:
            for p, v in zip(paths, original):
                _set(prototype, p, v)
        if len(data) != len(base):
            raise ValueError('the numeric fields change the layout')
        offsets = []
        for p, v, c in zip(paths, probes, codes):
            pattern = struct.pack('<' + c, v)
            off = data.find(pattern)
            if off < 0 or data.find(pattern, off + 1) >= 0 or (off - 4) % len(pattern):
                raise ValueError(f'{p}: its bytes were not found at one aligned place')
            offsets.append(off)
        found.append(offsets)
    if found[0] != found[1]:
        raise ValueError('the two probes disagree on the offsets')
    return list(zip(found[0], codes))


def group_runs(slots) -> list:
    """Runs of adjacent slots: [(offset, Struct, first index, end index)]."""
    if [o for o, _ in slots] != sorted(o for o, _ in slots):
        raise ValueError('fields must be listed in their serialised order')
    runs, start = [], 0
    for i in range(1, len(slots) + 1):
        if i < len(slots):
            off, code = slots[i]
            prev_off, prev_code = slots[i - 1]
            if off == prev_off + struct.calcsize(prev_code):
                continue
        fmt = '<' + ''.join(code for _, code in slots[start:i])
        runs.append((slots[start][0], struct.Struct(fmt), start, i))
        start = i
    return runs


class CdrTemplate:
    """CDR bytes of ``prototype`` with the numeric ``fields`` rewritten by pack()."""

    def __init__(self, prototype, fields: Sequence[str]):
        self.paths = expand(prototype, fields)
        self._proto = prototype  # probed in place and restored; kept for the fallback
        self._base = serialize(prototype)
        try:
            self._runs = group_runs(locate(prototype, self.paths, self._base))
        except ValueError as exc:
            self._runs = None  # serialise each message instead (always correct)
            self.fallback_reason = str(exc)
        else:
            self.fallback_reason = ''

    def pack(self, *values) -> bytes:
        """The serialised message with ``values`` (in ``paths`` order) written in."""
        if self._runs is None:
            for p, v in zip(self.paths, values):
                _set(self._proto, p, v)
            # numbers never move the content's end: cut where the prototype's ends
            return serialize_message(self._proto)[: len(self._base)]
        buf = bytearray(self._base)
        for off, st, a, b in self._runs:
            st.pack_into(buf, off, *values[a:b])
        return bytes(buf)


class TemplateCache:
    """Values made by ``make(key)`` (CdrTemplates by the input's frame_id, CdrReader
    layouts by its length), the ``size`` most recently used kept: ever new keys cost a
    rebuild each, never unbounded memory."""

    def __init__(self, make, size: int = 4):
        #: ``make(key)``, made once while ``key`` stays among the ``size`` most recent
        self.get = functools.lru_cache(maxsize=size)(make)

    def __len__(self) -> int:
        return self.get.cache_info().currsize


def _string_length_offset(msg_type) -> int:
    """Byte offset of header.frame_id's CDR length field in serialised ``msg_type``."""
    short, long_ = msg_type(), msg_type()
    short.header.frame_id, long_.header.frame_id = '', 'abc'
    a, b = serialize_message(short), serialize_message(long_)
    at = next(i for i, (x, y) in enumerate(zip(a, b)) if x != y)
    if (
        int.from_bytes(a[at : at + 4], 'little') != 1
        or int.from_bytes(b[at : at + 4], 'little') != 4
    ):
        raise ValueError(f'{msg_type.__name__}: header.frame_id length not found')
    return at


class CdrReader:
    """The numeric ``fields`` of serialised ``msg_type`` messages (a raw subscription),
    read in place: the inverse of :class:`CdrTemplate`, cheaper than rclpy building the
    Python message.  The only variable-length part must be ``header.frame_id``
    (sensor_msgs/Imu, geometry_msgs/Vector3Stamped): its length fixes every offset, so
    one layout per length is probed as in CdrTemplate and kept (the ``size`` most
    recent lengths).  What no layout fits (big-endian CDR, a missing terminator, a
    frame_id that is not UTF-8) goes through ``deserialize_message``: slower, never
    wrong.  Bytes that do not deserialise raise rclpy's RMWError (a RuntimeError)."""

    def __init__(self, msg_type, fields: Sequence[str], size: int = 4):
        self._type = msg_type
        self.paths = expand(msg_type(), fields)
        self._len_at = _string_length_offset(msg_type)
        self._layouts = TemplateCache(self._probe, size)  # frame_id CDR length -> layout

    @property
    def cached_layouts(self) -> int:
        """How many frame_id lengths have a cached layout (at most ``size``)."""
        return len(self._layouts)

    def _probe(self, n: int):
        """(message size, runs) for a frame_id of CDR length ``n`` (with its NUL), or None
        (this length always takes the slow path)."""
        proto = self._type()
        proto.header.frame_id = 'x' * (n - 1)
        base = serialize(proto)
        try:
            return len(base), group_runs(locate(proto, self.paths, base))
        except ValueError:
            return None

    def read(self, data: bytes) -> tuple:
        """(frame_id, values in ``paths`` order) of one serialised message."""
        at = self._len_at
        if len(data) >= at + 5 and data[1] == 1:
            n = int.from_bytes(data[at : at + 4], 'little')
            end = at + 3 + n  # index of the string's NUL
            lay = self._layouts.get(n) if 0 < n and end < len(data) and data[end] == 0 else None
            if lay is not None and lay[0] == len(data):
                try:
                    frame = data[at + 4 : end].decode()
                except UnicodeDecodeError:
                    pass
                else:
                    values = ()
                    for off, st, _, _ in lay[1]:
                        values += st.unpack_from(data, off)
                    return frame, values
        return self._deserialize(data)

    def _deserialize(self, data: bytes) -> tuple:
        msg = deserialize_message(data, self._type)
        return msg.header.frame_id, tuple(_get(msg, p) for p in self.paths)
