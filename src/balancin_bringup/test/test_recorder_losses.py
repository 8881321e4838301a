"""The recorder counts what it lost before the take, from the writers' sequence numbers.

A RecorderNode runs in this process over real DDS; the test calls its
``take_all`` itself instead of spinning it, so "the recorder fell behind" is
made exact: a reader history of ``DEPTH`` samples and more than that
published between two takes.  KEEP_LAST then evicts the oldest samples with no
DDS status at all, the loss only the sequence numbers show.
"""

from __future__ import annotations

import time

import pytest
from rclpy.duration import Duration
from rclpy.qos import ReliabilityPolicy
from rclpy.serialization import serialize_message
from sensor_msgs.msg import Imu

from balancin_bringup import bagio
from balancin_bringup.launcher import recorder_losses
from balancin_bringup.recorder import DIAG_NAME, RecorderNode, parse_args
from balancin_common.runtime import SENSOR_QOS
from balancin_common.testing import spin_until

pytestmark = pytest.mark.ros

DEPTH = 10
TOPIC = '/losstest/imu/data_raw'


def _imu(i):
    m = Imu()
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(i * 1_000_000, 1_000_000_000)
    return serialize_message(m)


def _matched(pub, rec, executor):
    """Spin until the recorder's scan found the topic and both sides matched."""

    def matched():
        rec.scan()  # the recorder is not spun here: scan by hand
        s = rec.streams.get(TOPIC)
        return s is not None and s.sub.get_publisher_count() and pub.get_subscription_count()

    assert spin_until(executor, matched, 10.0), 'recorder never matched the publisher'


def _publish(pub, first, n):
    for i in range(first, first + n):
        pub.publish(_imu(i))
    assert pub.wait_for_all_acked(Duration(seconds=5))


@pytest.fixture
def recorder(ros, executor, tmp_path):
    pub_node = ros.create_node('loss_test_pub')
    executor.add_node(pub_node)
    pub = pub_node.create_publisher(Imu, TOPIC, SENSOR_QOS)
    rec = RecorderNode(tmp_path / 'bag', topics=[TOPIC], depth=DEPTH, take_period=3600.0)
    _matched(pub, rec, executor)
    yield rec, pub
    rec.destroy_node()
    pub_node.destroy_node()


def test_history_overflow_is_counted_exactly(recorder, tmp_path):
    rec, pub = recorder
    _publish(pub, 0, 5)
    assert rec.take_all() == 5
    _publish(pub, 5, 50)  # 50 between two takes, the history keeps the last DEPTH
    assert rec.take_all() == DEPTH
    assert rec.losses() == {TOPIC: 50 - DEPTH}
    assert rec.max_batch == DEPTH  # the sign that the history was full at the take
    # the final report is in the bag, with the counts the launcher's table uses
    rec.final_report()
    rec.close()
    rd, data = bagio.read_typed(tmp_path / 'bag')
    assert rd.topics[TOPIC].count == 5 + DEPTH
    status = [st for _, arr in data['/diagnostics'] for st in arr.status if st.name == DIAG_NAME]
    values = {kv.key: kv.value for kv in status[-1].values}
    assert values[f'lost.{TOPIC}'] == str(50 - DEPTH)
    assert values[f'recorded.{TOPIC}'] == str(5 + DEPTH)
    assert values['max_batch'] == str(DEPTH)
    assert recorder_losses(data) == {TOPIC: 50 - DEPTH}
    # what survived is the newest DEPTH samples, with their header stamps as bag time
    times = [t for t, _ in data[TOPIC]]
    assert times[5:] == [i * 1_000_000 for i in range(55 - DEPTH, 55)]


def test_no_loss_counts_zero_and_receive_times_are_dds_reception(recorder, tmp_path):
    rec, pub = recorder
    t0 = time.time_ns()
    for k in range(3):
        _publish(pub, k * DEPTH, DEPTH)  # never more than the history between takes
        assert rec.take_all() == DEPTH
    t1 = time.time_ns()
    assert rec.losses() == {TOPIC: 0}
    rec.close()
    recv = bagio.open_bag(tmp_path / 'bag').recv_times()[TOPIC]
    assert len(recv) == 3 * DEPTH
    assert all(t0 <= r <= t1 for r in recv.values())


def test_a_second_writer_takes_the_topic_out_of_the_loss_count(recorder, ros, executor):
    rec, pub = recorder
    other = ros.create_node('loss_test_pub2')
    pub2 = other.create_publisher(Imu, TOPIC, SENSOR_QOS)
    try:
        assert spin_until(executor, lambda: rec.streams[TOPIC].sub.get_publisher_count() == 2, 10)
        _publish(pub, 0, 3)
        _publish(pub2, 100, 3)  # interleaved numbers 1, 2, 3 and 1, 2, 3: no loss to report
        rec.scan()
        rec.take_all()
        assert TOPIC not in rec.losses()
    finally:
        other.destroy_node()


@pytest.mark.parametrize('reliability', ['best_effort', 'reliable'])
def test_reader_qos_follows_the_option_and_diagnostics_stay_reliable(ros, tmp_path, reliability):
    rec = RecorderNode(
        tmp_path / 'bag', topics=[TOPIC, '/diagnostics'], reliability=reliability, depth=DEPTH
    )
    try:
        want = (
            ReliabilityPolicy.RELIABLE
            if reliability == 'reliable'
            else ReliabilityPolicy.BEST_EFFORT
        )
        # the known topic /diagnostics is subscribed at once; TOPIC once a scan finds it
        diag = rec.streams['/diagnostics'].sub.qos_profile
        assert diag.reliability == ReliabilityPolicy.RELIABLE and diag.depth == DEPTH
        node = ros.create_node('loss_test_qos')
        node.create_publisher(Imu, TOPIC, SENSOR_QOS)
        deadline = time.monotonic() + 10.0
        while TOPIC not in rec.streams and time.monotonic() < deadline:
            rec.scan()
            time.sleep(0.05)
        assert rec.streams[TOPIC].sub.qos_profile.reliability == want
        node.destroy_node()
    finally:
        rec.destroy_node()
    assert parse_args(['--output', 'x']).reliability == 'best_effort'  # real-time default


def test_readers_are_spread_over_participants_and_every_topic_is_recorded(ros, executor, tmp_path):
    """Each take node is a DDS participant of its own: /diagnostics has the first to
    itself, the other topics alternate over the rest, and what is published on each
    is recorded whole."""
    topics = [f'/losstest/p{i}/imu/data_raw' for i in range(3)]
    pub_node = ros.create_node('loss_test_multi')
    executor.add_node(pub_node)
    pubs = [pub_node.create_publisher(Imu, t, SENSOR_QOS) for t in topics]
    rec = RecorderNode(
        tmp_path / 'bag', topics=topics + ['/diagnostics'], participants=3, take_period=3600.0
    )
    try:
        assert len(rec.take_nodes) == 3 and len(rec.take_contexts) == 2
        assert len({n.context for n in rec.take_nodes}) == 3
        diag = rec.streams['/diagnostics'].sub
        assert [diag in n.subscriptions for n in rec.take_nodes] == [True, False, False]
        assert len(list(rec.take_nodes[0].subscriptions)) == 1  # no other topic on its socket

        def matched():
            rec.scan()
            return all(
                t in rec.streams and rec.streams[t].sub.get_publisher_count() for t in topics
            ) and all(p.get_subscription_count() for p in pubs)

        assert spin_until(executor, matched, 10.0), 'recorder never matched every publisher'
        # round robin over the other two, in the order the scans found the topics: 2 and 1
        owners = [
            n for t in topics for n in rec.take_nodes if rec.streams[t].sub in n.subscriptions
        ]
        assert len(owners) == 3
        assert sorted(owners.count(n) for n in rec.take_nodes[1:]) == [1, 2]
        for pub in pubs:
            _publish(pub, 0, DEPTH)
        assert rec.take_all() == 3 * DEPTH
        assert rec.losses() == dict.fromkeys(topics, 0)
    finally:
        rec.destroy_node()
        pub_node.destroy_node()
    assert all(not c.ok() for c in rec.take_contexts)  # their participants are gone


@pytest.mark.parametrize('bad', ['0', '17'])
def test_participants_out_of_range_is_refused_naming_the_option(bad, capsys):
    with pytest.raises(SystemExit):
        parse_args(['--output', 'x', '--participants', bad])
    assert '--participants must be in 1..16' in capsys.readouterr().err
