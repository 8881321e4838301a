"""CdrTemplate: the bytes it packs deserialise (with rclpy's own serializer) to
the same message, field for field.  CdrReader: what it reads from rclpy's bytes
equals the fields of rclpy's own deserialisation.  Bytes are not compared: the middleware
leaves its alignment padding uninitialised, so two serialisations of one
message may differ there.  Lengths are: a packed message ends where its CDR
content ends, as ``publish(msg)`` sends it, so rosbags' strict size check
accepts it (issue 25: serialize_message's JointState without effort was 4
bytes longer)."""

import math

import numpy as np
import pytest
from geometry_msgs.msg import Vector3Stamped
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu, JointState

from balancin_common.serialized import (
    STAMP,
    CdrReader,
    CdrTemplate,
    TemplateCache,
    cdr_length,
    expand,
    serialize,
)

IMU_FIELDS = (
    'header.stamp.sec',
    'header.stamp.nanosec',
    'orientation.x',
    'orientation.y',
    'orientation.z',
    'orientation.w',
    'orientation_covariance',
    'angular_velocity.x',
    'angular_velocity.y',
    'angular_velocity.z',
    'angular_velocity_covariance',
    'linear_acceleration.x',
    'linear_acceleration.y',
    'linear_acceleration.z',
    'linear_acceleration_covariance',
)


def _set_all(msg, paths, values):
    for p, v in zip(paths, values):
        obj = msg
        parts = p.split('.')
        for part in parts[:-1]:
            obj = getattr(obj, part)
        last = parts[-1]
        if last.endswith(']'):
            name, i = last[:-1].split('[')
            getattr(obj, name)[int(i)] = v
        else:
            setattr(obj, last, v)


def _values(paths, rng):
    out = []
    for p in paths:
        if p.endswith('.sec'):
            out.append(int(rng.integers(-(2**31), 2**31)))
        elif p.endswith('.nanosec'):
            out.append(int(rng.integers(0, 10**9)))
        else:
            out.append(float(rng.normal() * 10.0 ** rng.integers(-300, 300)))
    return out


@pytest.mark.parametrize('frame_id', ['', 'imu_link', 'x' * 13, 'ü' * 7, 'long' * 5000])
def test_imu_bytes_equal_serialized_message(frame_id):
    proto = Imu()
    proto.header.frame_id = frame_id
    tpl = CdrTemplate(proto, IMU_FIELDS)
    assert len(tpl.paths) == 2 + 4 + 9 + 3 + 9 + 3 + 9
    rng = np.random.default_rng(3)
    for _ in range(20):
        vals = _values(tpl.paths, rng)
        ref = Imu()
        ref.header.frame_id = frame_id
        _set_all(ref, tpl.paths, vals)
        data = tpl.pack(*vals)
        assert len(data) == len(serialize_message(ref))
        back = deserialize_message(data, Imu)
        assert back == ref
        assert back.header.frame_id == frame_id
        assert back.orientation_covariance[8] == vals[14]


def test_sequences_and_fixed_strings():
    proto = JointState()
    proto.name = ['seesaw_joint']
    proto.position, proto.velocity, proto.effort = [0.0], [0.0], [0.0]
    fields = ('header.stamp.sec', 'header.stamp.nanosec', 'position', 'velocity', 'effort')
    tpl = CdrTemplate(proto, fields)
    assert tpl.paths == expand(proto, fields)
    assert tpl.paths[2:] == ['position[0]', 'velocity[0]', 'effort[0]']
    data = tpl.pack(7, 8, 0.5, -math.inf, math.nan)
    back = deserialize_message(data, JointState)
    assert back.name == ['seesaw_joint'] and back.header.stamp.nanosec == 8
    assert back.position[0] == 0.5 and back.velocity[0] == -math.inf and math.isnan(back.effort[0])
    clock = CdrTemplate(Clock(), ('clock.sec', 'clock.nanosec'))
    assert deserialize_message(clock.pack(5, 6), Clock).clock.nanosec == 6


#: the JointState layouts of the graph (sim truth, sim reference, filter estimate)
#: and the corner cases: every sequence empty, a float64 sequence between two empty ones
JOINT_LAYOUTS = [
    ({'position': 1, 'velocity': 1, 'effort': 1}, ('position', 'velocity', 'effort')),
    ({'position': 1}, ('position',)),
    ({'position': 1, 'velocity': 1}, ('position', 'velocity')),
    ({}, ()),
    ({'velocity': 2}, ('velocity',)),
    ({'position': 3, 'effort': 2}, ('position', 'effort')),
]


def _joint_state(frame_id, names, sizes, value=0.0):
    msg = JointState()
    msg.header.frame_id = frame_id
    msg.name = list(names)
    for field, n in sizes.items():
        setattr(msg, field, [value] * n)
    return msg


@pytest.mark.parametrize('frame_id', ['', 'base', 'abc'])
@pytest.mark.parametrize('names', [(), ('seesaw_joint',), ('a', 'bc')])
@pytest.mark.parametrize(('sizes', 'fields'), JOINT_LAYOUTS)
def test_joint_state_ends_where_its_content_ends(frame_id, names, sizes, fields):
    """Empty float64 sequences: serialize_message's buffer may be longer than
    the content (rmw_fastrtps' size estimate aligns them); the template is not,
    and every reader takes it: rclpy, rosbags' strict deserialize_cdr, with the
    length rosbags' own serializer gives."""
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_JAZZY)
    proto = _joint_state(frame_id, names, sizes)
    tpl = CdrTemplate(proto, STAMP + fields)
    assert not tpl.fallback_reason
    vals = [3, 4] + [0.25 * (i + 1) for i in range(len(tpl.paths) - 2)]
    data = tpl.pack(*vals)
    ref = _joint_state(frame_id, names, sizes)
    _set_all(ref, tpl.paths, vals)
    assert deserialize_message(data, JointState) == ref
    assert len(data) == len(serialize(ref)) <= len(serialize_message(ref))
    with pytest.raises(RuntimeError):  # not a byte more than the content
        deserialize_message(data[:-1], JointState)
    back = ts.deserialize_cdr(data, 'sensor_msgs/msg/JointState')  # raises on spare bytes
    assert len(ts.serialize_cdr(back, 'sensor_msgs/msg/JointState')) == len(data)
    assert list(back.position) == list(ref.position)
    assert list(back.velocity) == list(ref.velocity)
    assert list(back.effort) == list(ref.effort)


def test_the_spare_bytes_of_serialize_message():
    """What issue 25 saw: the filter's estimate (no effort) was 84 bytes from
    serialize_message, 4 of them after the content; the reference (position
    only) 8.  cdr_length finds the 80 and 68 that publish(msg) sends."""
    for sizes, full, content in (
        ({'position': 1, 'velocity': 1}, 84, 80),
        ({'position': 1}, 76, 68),
    ):
        msg = _joint_state('', ['seesaw_joint'], sizes)
        raw = serialize_message(msg)
        assert len(raw) == full
        assert cdr_length(raw, JointState) == content == len(serialize(msg))
    imu = Imu()
    assert cdr_length(serialize_message(imu), Imu) == len(serialize_message(imu))


def test_fallback_is_cut_too():
    import struct

    # a joint name holding the first probe's bytes: offsets ambiguous -> serialise
    name = struct.pack('<i', 0x5A5A5A5A - 64).decode('ascii')
    proto = _joint_state('', [name], {'position': 1})
    tpl = CdrTemplate(proto, STAMP + ('position',))
    assert tpl.fallback_reason
    data = tpl.pack(5, 6, 1.5)
    assert len(data) == len(serialize(proto)) < len(serialize_message(proto))
    back = deserialize_message(data, JointState)
    assert back.header.stamp.sec == 5 and back.position[0] == 1.5 and back.name == [name]


@pytest.mark.ros
def test_template_bytes_are_what_publish_sends(ros, executor):
    """A raw subscription gets from publish(msg) exactly the template's bytes'
    length: the wire carries the content, without serialize_message's spare bytes."""
    from balancin_common.testing import spin_until

    node = ros.create_node('serialized_wire')
    executor.add_node(node)
    try:
        got = []
        sub = node.create_subscription(JointState, 'wire', got.append, 10, raw=True)
        pub = node.create_publisher(JointState, 'wire', 10)
        assert spin_until(executor, lambda: pub.get_subscription_count() > 0, 10.0)
        sent = []
        for sizes, fields in JOINT_LAYOUTS:
            proto = _joint_state('base', ['seesaw_joint'], sizes)
            tpl = CdrTemplate(proto, STAMP + fields)
            vals = [1, 2] + [0.5] * (len(tpl.paths) - 2)
            ref = _joint_state('base', ['seesaw_joint'], sizes)
            _set_all(ref, tpl.paths, vals)
            pub.publish(ref)  # typed: rmw_fastrtps serialises it for the wire
            sent.append(tpl.pack(*vals))
            assert spin_until(executor, lambda: len(got) == len(sent), 10.0)
            assert len(got[-1]) == len(sent[-1]), sizes
            assert deserialize_message(got[-1], JointState) == ref
        node.destroy_subscription(sub)
    finally:
        executor.remove_node(node)
        node.destroy_node()


def test_refuses_what_it_cannot_patch():
    proto = Vector3Stamped()
    with pytest.raises(TypeError, match='header.frame_id'):
        CdrTemplate(proto, ('header.frame_id',))
    assert CdrTemplate(proto, ('vector.y', 'vector.x')).fallback_reason  # out of order


def test_fallback_is_still_exact():
    import struct

    proto = Vector3Stamped()
    # a frame_id holding the first probe's bytes: offsets ambiguous -> serialise
    proto.header.frame_id = struct.pack('<i', 0x5A5A5A5A - 64).decode('ascii')
    tpl = CdrTemplate(proto, ('header.stamp.sec', 'header.stamp.nanosec', 'vector.x'))
    assert 'header.stamp.sec' in tpl.fallback_reason
    ref = Vector3Stamped()
    ref.header.frame_id = proto.header.frame_id
    ref.header.stamp.sec, ref.header.stamp.nanosec, ref.vector.x = 3, 4, 2.5
    assert deserialize_message(tpl.pack(3, 4, 2.5), Vector3Stamped) == ref


def test_cache_is_bounded():
    made = []
    cache = TemplateCache(lambda key: made.append(key) or key, size=2)
    for key in ('a', 'b', 'a', 'c', 'b', 'a'):
        cache.get(key)
    assert made == ['a', 'b', 'c', 'b', 'a']  # 'a' kept by its reuse, then evicted


READ_FIELDS = ('header.stamp.sec', 'header.stamp.nanosec') + IMU_FIELDS[7:]


@pytest.mark.parametrize('frame_id', ['', 'imu_link', 'x' * 13, 'ü' * 7, 'long' * 5000])
def test_reader_equals_rclpy_deserialisation(frame_id):
    reader = CdrReader(Imu, READ_FIELDS)
    assert len(reader.paths) == 2 + 3 + 9 + 3 + 9
    rng = np.random.default_rng(5)
    paths = expand(Imu(), IMU_FIELDS)
    for _ in range(20):
        msg = Imu()
        msg.header.frame_id = frame_id
        vals = _values(paths, rng)
        vals[10] = math.nan  # angular_velocity_covariance[0]
        vals[20] = -math.inf  # linear_acceleration.x
        _set_all(msg, paths, vals)
        data = serialize_message(msg)
        frame, got = reader.read(data)
        want = deserialize_message(data, Imu)
        assert frame == want.header.frame_id == frame_id
        expected = [vals[paths.index(p)] for p in reader.paths]
        assert len(got) == len(expected)
        for g, e in zip(got, expected):
            assert g == e or (math.isnan(g) and math.isnan(e)), (g, e)
    assert reader.cached_layouts  # the fast path was taken, not only the fallback


def test_reader_falls_back_and_refuses_garbage():
    reader = CdrReader(Imu, READ_FIELDS, size=2)
    msg = Imu()
    msg.header.frame_id = 'imu_link'
    msg.header.stamp.sec, msg.angular_velocity.x = 7, 0.25
    data = serialize_message(msg)
    # trailing bytes: the layout's size does not fit, rclpy reads it (and ignores them)
    frame, vals = reader.read(data + b'\x00\x00')
    assert frame == 'imu_link' and vals[0] == 7 and vals[2] == 0.25
    for bad in (b'', data[:4], data[:-5], b'\x00\x01\x00\x00' + b'\xff' * 400):
        with pytest.raises(RuntimeError):
            reader.read(bad)
    for n in range(1, 6):  # ever new frame_id lengths: at most ``size`` layouts kept
        msg.header.frame_id = 'f' * n
        assert reader.read(serialize_message(msg))[0] == 'f' * n
    assert reader.cached_layouts <= 2
