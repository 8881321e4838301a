"""ParameterTable on a real rclpy node: a double parameter never changes its type.

``-p rate:=100`` at start-up and ``ros2 param set /node kp 20`` at run time give
integers; both are stored as doubles (what a stock rclpy node keeps), a read-only
double stays read-only, and a string for a double is still refused.
"""

import pytest
from rcl_interfaces.msg import ParameterType
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient

from balancin_common.params import ParameterTable, Spec
from balancin_common.testing import spin_until

pytestmark = pytest.mark.ros

SPECS = [
    Spec('kp', 8.0, 'gain', '1/s', 0.0, 100.0),
    Spec('rate', 100.0, 'rate', 'Hz', 0.0, 1e6, low_open=True, read_only=True),
    Spec('count', 3, 'a whole number', '', 0, 10),
]


def _node(ros, **overrides):
    node = ros.create_node(
        'params_node',
        parameter_overrides=[Parameter(k, value=v) for k, v in overrides.items()],
    )
    return node, ParameterTable(node, SPECS)


def test_integer_start_up_values_are_stored_as_doubles(ros):
    node, table = _node(ros, kp=20, rate=200)
    try:
        for name, value in (('kp', 20.0), ('rate', 200.0)):
            p = node.get_parameter(name)
            assert p.type_ == Parameter.Type.DOUBLE and p.value == value, name
            assert table[name] == value and isinstance(table[name], float)
        assert node.describe_parameter('rate').read_only
        assert not node.set_parameters([Parameter('rate', value=300.0)])[0].successful
        assert node.get_parameter('count').type_ == Parameter.Type.INTEGER
    finally:
        node.destroy_node()


def test_integer_set_over_the_service_keeps_the_double_type(ros, executor):
    node, table = _node(ros)
    client_node = ros.create_node('params_client')
    executor.add_node(node)
    executor.add_node(client_node)
    try:
        client = AsyncParameterClient(client_node, 'params_node')
        assert spin_until(executor, client.services_are_ready, 10.0)

        def call(fn, *args):
            fut = fn(*args)
            assert spin_until(executor, fut.done, 10.0)
            return fut.result()

        ok = call(client.set_parameters, [Parameter('kp', value=20)]).results[0]
        assert ok.successful, ok.reason
        got = call(client.get_parameters, ['kp']).values[0]
        assert (got.type, got.double_value) == (ParameterType.PARAMETER_DOUBLE, 20.0)
        assert table['kp'] == 20.0
        bad = call(client.set_parameters, [Parameter('kp', value='fast')]).results[0]
        assert not bad.successful and 'kp' in bad.reason
        assert node.get_parameter('kp').value == 20.0
    finally:
        executor.remove_node(node)
        executor.remove_node(client_node)
        node.destroy_node()
        client_node.destroy_node()
