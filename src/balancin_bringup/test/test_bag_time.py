"""Bag time is the data's header stamp, whatever the node-clock topics do.

A wall-stamped /diagnostics published while the simulation still waits (its
clock at 0) must not become the time base; every stamped data message then
gets log time = header stamp, and /diagnostics the latest data stamp.  The MCAP
channels carry rosbag2's metadata (offered QoS and the RIHS01 type hash).
"""

import time

import pytest
from mcap.reader import make_reader

from balancin_bringup import bagio

WALL_NS = int(time.time() * 1e9)  # a 2026-ish wall stamp, as rclpy's clock gives


def _imu(ts, t_ns):
    T = ts.types
    stamp = T['builtin_interfaces/msg/Time'](sec=t_ns // 10**9, nanosec=t_ns % 10**9)
    header = T['std_msgs/msg/Header'](stamp=stamp, frame_id='imu_link')
    v = T['geometry_msgs/msg/Vector3'](x=0.0, y=0.0, z=9.8)
    q = T['geometry_msgs/msg/Quaternion'](x=0.0, y=0.0, z=0.0, w=1.0)
    import numpy as np

    z9 = np.zeros(9)
    msg = T['sensor_msgs/msg/Imu'](
        header=header,
        orientation=q,
        orientation_covariance=z9,
        angular_velocity=v,
        angular_velocity_covariance=z9,
        linear_acceleration=v,
        linear_acceleration_covariance=z9,
    )
    return bagio.serialize(msg, 'sensor_msgs/msg/Imu')


def _diag(ts, t_ns):
    T = ts.types
    stamp = T['builtin_interfaces/msg/Time'](sec=t_ns // 10**9, nanosec=t_ns % 10**9)
    header = T['std_msgs/msg/Header'](stamp=stamp, frame_id='')
    msg = T['diagnostic_msgs/msg/DiagnosticArray'](header=header, status=[])
    return bagio.serialize(msg, 'diagnostic_msgs/msg/DiagnosticArray')


@pytest.fixture(params=['write', 'write_batch'])
def bag(tmp_path, request):
    """The same bag through BagWriter.write or through write_batch (the recorder's path)."""
    ts = bagio.typestore()
    path = tmp_path / 'bag'
    w = bagio.BagWriter(path)
    w.add_topic('/diagnostics', 'diagnostic_msgs/msg/DiagnosticArray')
    w.add_topic('/imu/data_raw', 'sensor_msgs/msg/Imu')
    seq = []
    # the nodes report before the simulator's clock starts ...
    for k in range(3):
        seq.append(('/diagnostics', _diag(ts, WALL_NS + k * 10**9)))
    # ... then 2 s of simulated data at 100 Hz, with 1 Hz wall-stamped diagnostics
    stamps = [(k + 1) * 10_000_000 for k in range(200)]
    for k, t in enumerate(stamps):
        seq.append(('/imu/data_raw', _imu(ts, t)))
        if k % 100 == 99:
            seq.append(('/diagnostics', _diag(ts, WALL_NS + (4 + k // 100) * 10**9)))
    if request.param == 'write':
        for topic, data in seq:
            w.write(topic, data)
    else:  # consecutive messages of one topic in one batch, as the recorder takes them
        run = []
        for i, (topic, data) in enumerate(seq):
            run.append(data)
            if i + 1 == len(seq) or seq[i + 1][0] != topic:
                w.write_batch(topic, run)
                run = []
    w.close()
    return path, stamps


def test_log_time_is_the_header_stamp_of_every_data_message(bag):
    path, stamps = bag
    with bagio.open_bag(path) as rd:
        log = [(topic, t, data) for topic, _, t, data in rd.messages()]
    imu = [(t, bagio.cdr_stamp_ns(d)) for topic, t, d in log if topic == '/imu/data_raw']
    assert [t for t, _ in imu] == stamps
    assert all(t == h for t, h in imu)
    diag = [t for topic, t, _ in log if topic == '/diagnostics']
    # before the clock: simulated time 0; afterwards the latest data stamp
    assert diag == [0, 0, 0, stamps[99], stamps[199]]


def test_metadata_duration_is_the_simulated_span(bag):
    path, stamps = bag
    import yaml

    info = yaml.safe_load((path / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert info['starting_time']['nanoseconds_since_epoch'] == 0
    assert info['duration']['nanoseconds'] == stamps[-1]


def test_channels_carry_qos_and_the_type_hash(bag):
    path, _ = bag
    ts = bagio.typestore()
    with open(next(path.glob('*.mcap')), 'rb') as f:
        summary = make_reader(f).get_summary()
    channels = {c.topic: c for c in summary.channels.values()}
    for topic, msgtype in (
        ('/imu/data_raw', 'sensor_msgs/msg/Imu'),
        ('/diagnostics', 'diagnostic_msgs/msg/DiagnosticArray'),
    ):
        md = channels[topic].metadata
        assert md['topic_type_hash'] == ts.hash_rihs01(msgtype)
        assert md['topic_type_hash'].startswith('RIHS01_')
        assert 'reliability' in md['offered_qos_profiles']
