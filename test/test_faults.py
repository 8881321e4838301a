"""Faults: a stalled IMU node is reported stale by the filter; killed, it is respawned and the
chain recovers."""

import os
import signal
import subprocess
import sys
import time

import pytest
from diagnostic_msgs.msg import DiagnosticArray
from sensor_msgs.msg import Imu

from balancin_common import graph
from balancin_common.testing import Collector, child_pids, spin_until

pytestmark = pytest.mark.ros


def _node_pid(launcher_pid, node):
    """The launcher's child that runs ``node`` (its /proc comm, balancin_bringup.forked)."""
    for pid in child_pids(launcher_pid):
        try:
            with open(f'/proc/{pid}/comm') as f:
                if f.read().strip() == node[:15]:
                    return pid
        except OSError:
            continue
    return None


def _kf_status(collector):
    """(receive time, stale flag) of every balancin_kf status received so far."""
    out = []
    for msg, t in zip(collector.msgs, collector.recv):
        for st in msg.status:
            if st.name.startswith('balancin_kf:'):
                kv = {k.key: k.value for k in st.values}
                out.append((t, kv.get('stale') == 'true'))
    return out


def test_stalled_imu_is_reported_stale_then_killed_respawned_and_the_chain_recovers(ros, executor):
    probe = ros.create_node('fault_probe')
    diag = Collector(probe, DiagnosticArray, '/diagnostics')
    data = Collector(probe, Imu, '/imu/data')
    executor.add_node(probe)
    proc = subprocess.Popen(
        [
            sys.executable,
            '-m',
            'balancin_bringup.launcher',
            '--filters',
            'kalman',
            '--respawn',
            '1',
            '--real-time-factor',
            '1',
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env=dict(os.environ),
    )
    try:
        assert spin_until(executor, lambda: len(data) >= 200, 40.0), 'no /imu/data'
        imu_pid = _node_pid(proc.pid, graph.IMU_NODE)
        assert imu_pid is not None
        # stopped first: a node forked from the launcher is back within ~0.2 s of a kill,
        # sooner than stale_after, so a kill alone leaves only a counted gap
        os.kill(imu_pid, signal.SIGSTOP)
        t_stop = time.monotonic()
        # stale reported within 1 s of wall time (stale_after 0.5 s, checked at 10 Hz)
        assert spin_until(executor, lambda: any(s for _, s in _kf_status(diag)), 5.0)
        t_stale = next(t for t, s in _kf_status(diag) if s)
        assert t_stale - t_stop < 1.0, t_stale - t_stop
        os.kill(imu_pid, signal.SIGKILL)
        # the launcher restarts it: a new process, data flows again, stale clears
        assert spin_until(
            executor, lambda: _node_pid(proc.pid, graph.IMU_NODE) not in (None, imu_pid), 20.0
        ), 'no respawn'
        n = len(data)
        assert spin_until(executor, lambda: len(data) >= n + 100, 30.0), 'no data after respawn'
        assert spin_until(executor, lambda: _kf_status(diag)[-1][1] is False, 10.0), 'still stale'
    finally:
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=30)
        executor.remove_node(probe)
        probe.destroy_node()
    assert proc.returncode == 0, out[-3000:]
    assert 'respawning (1 of 1)' in out
