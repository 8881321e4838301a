"""DDS stays on this machine: every socket of every graph process is bound to loopback.

The launcher runs the whole graph (simulator, IMU, both filters, recorder, and the
Foxglove bridge of ``--foxglove``) under the default profile; the test maps each process's socket inodes (/proc/<pid>/fd) to the
kernel's socket tables (/proc/net/udp, udp6, tcp, tcp6) and fails on any local
address that is not 127.0.0.0/8 or ::1 (0.0.0.0 would accept traffic from the LAN).
"""

import ipaddress
import os
import signal
import socket
import struct
import subprocess
import sys
import time

import pytest
from rosgraph_msgs.msg import Clock

from balancin_bringup import foxglove_bridge
from balancin_bringup.launcher import build_graph, parse_args
from balancin_common.testing import Collector, child_pids, socket_inodes, spin_until

pytestmark = pytest.mark.ros


def _address(hex_addr: str) -> ipaddress._BaseAddress:
    host = hex_addr.split(':')[0]
    raw = bytes.fromhex(host)
    if len(raw) == 4:
        return ipaddress.ip_address(socket.inet_ntop(socket.AF_INET, raw[::-1]))
    words = struct.unpack('<4I', raw)  # each 32-bit word in host (little-endian) order
    return ipaddress.ip_address(socket.inet_ntop(socket.AF_INET6, struct.pack('>4I', *words)))


def _bound(inodes, tables=('udp', 'udp6', 'tcp', 'tcp6'), state=None):
    """(table, local address) of each socket of ``inodes``; ``state``: only in that TCP
    state (``'0A'``: listening)."""
    out = []
    for table in tables:
        with open(f'/proc/net/{table}') as f:
            for line in list(f)[1:]:
                cols = line.split()
                if cols[9] in inodes and state in (None, cols[3]):
                    out.append((table, _address(cols[1])))
    return out


def _pid_named(pids, node: str) -> int:
    """The one of ``pids`` that runs ``node`` (its /proc comm: the launcher forks its nodes
    and names each process after its node, balancin_bringup.forked)."""
    for pid in pids:
        with open(f'/proc/{pid}/comm') as f:
            if f.read().strip() == node[:15]:
                return pid
    raise AssertionError(f'no process runs {node}')


def test_every_graph_socket_is_on_loopback(ros, executor, tmp_path):
    args = ['--duration', '0', '--record', str(tmp_path / 'bag'), '--foxglove', '0']
    n_nodes = len(build_graph(parse_args(args)))
    proc = subprocess.Popen(
        [sys.executable, '-m', 'balancin_bringup.launcher', *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env=dict(os.environ),
    )
    try:
        deadline = time.monotonic() + 30
        while len(child_pids(proc.pid)) < n_nodes and time.monotonic() < deadline:
            time.sleep(0.2)
        # the clock starts only once every node has matched its peers: all sockets exist
        probe = ros.create_node('isolation_probe')
        clock = Collector(probe, Clock, '/clock')
        executor.add_node(probe)
        try:
            assert spin_until(executor, lambda: len(clock) >= 50, 60.0), 'graph never started'
        finally:
            executor.remove_node(probe)
            probe.destroy_node()
        pids = child_pids(proc.pid)
        assert len(pids) == n_nodes, f'launcher started {len(pids)} of {n_nodes} nodes'
        per_process = {p: _bound(socket_inodes(p)) for p in pids}
        assert all(per_process.values()), per_process  # every participant has sockets
        bound = [b for socks in per_process.values() for b in socks]
        outside = [(t, str(a)) for t, a in bound if not a.is_loopback]
        assert not outside, f'non-loopback binds: {outside}'
        # the live view's WebSocket server listens on 127.0.0.1 only (TCP, state LISTEN)
        bridge = _pid_named(pids, foxglove_bridge.NODE_NAME)
        listening = _bound(socket_inodes(bridge), ('tcp', 'tcp6'), state='0A')
        assert [str(a) for _, a in listening] == ['127.0.0.1'], listening
    finally:
        proc.send_signal(signal.SIGINT)
        proc.communicate(timeout=30)
