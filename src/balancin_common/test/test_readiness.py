"""Start-up readiness: reports only after both sides matched; the simulator waits for them."""

import pytest
from sensor_msgs.msg import Imu

from balancin_common.readiness import (
    ReadyReporter,
    ReadyWaiter,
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
