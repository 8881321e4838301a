"""Ctrl-C pressed again and again while a node stops: every node kind ends the same way.

Each node kind runs as its own process (simulator, IMU node, filter, recorder,
player), as the launcher starts it.  Once it is spinning (its first message seen
by a probe), it gets a SIGINT, and more every 50 ms while it lives: they land in
its spin's stop, its final report, its ``close_outputs`` and its DDS teardown.
Every kind must exit as after one SIGINT (0, or ``ENDED_BY_DEADLINE`` when the DDS
teardown was cut short) with no KeyboardInterrupt and no traceback.  The shared
path, a SIGINT exactly during a final report, is src/balancin_common/test/
test_second_sigint.py.
"""

import os
import signal
import subprocess
import sys
import time

import pytest
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.serialization import serialize_message
from sensor_msgs.msg import Imu

from balancin_bringup import bagio
from balancin_common import graph, process_exit
from balancin_common.testing import Collector, kill_group, spin_until

pytestmark = pytest.mark.ros

KINDS = {
    'sim': (['-m', 'balancin_sim.node'], graph.DIAGNOSTICS.name),
    'imu': (['-m', 'balancin_imu.node'], graph.DIAGNOSTICS.name),
    'kf': (['-m', 'balancin_kf.node'], graph.DIAGNOSTICS.name),
    'recorder': (['-m', 'balancin_bringup.recorder', '--output', '{tmp}/bag'], None),
    'player': (['-m', 'balancin_bringup.player', '{tmp}/in', '--loop'], '/imu/data_raw'),
}


def _bag(path):
    """A 1 s bag of /imu/data_raw for the player."""
    w = bagio.BagWriter(path)
    w.add_topic('/imu/data_raw', graph.IMU_RAW.type_name, [bagio.offered_qos()])
    for i in range(100):
        m = Imu()
        m.header.stamp.sec, m.header.stamp.nanosec = divmod((i + 1) * 10_000_000, 10**9)
        w.write('/imu/data_raw', serialize_message(m))
    w.close()


@pytest.mark.parametrize('kind', list(KINDS))
def test_sigint_again_and_again_while_stopping_exits_quietly(ros, executor, tmp_path, kind):
    args, topic = KINDS[kind]
    if kind == 'player':
        _bag(tmp_path / 'in')
    probe = ros.create_node(f'sigint_probe_{kind}')
    seen = Collector(probe, Imu if topic == '/imu/data_raw' else DiagnosticArray, topic or '/x')
    executor.add_node(probe)
    cmd = [sys.executable, *[a.format(tmp=tmp_path) for a in args]]
    proc = subprocess.Popen(
        cmd,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )
    try:
        if topic is None:  # the recorder says when it records, then spins
            line = proc.stdout.readline()
            assert 'recording to' in line, line
        assert topic is None or spin_until(executor, lambda: len(seen) > 0, 60.0), kind
        end = time.monotonic() + 30.0
        while proc.poll() is None and time.monotonic() < end:
            os.killpg(proc.pid, signal.SIGINT)
            time.sleep(0.05)
        out = proc.communicate(timeout=30)[0]
    finally:
        kill_group(proc, signal.SIGKILL)
        executor.remove_node(probe)
        probe.destroy_node()
    assert proc.returncode in (0, process_exit.ENDED_BY_DEADLINE), out
    assert 'KeyboardInterrupt' not in out and 'Traceback' not in out, out
    assert kind != 'recorder' or 'bag closed' in out, out
