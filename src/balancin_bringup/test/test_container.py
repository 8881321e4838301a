"""balancin_bringup.container's command line, both ways (no node is started)."""

import pytest

from balancin_bringup import container


def test_container_command_line_round_trips():
    members = [
        container.Member('balancin_sim.node', 'SimulatorNode', ('--ros-args', '-p', 'seed:=3')),
        container.Member('balancin_imu.node', 'ImuNode', ('--ros-args', '-r', '__ns:=/a')),
    ]
    argv = container.command(members, '/tmp/p.yaml', 2.5)
    assert container.parse(argv) == (members, '/tmp/p.yaml', 2.5)
    assert container.parse(container.command(members[:1], None, 0.0)) == (members[:1], None, 0.0)


@pytest.mark.parametrize(
    'argv,needle',
    [
        (['--drain', '1'], 'at least one --node'),
        (['--node', 'balancin_sim.node'], '--node needs MODULE:CLASS'),
        (['--drain', '-1', '--node', 'a:B'], '--drain must be >= 0 s, got -1.0'),
    ],
)
def test_container_refuses_a_malformed_command_line(argv, needle, capsys):
    with pytest.raises(SystemExit) as exc:
        container.parse(argv)
    assert exc.value.code == 2
    assert needle in capsys.readouterr().err
