"""The simulator's start gate: it names what it waits for and refuses impossible waits."""

import pytest
from rclpy.parameter import Parameter

from balancin_common.params import ParameterError
from balancin_common.testing import spin_until
from balancin_sim.node import SimulatorNode


def test_simulator_names_the_nodes_it_still_waits_for(ros, executor, caplog):
    sim = SimulatorNode(
        parameter_overrides=[
            Parameter('wait_for_nodes', value='/nobody/balancin_kf'),
            Parameter('start_timeout', value=0.5),
            Parameter('duration', value=0.2),
            Parameter('real_time_factor', value=0.0),
        ]
    )
    assert sim.missing() == ['/nobody/balancin_kf to report ready']
    executor.add_node(sim)
    try:
        # the timeout starts it anyway (and says who was missing, in the log)
        assert spin_until(executor, lambda: sim.done.done(), 20.0)
        assert sim.published == 20
    finally:
        executor.remove_node(sim)
        sim.destroy_node()


def test_simulator_refuses_readers_of_a_topic_it_does_not_publish(ros):
    with pytest.raises(ParameterError, match="'wait_for_readers' names 'imu/data'"):
        SimulatorNode(parameter_overrides=[Parameter('wait_for_readers', value='imu/data:1')])
