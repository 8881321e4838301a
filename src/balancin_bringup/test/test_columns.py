"""columns.read against full decoding: every numeric field of every message of every
topic equals what rosbags (bagio.deserialize) and rclpy (deserialize_message) decode,
bit for bit, in the same order.

Bags: the default graph with every filter kind and a two-chain run (``--chain``), both
recorded by balancin_launch (lockstep, 3 s, nothing lost, no timing assert); and a copy
of the first with foreign topics written beside it: a vendor sensor_msgs/Imu whose
frame_id changes length from message to message (including '' and non-ASCII), some
of its messages in big-endian CDR (the rosbags fallback), and a JointState whose
joint count changes (layouts sharing only some columns).  The copy is also read as
sqlite3 and as an MCAP cut off mid-chunk (the scanned, unindexed paths).
"""

from __future__ import annotations

import array
import dataclasses
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import Imu, JointState

from balancin_bringup import bagio, columns
from balancin_common.serialized import serialize
from balancin_common.stamps import header_seconds

pytestmark = [pytest.mark.ros]

FILTERS = 'bias_kalman,consider,kalman,complementary,mahony'
VENDOR_IMU, VENDOR_JOINTS = '/vendor/imu', '/vendor/joints'
FRAMES = ('', 'a', 'imu_link', 'vendor_imu_frame_with_a_long_name', 'bâti')
#: types with one layout per frame_id: every numeric field must be a column
FIXED = {'sensor_msgs/msg/Imu', 'geometry_msgs/msg/Vector3Stamped', 'rosgraph_msgs/msg/Clock'}


def _launch(bag: Path, *args) -> Path:
    cmd = [sys.executable, '-m', 'balancin_bringup.launcher', '--duration', '3', '--lockstep']
    cmd += ['--real-time-factor', '0', *args, '--record', str(bag)]
    out = subprocess.run(cmd, env=dict(os.environ), capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    return bag


def _vendor_imu(i: int) -> bytes:
    m = Imu()
    m.header.frame_id = FRAMES[i % len(FRAMES)]
    m.header.stamp.sec, m.header.stamp.nanosec = i // 100, (i % 100) * 10_000_000
    m.orientation.x, m.orientation.w = np.sin(i * 1e-3), np.cos(i * 1e-3)
    m.orientation_covariance = [float(k + i) for k in range(9)]
    m.angular_velocity.x, m.linear_acceleration.z = -0.5 * i, 9.81 + i * 1e-6
    m.linear_acceleration_covariance[0] = -1.0
    data = serialize(m)
    if i % 7 == 3:  # big-endian CDR: rosbags decodes it, the walk does not
        ts = bagio.typestore()
        data = bytes(
            ts.serialize_cdr(
                bagio.deserialize(data, 'sensor_msgs/msg/Imu'),
                'sensor_msgs/msg/Imu',
                little_endian=False,
            )
        )
    return data


def _vendor_joints(i: int) -> bytes:
    n = 1 + i % 2
    m = JointState(name=['j' * (1 + i % 3)] * n, position=[0.1 * i] * n, velocity=[-1.0 * i])
    m.header.stamp.sec = i
    return serialize(m)


@pytest.fixture(scope='module')
def bags(ros, tmp_path_factory):
    pytest.importorskip('balancin_kf.node')
    top = tmp_path_factory.mktemp('columns')
    graph_bag = _launch(top / 'graph', '--filters', FILTERS)
    chains = _launch(top / 'chains', '--chain', 'a:3dm_gx1', '--chain', 'b:adis16488')
    foreign = {'mcap': top / 'foreign', 'sqlite3': top / 'foreign_db3'}
    src = bagio.open_bag(graph_bag)
    for storage, path in foreign.items():
        with bagio.BagWriter(path, storage) as w:
            for t in src.topics.values():
                w.add_topic(t.name, t.msgtype, t.qos or None)
            w.add_topic(VENDOR_IMU, 'sensor_msgs/msg/Imu')
            w.add_topic(VENDOR_JOINTS, 'sensor_msgs/msg/JointState')
            for k, (topic, _, t, data) in enumerate(src.messages()):
                w.write(topic, data, t_ns=t)
                if k % 10 == 0 and k < 3000:  # interleaved, in chunks closed every 500
                    w.write(VENDOR_IMU, _vendor_imu(k // 10))
                    w.write(VENDOR_JOINTS, _vendor_joints(k // 10))
                if k % 500 == 0:
                    w.flush()
    cut = top / 'cut'
    cut.mkdir()
    data = next(foreign['mcap'].glob('*.mcap')).read_bytes()
    (cut / 'cut.mcap').write_bytes(data[: len(data) * 2 // 3])  # no summary, a chunk cut
    return {'graph': graph_bag, 'chains': chains, 'foreign': foreign['mcap']} | {
        'sqlite3': foreign['sqlite3'],
        'cut': cut,
    }


def leaves(v, prefix: str = '') -> dict:
    """{column name: value} of every numeric field of a rosbags or rclpy message, named
    as columns.py names them (numbers of an array or sequence as one array)."""
    if hasattr(v, 'get_fields_and_field_types'):
        names = list(v.get_fields_and_field_types())
    else:
        names = [f.name for f in dataclasses.fields(v)]
    out = {}
    for name in names:
        x, path = getattr(v, name), prefix + name
        if isinstance(x, str):
            continue
        if isinstance(x, (list, tuple)) and len(x) and not isinstance(x[0], (int, float, str)):
            for i, item in enumerate(x):
                out |= leaves(item, f'{path}[{i}].')
        elif isinstance(x, (list, tuple, array.array, np.ndarray)):
            if len(x) == 0 or not isinstance(x[0], str):
                out[path] = np.asarray(x)
        elif isinstance(x, (bool, int, float, bytes)):
            out[path] = np.asarray(x[0] if isinstance(x, bytes) else x)
        else:
            out |= leaves(x, path + '.')
    return out


def _equal(column: np.ndarray, value) -> bool:
    """Same numbers, bit for bit (NaN payloads included), in the column's type."""
    value = np.asarray(value).astype(column.dtype)
    return column.shape == value.shape and column.tobytes() == value.tobytes()


def _check_topic(topic: str, table, msgs: list) -> int:
    """Assert every column of ``table`` equals both decodings of every message; the
    number of values compared."""
    cls = bagio.message_class(table.msgtype)
    assert len(table) == len(msgs), topic
    assert table.t.tolist() == [t for t, _ in msgs], topic
    names = table.rec.dtype.names
    if 'header.stamp.sec' in names:  # the report's stamps: header_seconds, bit for bit
        want = [header_seconds(bagio.deserialize(d, table.msgtype)) for _, d in msgs]
        assert table.seconds().tobytes() == np.array(want).tobytes(), topic
    n = 0
    for i, (_, data) in enumerate(msgs):
        mine = {name: table.rec[name][i] for name in names}
        for who, value in (
            ('rosbags', bagio.deserialize(data, table.msgtype)),
            ('rclpy', deserialize_message(data, cls)),
        ):
            ref = leaves(value)
            if table.msgtype in FIXED:
                assert set(ref) == set(names), (topic, who, set(ref) ^ set(names))
            for name in names:
                assert _equal(mine[name], ref[name]), (topic, i, name, who, mine[name], ref[name])
                n += 1
    return n


def _raw(path) -> dict:
    """{topic: [(bag time, bytes)]} as BagReader.messages yields them."""
    out: dict = {}
    for topic, _, t, data in bagio.open_bag(path).messages():
        out.setdefault(topic, []).append((t, data))
    return out


@pytest.mark.parametrize('name', ['graph', 'chains', 'foreign', 'sqlite3', 'cut'])
def test_every_column_equals_full_decoding(bags, name):
    rd, data = columns.read(bags[name])
    raw = _raw(bags[name])
    assert set(data) == set(raw) == {t for t, i in rd.topics.items() if i.count}
    compared = sum(_check_topic(t, data[t], raw[t]) for t in sorted(data))
    assert compared > 10 * sum(len(v) for v in raw.values())
    if name == 'chains':
        assert {'/a/imu/data_raw', '/b/imu/data_raw', '/a/imu/data'} <= set(data)
    if name in ('foreign', 'sqlite3', 'cut'):
        imu = data[VENDOR_IMU]
        assert len(imu) == (300 if name != 'cut' else len(raw[VENDOR_IMU])) > 50
        assert len(imu.rec.dtype.names) == 15  # every field (arrays whole), whatever the frame
        assert sum(d[1] == 0 for _, d in raw[VENDOR_IMU]) > 5  # big-endian ones decoded too
        joints = data[VENDOR_JOINTS].rec.dtype.names
        assert 'velocity' in joints and 'position' not in joints  # 1 or 2 positions


def test_diagnostics_read_as_messages_and_as_columns(bags):
    rd, typed = columns.read(bags['graph'], typed=('/diagnostics',))
    msgs = _raw(bags['graph'])['/diagnostics']
    assert [t for t, _ in typed['/diagnostics']] == [t for t, _ in msgs]
    assert [m.status for _, m in typed['/diagnostics']] == [
        bagio.deserialize(d, 'diagnostic_msgs/msg/DiagnosticArray').status for _, d in msgs
    ]
    _, data = columns.read(bags['graph'], topics=['/diagnostics'])
    assert set(data) == {'/diagnostics'}
    assert 'header.stamp.sec' in data['/diagnostics'].rec.dtype.names


def test_messages_come_in_rosbags_order(bags):
    from rosbags.rosbag2 import Reader

    for name in ('graph', 'foreign'):
        with Reader(bags[name]) as reader:
            want = [(c.topic, t, bytes(d)) for c, t, d in reader.messages()]
        got = [(topic, t, d) for topic, _, t, d in bagio.open_bag(bags[name]).messages()]
        assert got == want, name


def test_a_message_no_decoder_reads_is_an_error(tmp_path):
    with bagio.BagWriter(tmp_path / 'bad') as w:
        w.add_topic(VENDOR_IMU, 'sensor_msgs/msg/Imu')
        w.write(VENDOR_IMU, _vendor_imu(1), t_ns=1)
        w.write(VENDOR_IMU, _vendor_imu(2)[:40], t_ns=2)  # cut inside the covariance
    with pytest.raises(Exception):
        columns.read(tmp_path / 'bad')
    shutil.rmtree(tmp_path / 'bad')
