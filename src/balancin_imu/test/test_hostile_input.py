"""Hostile ground truth into the IMU node, property-based (hypothesis): never a crash,
never a non-finite imu/data_raw, and received = published + rejected-by-reason; one
far-future, one far-past and one zero stamp in a valid stream leave its time line alone.

The node takes its input as bytes, so the examples are fed as the bytes rclpy
serialises, some of them cut short (not a sensor_msgs/Imu: ``malformed``)."""

import math

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from rclpy.parameter import Parameter
from rclpy.serialization import serialize_message
from sensor_msgs.msg import Imu

from balancin_common.testing import Collector, spin_until
from balancin_imu.node import MAX_HOLE, ImuNode, build_model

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


# ------------------------------------------------------------------ one stray of each kind
MAX_HOLE_NS = int(MAX_HOLE * 1e9)
T0 = 1000 * 10**9  # the valid stream starts at 1000 s, at 100 Hz
w3 = st.tuples(*[st.floats(-5.0, 5.0)] * 3)
f3 = st.tuples(st.floats(-1.0, 1.0), st.floats(-1.0, 1.0), st.floats(9.0, 10.5))


@st.composite
def stream_with_strays(draw):
    """A valid 100 Hz stream and one far-future, one far-past and one zero stamp, each
    inserted at any place after the first sample (no line to hold against before it)."""
    valid = [(T0 + k * 10**7, draw(w3), draw(f3)) for k in range(draw(st.integers(1, 25)))]
    places = sorted(draw(st.lists(st.integers(1, len(valid)), min_size=3, max_size=3)))
    kinds = draw(st.permutations(['future', 'past', 'zero']))
    fed, k = [], 0
    for place, kind in zip(places, kinds):
        fed += valid[k:place]
        k = place
        last = valid[place - 1][0]
        t = {
            'future': last + draw(st.integers(MAX_HOLE_NS + 1, 10**6 * 10**9)),
            'past': draw(st.integers(10**9, last - 1)),  # >= 1 s: no pair confirms a jump
            'zero': 0,
        }[kind]
        fed.append((t, draw(w3), draw(f3)))
    return valid, fed + valid[k:]


@settings(
    max_examples=30,
    derandomize=True,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)
@given(case=stream_with_strays())
def test_a_stray_stamp_is_held_counted_and_the_rest_taken(ros, executor, case):
    """Each stray is held and counted as ``stamp_jump``; every valid sample is published
    with its own stamp and the values the same seed gives on the valid samples alone."""
    valid, fed = case
    node = ImuNode(parameter_overrides=[Parameter('seed', value=7)])
    probe = ros.create_node('stray_imu_probe')
    out = Collector(probe, Imu, 'imu/data_raw')
    for n in (node, probe):
        executor.add_node(n)
    try:
        assert spin_until(executor, lambda: node.pub_imu.get_subscription_count() > 0, 10.0)
        for t, w, f in fed:
            node.take(serialize_message(_truth(t, w, f, 'imu_link')))
        assert not node.done.done(), 'a callback failed'
        c = node.counters()
        assert node.published == len(valid) and node.received == len(fed)
        assert {r: n for r, n in node.rejected.items() if n} == {'stamp_jump': 3}
        assert c['time_backwards'] == c['gap'] == c['input_missing'] == 0  # the line kept
        assert c['stamp_interval_mismatch'] == 0
        assert spin_until(executor, lambda: len(out) == len(valid), 10.0)
        model = build_model(node.params.values, node.overrides)  # the same seed, valid only
        for m, (t, w, f) in zip(out.msgs, valid):
            assert m.header.stamp.sec * 10**9 + m.header.stamp.nanosec == t
            g, a = model.step(w, f)
            got = [m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z]
            got += [m.linear_acceleration.x, m.linear_acceleration.y, m.linear_acceleration.z]
            assert got == [*g.tolist(), *a.tolist()] and all(map(math.isfinite, got))
    finally:
        for n in (node, probe):
            executor.remove_node(n)
            n.destroy_node()
