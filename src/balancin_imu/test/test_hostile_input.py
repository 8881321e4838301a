"""Hostile ground truth into the IMU node, property-based (hypothesis): never a crash,
never a non-finite imu/data_raw, and received = published + rejected-by-reason.

The node takes its input as bytes, so the examples are fed as the bytes rclpy
serialises, some of them cut short (not a sensor_msgs/Imu: ``malformed``)."""

import math

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from rclpy.serialization import serialize_message
from sensor_msgs.msg import Imu

from balancin_common.testing import Collector, spin_until
from balancin_imu.node import ImuNode

HOSTILE = [math.nan, math.inf, -math.inf, 1e308, -1e308, 0.0]
value = st.one_of(st.sampled_from(HOSTILE), st.floats(-50.0, 50.0))
stamp = st.one_of(st.just(None), st.sampled_from([0, 5, 2**31 * 10**9 - 1]))
frame = st.one_of(st.just('imu_link'), st.just(''), st.text(min_size=200, max_size=300))
#: None: the whole message; n: its first n bytes only
cut = st.one_of(st.none(), st.none(), st.integers(0, 200))


def _truth(t_ns, w, f, fr):
    m = Imu()
    m.header.frame_id = fr
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(int(t_ns), 1_000_000_000)
    m.orientation.w = 0.0  # a zero quaternion: the IMU node never uses it
    m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z = w
    m.linear_acceleration.x, m.linear_acceleration.y, m.linear_acceleration.z = f
    return m


@settings(
    max_examples=40,
    derandomize=True,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)
@given(
    msgs=st.lists(
        st.tuples(
            stamp, st.tuples(value, value, value), st.tuples(value, value, value), frame, cut
        ),
        min_size=3,
        max_size=30,
    )
)
def test_imu_node_counts_every_rejection_and_publishes_finite(ros, executor, msgs):
    node = ImuNode()
    probe = ros.create_node('hostile_imu_probe')
    out = Collector(probe, Imu, 'imu/data_raw')
    for n in (node, probe):
        executor.add_node(n)
    try:
        assert spin_until(executor, lambda: node.pub_imu.get_subscription_count() > 0, 10.0)
        t = 10**12
        for forced, w, f, fr, n in msgs:
            t += 10_000_000
            data = serialize_message(_truth(forced if forced is not None else t, w, f, fr))
            node.take(data if n is None else data[:n])
        assert not node.done.done(), 'a callback failed'
        assert node.received == len(msgs) == node.published + sum(node.rejected.values())
        assert node.rejected['malformed'] == sum(n is not None for *_, n in msgs)
        assert spin_until(executor, lambda: len(out) == node.published, 10.0)
        for m in out.msgs:
            vals = [
                m.angular_velocity.x,
                m.angular_velocity.y,
                m.angular_velocity.z,
                m.linear_acceleration.x,
                m.linear_acceleration.y,
                m.linear_acceleration.z,
            ]
            assert all(math.isfinite(v) for v in vals), vals
    finally:
        for n in (node, probe):
            executor.remove_node(n)
            n.destroy_node()
