"""No subscription of the graph arms a MESSAGE_LOST event handler.

With rmw_fastrtps 8.4 (Jazzy) such a handler can deadlock its reader for good at
the first SAMPLE_LOST under load: taking the event locks the rmw event mutex and
then the DataReader's, while Fast DDS reports the lost sample under the
DataReader's mutex and then locks the event mutex (docs/dds-and-executors.md, "A
deadlock on SAMPLE_LOST").  The nodes count lost input from stamp gaps instead.
"""

import pytest
from rclpy.event_handler import QoSSubscriptionEventType

from balancin_bringup.recorder import RecorderNode
from balancin_imu.node import ImuNode
from balancin_kf.node import KalmanFilterNode
from balancin_sim.node import SimulatorNode

MESSAGE_LOST = QoSSubscriptionEventType.RCL_SUBSCRIPTION_MESSAGE_LOST

NODES = {
    'simulator': lambda tmp_path: SimulatorNode(),
    'imu': lambda tmp_path: ImuNode(),
    'filter': lambda tmp_path: KalmanFilterNode(),
    'recorder': lambda tmp_path: RecorderNode(tmp_path / 'bag'),
}


def _handlers(node) -> list:
    """(topic, event type) of every event handler of the node's subscriptions, the
    recorder's hidden take nodes included."""
    nodes = [node, *getattr(node, 'take_nodes', [])]
    return [
        (sub.topic_name, h.event_type) for n in nodes for sub in n.subscriptions
        for h in sub.event_handlers
    ]  # fmt: skip


@pytest.mark.parametrize('kind', sorted(NODES))
def test_no_subscription_arms_message_lost(ros, tmp_path, kind):
    node = NODES[kind](tmp_path)
    try:
        handlers = _handlers(node)
        # rclpy's default handlers (incompatible QoS and type) are there: the check
        # does see the handlers it looks through
        assert handlers, f'{kind}: no event handler found at all'
        assert [t for t, e in handlers if e == MESSAGE_LOST] == []
    finally:
        node.destroy_node()  # the recorder's closes its bag and take nodes too
