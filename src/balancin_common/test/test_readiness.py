"""Start-up readiness: reports only after both sides matched; the simulator waits for them."""

import pytest
from rclpy.qos import DurabilityPolicy as D
from rclpy.qos import QoSProfile
from rclpy.qos import ReliabilityPolicy as R
from sensor_msgs.msg import Imu

from balancin_common.readiness import (
    ReadyReporter,
    ReadyWaiter,
    _matchable,
    format_readers,
    parse_readers,
)
from balancin_common.runtime import SENSOR_QOS, GraphNode
from balancin_common.testing import spin_until


def test_readers_text_round_trip_and_errors():
    pairs = [('imu/data_raw', 3), ('imu/gyro_bias_true', 1)]
    assert parse_readers(format_readers(pairs)) == pairs
    assert format_readers([('a', 0), ('b', 2)]) == 'b:2'
    assert parse_readers('') == []
    for bad in ('imu/data_raw', 'imu/data_raw:x', ':3', 'a:-1'):
        with pytest.raises(ValueError, match="'wait_for_readers'"):
            parse_readers(bad)


def test_only_readers_that_can_match_are_waited_for():
    def q(rel, dur):
        return QoSProfile(depth=10, reliability=rel, durability=dur)

    w = q(R.RELIABLE, D.VOLATILE)  # what our writers offer
    assert _matchable(w, q(R.RELIABLE, D.VOLATILE))
    assert _matchable(w, q(R.BEST_EFFORT, D.VOLATILE))
    assert not _matchable(w, q(R.RELIABLE, D.TRANSIENT_LOCAL))  # never matches: not awaited
    assert not _matchable(q(R.BEST_EFFORT, D.VOLATILE), q(R.RELIABLE, D.VOLATILE))


def test_every_known_reader_counts_beyond_the_wanted_number(ros, executor):
    """A reader from outside the graph must not stand in for one of the graph's: the
    writer side waits for every compatible reader the graph knows of."""
    node = GraphNode('ready_probe_known')
    out = node.create_publisher(Imu, 'ready_known/out', SENSOR_QOS)
    rep = ReadyReporter(node, [], [(out, 1)])
    other = ros.create_node('ready_known_readers')
    subs = [
        other.create_subscription(Imu, 'ready_known/out', lambda m: None, SENSOR_QOS)
        for _ in range(3)
    ]
    for n in (node, other):
        executor.add_node(n)
    try:
        assert spin_until(executor, lambda: rep.needed(out, 1) == 3, 10.0), rep.needed(out, 1)
        assert rep.needed(out, 5) == 5
        assert spin_until(executor, lambda: rep.ready, 10.0)
        assert out.get_subscription_count() == 3  # ready only once all three matched
        del subs
    finally:
        for n in (node, other):
            executor.remove_node(n)
            n.destroy_node()


def test_reporter_waits_for_its_publisher_and_its_readers(ros, executor):
    node = GraphNode('ready_probe')
    sub = node.create_subscription(Imu, 'ready_test/in', lambda m: None, SENSOR_QOS)
    out = node.create_publisher(Imu, 'ready_test/out', SENSOR_QOS)
    rep = ReadyReporter(node, [sub], [(out, 1)])
    waiter_node = ros.create_node('ready_waiter')
    waiter = ReadyWaiter(waiter_node, [node.get_fully_qualified_name()])
    for n in (node, waiter_node):
        executor.add_node(n)
    try:
        spin_until(executor, lambda: False, 0.5)
        assert not rep.ready and waiter.missing() == ['/ready_probe']
        assert rep.pending() == [
            '/ready_test/in: 0 of 1 publishers',
            '/ready_test/out: 0 of 1 subscribers',
        ]
        upstream = waiter_node.create_publisher(Imu, 'ready_test/in', SENSOR_QOS)
        spin_until(executor, lambda: False, 0.5)
        assert not rep.ready, 'ready with an output nobody reads'
        downstream = waiter_node.create_subscription(
            Imu, 'ready_test/out', lambda m: None, SENSOR_QOS
        )
        assert spin_until(executor, lambda: not waiter.missing(), 10.0)
        assert rep.ready and rep.pending() == []
        del upstream, downstream
    finally:
        for n in (node, waiter_node):
            executor.remove_node(n)
            n.destroy_node()
