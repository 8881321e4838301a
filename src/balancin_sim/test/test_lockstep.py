"""Lockstep: the simulator never runs more than its window ahead of the slowest consumer."""

import time

from diagnostic_msgs.msg import DiagnosticArray, KeyValue
from rclpy.parameter import Parameter
from sensor_msgs.msg import Imu, JointState

from balancin_common import graph
from balancin_common.lockstep import ACK_QOS, LockstepAcker, LockstepGate
from balancin_common.readiness import ReadyReporter
from balancin_common.runtime import INPUT_QOS, GraphNode
from balancin_common.testing import Collector, spin_until
from balancin_imu.node import ImuNode
from balancin_sim.node import SimulatorNode

WINDOW = 50


def _sim(consumer, timeout=60.0, duration=3.0, start_timeout=0.1):
    return SimulatorNode(
        parameter_overrides=[
            Parameter('duration', value=duration),
            Parameter('real_time_factor', value=0.0),
            Parameter('lockstep', value=True),
            Parameter('lockstep_window', value=WINDOW),
            Parameter('lockstep_timeout', value=timeout),
            Parameter('wait_for_nodes', value=consumer),
            Parameter('start_timeout', value=start_timeout),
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


class ShortConsumer(GraphNode):
    """A real lockstep consumer that stops counting at ``stop_at`` samples (a node that
    lost or refused the rest): it acks through LockstepAcker, then falls silent."""

    def __init__(self, stop_at):
        super().__init__('short_consumer')
        self.stop_at, self.got = stop_at, 0
        self.sub = self.create_subscription(
            Imu, graph.GROUND_TRUTH_IMU.name, self.guarded(self._take), INPUT_QOS
        )
        self.ready = ReadyReporter(self, [self.sub])
        self.acker = LockstepAcker(self)

    def _take(self, _msg):
        self.got += 1
        self.acker.taken(min(self.got, self.stop_at))


def test_a_consumer_short_of_the_last_sample_is_named_and_left_behind(ros, executor):
    """The simulator publishes every sample, waits ``lockstep_timeout`` for the consumer
    that stopped at N - 30, names it (warning, gate, final /diagnostics) and finishes;
    the IMU node beside it took every sample and published one output each."""
    short = ShortConsumer(stop_at=170)
    imu = ImuNode(
        parameter_overrides=[
            Parameter('lockstep', value=True),
            Parameter('report_ready', value=True),
        ]
    )
    probe = ros.create_node('lockstep_probe')
    out = Collector(probe, Imu, graph.IMU_RAW.name)
    diag = Collector(probe, DiagnosticArray, graph.DIAGNOSTICS.name, 100)
    names = [n.get_fully_qualified_name() for n in (short, imu)]
    sim = _sim(','.join(names), timeout=1.0, duration=2.0, start_timeout=30.0)
    nodes = (short, imu, probe, sim)
    for n in nodes:
        executor.add_node(n)
    try:
        assert spin_until(executor, lambda: sim.done.done(), 60.0)
        assert sim.done.result() == 0 and sim.published == 200
        assert sim.gate.dropped == [names[0]]  # the IMU node was never left behind
        assert short.got == 200  # it was sent everything, and acked only 170
        assert spin_until(executor, lambda: len(out) == 200, 20.0)
        assert imu.received == imu.published == 200
        sim.final_report()
        final = lambda: [
            {kv.key: kv.value for kv in s.values}
            for a in diag.msgs
            for s in a.status
            if s.name.endswith('simulator')
        ]
        assert spin_until(executor, lambda: any('final' in kv for kv in final()), 10.0)
        assert final()[-1]['lockstep_dropped'] == names[0]
    finally:
        for n in nodes:
            executor.remove_node(n)
            n.destroy_node()


def test_a_consumer_that_is_caught_up_is_never_dropped_for_its_silence(ros, executor):
    """A consumer at the published count sends no acks while a slower one holds the gate;
    its silence counts only from when it falls short, so the next sample drops only the
    stalled one (issue 25 review: the caught-up one was dropped at once)."""
    node = GraphNode('gate_host')
    acks = node.create_publisher(KeyValue, graph.LOCKSTEP.name, ACK_QOS)
    gate = LockstepGate(node, ['/fast', '/slow'], window=5, timeout=2.0)
    executor.add_node(node)
    try:
        gate.start()
        acks.publish(KeyValue(key='/fast', value='10'))
        acks.publish(KeyValue(key='/slow', value='4'))
        assert spin_until(executor, lambda: gate.taken == {'/fast': 10, '/slow': 4}, 10.0)
        deadline = time.monotonic() + 1.6  # both silent; only /slow is short of 10
        while time.monotonic() < deadline:
            gate.slowest(10)
            spin_until(executor, lambda: False, 0.05)
        spin_until(executor, lambda: False, 0.6)  # both silent > 2 s since their acks
        gate.slowest(11)  # sample 11 published: /fast one short for 0.6 s only
        assert gate.dropped == ['/slow']
        assert list(gate.taken) == ['/fast']
    finally:
        executor.remove_node(node)
        node.destroy_node()


def test_lockstep_skip_leaves_a_viewer_out_of_the_gate(ros):
    sim = SimulatorNode(
        parameter_overrides=[
            Parameter('lockstep', value=True),
            Parameter('wait_for_nodes', value='/balancin_kf,/balancin_foxglove'),
            Parameter('lockstep_skip', value='/balancin_foxglove'),
        ]
    )
    try:
        assert list(sim.gate.taken) == ['/balancin_kf']
    finally:
        sim.destroy_node()
