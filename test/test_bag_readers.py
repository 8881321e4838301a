"""Every message of every bag the recorder writes decodes with each common reader.

Issue 25: rosbags refused every JointState without effort (the filters' estimates,
the simulator's reference), 4 or 8 bytes longer than their CDR content
(docs/interfaces.md, "Interface decisions").  Three bags are recorded: the default
graph with every filter kind, a two-chain run (--chain) and a balancin_play replay
of the first bag into a fresh recorder.  Each message is then read with

* rosbags (its rosbag2 Reader and the Jazzy typestore's strict ``deserialize_cdr``),
* mcap + mcap-ros2-support (``make_reader`` with CRC checks, ``DecoderFactory``),
* rclpy's ``deserialize_message``,

and the three must give the same values, field by field, floats bit for bit.  Every
message also ends where its CDR content ends (rosbags serialises it back to that
length), or is that padded with zeros to a multiple of 4 bytes, what Fast DDS delivers
from ``publish(msg)`` to a reader in another process.  Lockstep runs at
``--real-time-factor 0``: as fast as the slowest node, nothing lost, no timing assert.
"""

from __future__ import annotations

import array
import dataclasses
import os
import signal
import struct
import subprocess
import sys
import threading
import time
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rclpy.serialization import deserialize_message

from balancin_bringup import bagio

pytestmark = [pytest.mark.ros]

DURATION = '3'
FILTERS = 'bias_kalman,consider,kalman,complementary,mahony'
#: per bag, the JointState topics without effort (an empty last sequence): what rosbags refused
NO_EFFORT = {
    'graph': ['/balancin/reference', '/balancin/estimate']
    + [f'/{k}/balancin/estimate' for k in FILTERS.split(',')[1:]],
    'chains': ['/balancin/reference', '/a/balancin/estimate', '/b/balancin/estimate'],
}
NO_EFFORT['replay'] = NO_EFFORT['graph']


def _launch(bag: Path, *args) -> Path:
    out = subprocess.run(
        [
            sys.executable,
            '-m',
            'balancin_bringup.launcher',
            '--duration',
            DURATION,
            '--lockstep',
            '--real-time-factor',
            '0',
            *args,
            '--record',
            str(bag),
        ],
        env=dict(os.environ),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        timeout=120,
    )
    assert out.returncode == 0, out.stdout
    (bag / 'launcher.log').write_text(out.stdout)  # for the asserts below
    return bag


@pytest.fixture(scope='module')
def bags(ros, tmp_path_factory):
    pytest.importorskip('balancin_kf.node')
    pytest.importorskip('balancin_imu.node')
    top = tmp_path_factory.mktemp('readers')
    graph_bag = _launch(top / 'graph', '--filters', FILTERS)
    chain_bag = _launch(
        top / 'chains', '--chain', 'a:3dm_gx1', '--chain', 'b:adis16488', '--filters', 'bias_kalman'
    )
    return {'graph': graph_bag, 'chains': chain_bag, 'replay': _replay(graph_bag, top / 'replay')}


def _replay(src: Path, dst: Path) -> Path:
    """balancin_play of ``src`` (--fast: every reliable reader gets every message)
    recorded by a fresh recorder into ``dst``."""
    rec = subprocess.Popen(
        [sys.executable, '-u', '-m', 'balancin_bringup.recorder', '--output', str(dst)],
        env=dict(os.environ),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    lines: list[str] = []
    ready = threading.Event()

    def pump():
        for line in rec.stdout:
            lines.append(line)
            if 'recording to' in line:
                ready.set()
        ready.set()

    t = threading.Thread(target=pump, daemon=True)
    t.start()
    try:
        assert ready.wait(60) and rec.poll() is None, ''.join(lines)
        play = subprocess.run(
            [
                sys.executable,
                '-m',
                'balancin_bringup.player',
                str(src),
                '--fast',
                '--wait-for-subscribers',
                '20',
            ],
            env=dict(os.environ),
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            timeout=120,
        )
        assert play.returncode == 0, play.stdout
        (dst.parent / 'player.log').write_text(play.stdout)
        time.sleep(0.5)  # the recorder takes every 10 ms; acked samples are in its queues
    finally:
        if rec.poll() is None:
            rec.send_signal(signal.SIGINT)
        try:
            rec.wait(timeout=30)
        except subprocess.TimeoutExpired:
            rec.kill()
            rec.wait()
        t.join(timeout=5)
    assert rec.returncode == 0, ''.join(lines)
    (dst / 'launcher.log').write_text(''.join(lines))  # the recorder's output
    return dst


# ----------------------------------------------------------------------------- values
def canon(v):
    """A reader's decoded value in one comparable form: messages as tuples of
    (field, value), sequences and arrays as tuples, floats as their 8 bytes,
    bytes and booleans as ints.  rclpy messages, rosbags dataclasses and
    mcap-ros2-support's slotted objects name their fields alike."""
    if isinstance(v, str):
        return v
    if isinstance(v, (bytes, bytearray)):  # rclpy: a byte is bytes of length 1
        return v[0] if len(v) == 1 else tuple(v)
    if isinstance(v, (bool, np.bool_, int, np.integer)):
        return int(v)
    if isinstance(v, (float, np.floating)):
        return ('f64', struct.pack('<d', float(v)))
    if isinstance(v, (list, tuple, array.array, np.ndarray)):
        return tuple(canon(x) for x in v)
    if hasattr(v, 'get_fields_and_field_types'):  # rclpy
        names = list(v.get_fields_and_field_types())
    elif dataclasses.is_dataclass(v):  # rosbags (its dataclasses also hold the constants)
        names = [name for name, _ in bagio.typestore().fielddefs[v.__msgtype__][1]]
    elif hasattr(type(v), '__slots__'):  # mcap-ros2-support
        names = list(type(v).__slots__)
    else:
        raise TypeError(f'no canonical form for {type(v)}')
    return tuple((n, canon(getattr(v, n))) for n in names)


def _first_difference(a, b, path='') -> str:
    if type(a) is not type(b) or not isinstance(a, tuple) or len(a) != len(b):
        return f'{path or "message"}: {a!r} != {b!r}'
    for i, (x, y) in enumerate(zip(a, b)):
        if x != y:
            key = x[0] if isinstance(x, tuple) and len(x) == 2 and isinstance(x[0], str) else i
            return _first_difference(
                x[1] if key != i else x,
                y[1] if key != i else y,
                f'{path}.{key}' if key != i else f'{path}[{i}]',
            )
    return f'{path}: equal'


def read_with_mcap(bag: Path):
    """[(topic, msgtype, log time, raw bytes, value)] of the bag's MCAP file,
    decoded by mcap-ros2-support, CRCs checked; and the summary's counts."""
    (file,) = bag.glob('*.mcap')
    out = []
    with open(file, 'rb') as f:
        reader = make_reader(f, validate_crcs=True, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        for schema, channel, message, decoded in reader.iter_decoded_messages(log_time_order=False):
            out.append((channel.topic, schema.name, message.log_time, message.data, decoded))
    counts = {
        summary.channels[cid].topic: n
        for cid, n in summary.statistics.channel_message_counts.items()
    }
    return out, counts


def _ends_at_content(raw: bytes, n: int) -> bool:
    """``raw`` is the ``n`` bytes of its CDR content, or those padded with zeros
    to a multiple of 4 (what Fast DDS delivers to a reader in another process)."""
    return len(raw) == n or (len(raw) % 4 == 0 and 0 < len(raw) - n < 4 and not any(raw[n:]))


def read_with_rosbags(bag: Path):
    """Counter of (topic, bag time, value) decoded by rosbags' strict
    ``deserialize_cdr``, {topic: metadata count}, and the messages refused or
    longer than their CDR content (rosbags' serialisation of the value) padded
    to 4 bytes."""
    from rosbags.rosbag2 import Reader

    ts = bagio.typestore()
    got: Counter = Counter()
    bad: list = []
    with Reader(bag) as reader:
        meta = {c.topic: c.msgcount for c in reader.connections}
        for c, t, raw in reader.messages():
            try:
                msg = ts.deserialize_cdr(raw, c.msgtype)
            except Exception as exc:  # noqa: BLE001 - rosbags raises several types
                bad.append((c.topic, t, len(raw), str(exc)))
                continue
            n = len(ts.serialize_cdr(msg, c.msgtype))
            if not _ends_at_content(raw, n):
                bad.append((c.topic, t, len(raw), f'CDR content is {n} bytes'))
            got[(c.topic, t, canon(msg))] += 1
    return got, meta, bad


@pytest.mark.parametrize('name', ['graph', 'chains', 'replay'])
def test_every_reader_decodes_every_message_alike(bags, name):
    bag = bags[name]
    mcap_msgs, mcap_counts = read_with_mcap(bag)
    ros_msgs, meta, bad = read_with_rosbags(bag)
    assert not bad, f'{len(bad)} messages rosbags refuses, e.g. {bad[:3]}'

    # the three readers agree on what the bag holds
    per_topic = Counter(topic for topic, *_ in mcap_msgs)
    assert dict(per_topic) == mcap_counts == meta
    assert sum(ros_msgs.values()) == len(mcap_msgs)
    missing = [t for t in ('/diagnostics', '/clock', *NO_EFFORT[name]) if not per_topic[t]]
    log = bag / 'launcher.log'
    assert not missing, (missing, dict(per_topic), log.read_text()[-4000:] if log.exists() else '')

    classes = {}
    from_mcap: Counter = Counter()
    for topic, msgtype, t, raw, decoded in mcap_msgs:
        cls = classes.get(msgtype) or classes.setdefault(msgtype, bagio.message_class(msgtype))
        value = canon(decoded)
        by_rclpy = canon(deserialize_message(raw, cls))
        assert by_rclpy == value, (topic, t, _first_difference(by_rclpy, value))
        from_mcap[(topic, t, value)] += 1
    if from_mcap != ros_msgs:
        only_mcap = list((from_mcap - ros_msgs).elements())[:1]
        only_rosbags = list((ros_msgs - from_mcap).elements())[:1]
        detail = (
            _first_difference(only_mcap[0][2], only_rosbags[0][2])
            if only_mcap and only_rosbags
            else ''
        )
        raise AssertionError(
            f'rosbags and mcap-ros2-support disagree: {only_mcap[:1]} vs {only_rosbags[:1]} '
            f'{detail}'
        )

    # the values are the run's, not zeros: the estimates move, their effort is empty
    for topic in NO_EFFORT[name]:
        values = [dict(v) for (tp, _, v) in from_mcap if tp == topic]
        assert all(v['effort'] == () and len(v['position']) == 1 for v in values), topic
        if topic.endswith('estimate'):  # the reference is a slow square wave
            assert len({v['position'] for v in values}) > 10, topic
