"""Publish a fixed-layout message as CDR bytes with only its numbers rewritten.

``Publisher.publish(msg)`` converts the Python message to its C struct field by
field before the middleware serialises it; for a sensor_msgs/Imu that
conversion costs more than the DDS write itself (docs/performance.md).
``Publisher.publish(data: bytes)`` sends an already serialised message.  The
graph's hot messages keep one layout per publisher: the strings (frame_id,
joint names) and sequence lengths are fixed, only stamps and numbers change.

``CdrTemplate(prototype, fields)`` serialises ``prototype`` once with rclpy's
own serializer (so the byte layout is the middleware's, never ours).  It finds
where each numeric field lives by serialising the prototype with every field
set to its own probe value and finding each probe's bytes (twice, with two
probe sets).  ``pack(*values)`` copies the bytes and writes the values at those
offsets (little-endian CDR, as the prototype's encapsulation header says).  If
the offsets cannot be found unambiguously (a string that happens to contain a
probe's bytes), pack() falls back to setting the fields and serialising: slower,
never wrong.  The receiver gets the bytes ``publish(msg)``
would have sent for the same message: test_serialized.py deserialises them.
"""

from __future__ import annotations

import struct
from collections import OrderedDict
from typing import Sequence

from rclpy.serialization import serialize_message

#: the stamp of a std_msgs/Header, the first patched fields of most messages
STAMP = ('header.stamp.sec', 'header.stamp.nanosec')
VECTOR3 = ('x', 'y', 'z')
#: struct code of the integer fields by name (ROS int32 sec, uint32 nanosec); else float64
_INT_CODES = {'sec': 'i', 'nanosec': 'I'}
_PROBES = (1.0000000000000002e-299, -3.0000000000000004e299)


def _resolve(msg, path: str):
    """(parent object, attribute or index) of a dotted path with optional [i]."""
    obj = msg
    parts = path.split('.')
    for part in parts[:-1]:
        obj = getattr(obj, part)
    last = parts[-1]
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


class CdrTemplate:
    """CDR bytes of ``prototype`` with the numeric ``fields`` rewritten by pack()."""

    def __init__(self, prototype, fields: Sequence[str]):
        self.paths = expand(prototype, fields)
        self._proto = prototype  # probed in place and restored; kept for the fallback
        self._base = serialize_message(prototype)
        try:
            self._runs = self._group(self._locate(prototype))
        except ValueError as exc:
            self._runs = None  # serialise each message instead (always correct)
            self.fallback_reason = str(exc)
        else:
            self.fallback_reason = ''

    def _locate(self, prototype):
        """[(offset, struct code)] of every path: each field is set to its own
        probe value, the message serialised once, and every probe's bytes must be
        found exactly once, at an offset aligned to its size; a second set of
        probes must give the same offsets."""
        if self._base[1] != 1:  # encapsulation: CDR_LE
            raise ValueError('only little-endian CDR is supported')
        original = [_get(prototype, p) for p in self.paths]
        codes = [_INT_CODES.get(p.rsplit('.', 1)[-1], 'd') for p in self.paths]
        for p, v, c in zip(self.paths, original, codes):
            if c == 'd' and not isinstance(v, float):
                raise TypeError(f'{p}: not a float64 or a stamp field')
        found = []
        for trial in (1, 2):
            probes = [
                (0x5A5A5A5A - 64 * trial - i) if c != 'd' else _PROBES[trial - 1] * (1 + i)
                for i, c in enumerate(codes)
            ]
            try:
                for p, v in zip(self.paths, probes):
                    _set(prototype, p, v)
                data = serialize_message(prototype)
            finally:
                for p, v in zip(self.paths, original):
                    _set(prototype, p, v)
            if len(data) != len(self._base):
                raise ValueError('the numeric fields change the layout')
            offsets = []
            for p, v, c in zip(self.paths, probes, codes):
                pattern = struct.pack('<' + c, v)
                off = data.find(pattern)
                if off < 0 or data.find(pattern, off + 1) >= 0 or (off - 4) % len(pattern):
                    raise ValueError(f'{p}: its bytes were not found at one aligned place')
                offsets.append(off)
            found.append(offsets)
        if found[0] != found[1]:
            raise ValueError('the two probes disagree on the offsets')
        return list(zip(found[0], codes))

    @staticmethod
    def _group(slots):
        """Runs of adjacent slots: [(offset, Struct, first index, end index)]."""
        if [o for o, _ in slots] != sorted(o for o, _ in slots):
            raise ValueError('fields must be listed in their serialised order')
        runs = []
        start = 0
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

    def pack(self, *values) -> bytes:
        """The serialised message with ``values`` (in ``paths`` order) written in."""
        if self._runs is None:
            for p, v in zip(self.paths, values):
                _set(self._proto, p, v)
            return serialize_message(self._proto)
        buf = bytearray(self._base)
        for off, st, a, b in self._runs:
            st.pack_into(buf, off, *values[a:b])
        return bytes(buf)


class TemplateCache:
    """CdrTemplates keyed by a string (a frame_id copied from the input), at
    most ``size`` kept (least recently used dropped): hostile inputs with ever
    new frame_ids cost a rebuild each, never unbounded memory."""

    def __init__(self, make, size: int = 4):
        self._make, self._size = make, size
        self._cache: OrderedDict = OrderedDict()

    def get(self, key: str) -> CdrTemplate:
        tpl = self._cache.get(key)
        if tpl is None:
            tpl = self._cache[key] = self._make(key)
            if len(self._cache) > self._size:
                self._cache.popitem(last=False)
        else:
            self._cache.move_to_end(key)
        return tpl
