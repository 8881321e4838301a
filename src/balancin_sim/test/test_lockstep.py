"""Lockstep: the simulator never runs more than its window ahead of the slowest consumer."""

from diagnostic_msgs.msg import KeyValue
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

from balancin_common import graph
from balancin_common.lockstep import ACK_QOS
from balancin_common.testing import Collector, spin_until
from balancin_sim.node import SimulatorNode

WINDOW = 50


def _sim(consumer, timeout=60.0, duration=3.0):
    return SimulatorNode(
        parameter_overrides=[
            Parameter('duration', value=duration),
            Parameter('real_time_factor', value=0.0),
            Parameter('lockstep', value=True),
            Parameter('lockstep_window', value=WINDOW),
            Parameter('lockstep_timeout', value=timeout),
            Parameter('wait_for_nodes', value=consumer),
            Parameter('start_timeout', value=0.1),
            Parameter('start_delay', value=0.0),
        ]
    )


def test_a_slow_consumer_holds_the_simulator_within_its_window(ros, executor):
    consumer = ros.create_node('slow_consumer')
    name = consumer.get_fully_qualified_name()
    acks = consumer.create_publisher(KeyValue, graph.LOCKSTEP.name, ACK_QOS)
    truth = Collector(consumer, JointState, graph.GROUND_TRUTH.name)
    sim = _sim(name)
    for n in (consumer, sim):
        executor.add_node(n)
    try:
        taken = 0
        for _ in range(6):  # the consumer takes 40 samples at a time, slowly
            spin_until(executor, lambda: False, 0.3)
            assert sim.published <= taken + WINDOW, (sim.published, taken)
            taken += 40
            acks.publish(KeyValue(key=name, value=str(taken)))
        assert spin_until(executor, lambda: sim.published >= taken + WINDOW - 1, 5.0)
        assert sim.published <= taken + WINDOW
        assert not sim.done.done()  # 300 samples wanted: still waiting for the consumer
        acks.publish(KeyValue(key=name, value='300'))
        assert spin_until(executor, lambda: sim.done.done(), 10.0)
        assert sim.published == 300
        assert spin_until(executor, lambda: len(truth) == 300, 10.0)
    finally:
        for n in (consumer, sim):
            executor.remove_node(n)
            n.destroy_node()


def test_a_silent_consumer_is_dropped_after_the_timeout(ros, executor):
    sim = _sim('/nobody', timeout=1.0, duration=2.0)
    executor.add_node(sim)
    try:
        spin_until(executor, lambda: False, 0.5)
        assert sim.published == WINDOW  # held at the window while the consumer is silent
        assert spin_until(executor, lambda: sim.done.done(), 15.0)
        assert sim.published == 200 and sim.gate.dropped == ['/nobody']
    finally:
        executor.remove_node(sim)
        sim.destroy_node()
