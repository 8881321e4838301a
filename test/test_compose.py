"""balancin_launch --compose: the simulator and the IMU nodes in one process, the same graph.

The grouping and the container's command line are checked without ROS; the
composed graph is run for real (processes, DDS, the recorder) and must be
indistinguishable from the one-process-per-node graph to every reader: every
node reports, every topic starts with its first sample, nothing is lost, and a
stop signal leaves no process behind.
"""

import json
import os
import signal
import subprocess
import sys
import time

import pytest
from rosgraph_msgs.msg import Clock

from balancin_bringup import container
from balancin_bringup.launcher import build_graph, compose, parse_args
from balancin_common import graph
from balancin_common.testing import Collector, child_pids, process_alive, spin_until


def _launch(*args):
    return subprocess.Popen(
        [sys.executable, '-m', 'balancin_bringup.launcher', *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env=dict(os.environ),
    )


def _names(groups):
    return [[s.label for s in g] for g in groups]


def test_default_graph_puts_the_imu_node_beside_the_simulator(tmp_path):
    specs = build_graph(parse_args(['--record', str(tmp_path / 'bag')]))
    groups = compose(specs)
    assert _names(groups) == [
        ['/balancin_kf'],
        ['/balancin_course'],
        ['/balancin_cf'],
        ['/balancin_recorder'],
        ['/balancin_imu', '/balancin_sim'],
    ]
    # every node exactly once, and the simulator's process starts last
    assert sorted(s.label for g in groups for s in g) == sorted(s.label for s in specs)
    assert groups[-1][-1].name == graph.SIM_NODE


def test_every_chain_imu_joins_the_simulator_and_each_filter_keeps_its_process():
    args = ['--chain', 'gx1:3dm_gx1', '--chain', 'adis:adis16488', '--filters', 'kalman']
    groups = compose(build_graph(parse_args(args)))
    assert _names(groups) == [
        ['/gx1/balancin_kf'],
        ['/adis/balancin_kf'],
        ['/gx1/balancin_imu', '/adis/balancin_imu', '/balancin_sim'],
    ]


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


def test_compose_and_single_process_exclude_each_other():
    proc = _launch('--compose', '--single-process')
    out, _ = proc.communicate(timeout=30)
    assert proc.returncode == 2
    assert '--compose and --single-process exclude each other' in out


def test_a_bad_parameter_in_a_container_names_it(tmp_path):
    params = tmp_path / 'bad.yaml'
    params.write_text('/**/balancin_imu:\n  ros__parameters:\n    rate: -5.0\n')
    proc = _launch('--compose', '--nodes', 'sim,imu', '--params', str(params))
    out, _ = proc.communicate(timeout=60)
    assert proc.returncode != 0
    assert "invalid parameter: parameter 'rate' must be" in out, out[-2000:]


def test_composed_lockstep_run_records_everything_in_five_processes(tmp_path):
    """The sensor container, three filters and the recorder: five children, and a bag
    in which every topic has every sample from the first one on, as without --compose."""
    from rosbags.rosbag2 import Reader

    bag = tmp_path / 'bag'
    rate, duration = 200, 3
    proc = _launch(
        '--compose', '--lockstep', '--record', str(bag), '--rate', str(rate),
        '--duration', str(duration), '--real-time-factor', '0',
    )  # fmt: skip
    most = 0
    while proc.poll() is None:
        most = max(most, len(child_pids(proc.pid)))
        time.sleep(0.05)
    out, _ = proc.communicate(timeout=180)
    assert proc.returncode == 0, out[-3000:]
    assert most == 5, f'{most} child processes'
    n = rate * duration
    with Reader(bag) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        first = {}
        for c, t, _ in reader.messages():
            first.setdefault(c.topic, t)
    per_sample = [t for t in counts if t not in (graph.DIAGNOSTICS.name, graph.CLOCK.name)]
    assert len(per_sample) == 16, counts
    assert {t: counts[t] for t in per_sample} == {t: n for t in per_sample}
    assert {t: first[t] for t in per_sample} == {t: 1_000_000_000 // rate for t in per_sample}
    delivery = json.loads((bag / 'run.json').read_text())['delivery']
    assert delivery['shortfall'] == {} and delivery['not_final'] == []
    readers = delivery['readers']
    assert len(readers) == 4, readers  # the IMU node and the three filters
    assert all(r['received'] == r['sent'] == n for r in readers.values()), readers


def test_sigint_stops_a_composed_graph_within_five_seconds(ros, executor, tmp_path):
    bag = tmp_path / 'bag'
    probe = ros.create_node('compose_probe')
    clock = Collector(probe, Clock, graph.CLOCK.name)
    executor.add_node(probe)
    proc = _launch('--compose', '--real-time-factor', '1', '--record', str(bag))
    try:
        assert spin_until(executor, lambda: len(clock) >= 100, 60.0), 'the clock never started'
        kids = child_pids(proc.pid)
        assert len(kids) == 5, kids
        executor.remove_node(probe)
        probe.destroy_node()
        proc.send_signal(signal.SIGINT)
        t0 = time.monotonic()
        out, _ = proc.communicate(timeout=20)
        assert time.monotonic() - t0 < 5.0, out[-3000:]
        assert proc.returncode == 0, out[-3000:]
        assert not [k for k in kids if process_alive(k)], 'a child outlived the launcher'
    finally:
        if proc.poll() is None:
            proc.kill()
    assert (bag / 'metadata.yaml').is_file(), 'the bag was not closed'
