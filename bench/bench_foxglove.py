"""The live view's cost: CPU of the balancin_foxglove bridge at 100 Hz and at 1 kHz.

    ./env.sh python bench/bench_foxglove.py [--rates 100,1000] [--seconds 20]

Per rate: ``balancin_launch --foxglove 0 --rate R --real-time-factor 1`` (the default graph:
simulator, IMU, three filters, the bridge serving its 18 topics), then two phases of
``--seconds`` wall seconds each once the data flows: one client (in this process,
``websockets``) subscribed to every channel, then no client.  Figure: the bridge process's CPU
(utime + stime from /proc/<pid>/stat, every thread: rclpy takes and the SDK's server)
per wall second, as % of one core; beside it the messages/s the client received, the
rate of /imu/data_raw among them, and the rate a reliable DDS reader in this process got
on /imu/data_raw (below the nominal rate: the loaded graph ran slower than real time;
the client's below the DDS reader's: the bridge's best-effort readers or queue dropped).
Nothing is asserted.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import re
import signal
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import rclpy
import websockets
from sensor_msgs.msg import Imu

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from _report import emit, machine  # noqa: E402

from balancin_common import graph  # noqa: E402
from balancin_common.runtime import INPUT_QOS  # noqa: E402
from balancin_common.testing import child_pids  # noqa: E402

CLK_TCK = os.sysconf('SC_CLK_TCK')
SERVING = re.compile(r'serving (\d+) topics on (ws://[\d.]+:\d+)')
STOPPED = re.compile(r'(\d+) messages forwarded, (\d+) lost before the bridge')


def cpu_s(pid: int) -> float:
    """utime + stime of ``pid`` [s], every thread."""
    with open(f'/proc/{pid}/stat') as f:
        fields = f.read().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK


def bridge_pid(launcher: int) -> int:
    for pid in child_pids(launcher):  # forked from the launcher: its comm is the node name
        with open(f'/proc/{pid}/comm', 'rb') as f:
            if f.read().startswith(b'balancin_foxglo'):
                return pid
    raise RuntimeError('no bridge process')


async def phase(pid: int, url: str | None, seconds: float, probe) -> dict:
    """CPU % of ``pid`` over ``seconds``, with one client on every channel if ``url``."""
    frames, raw, ws = 0, 0, None
    if url:
        ws = await websockets.connect(url, subprotocols=['foxglove.sdk.v1'], max_size=None)
        await ws.recv()  # serverInfo
        channels = {}
        while not channels:
            msg = json.loads(await ws.recv())
            if msg['op'] == 'advertise':
                channels = {c['id']: c['topic'] for c in msg['channels']}
        raw_id = next(i for i, t in channels.items() if t == '/' + graph.IMU_RAW.name)
        subs = [{'id': i, 'channelId': i} for i in channels]
        await ws.send(json.dumps({'op': 'subscribe', 'subscriptions': subs}))
        while isinstance(await ws.recv(), str):
            pass  # data flows
    c0, t0, n0 = cpu_s(pid), time.monotonic(), probe.count
    while time.monotonic() - t0 < seconds:
        if ws is None:
            await asyncio.sleep(0.1)
            continue
        try:
            msg = await asyncio.wait_for(ws.recv(), 0.5)
            if isinstance(msg, bytes):
                frames += 1
                raw += struct.unpack_from('<I', msg, 1)[0] == raw_id
        except asyncio.TimeoutError:
            pass
    c1, t1, n1 = cpu_s(pid), time.monotonic(), probe.count
    if ws is not None:
        await ws.close()
    dt = t1 - t0
    return dict(
        cpu_pct=100.0 * (c1 - c0) / dt,
        client_msgs_per_s=frames / dt,
        imu_raw_per_s=raw / dt,
        dds_imu_raw_per_s=(n1 - n0) / dt,
    )


class Probe:
    """A DDS reader of /imu/data_raw in this process (reliable, as the graph's readers):
    what the graph really published, beside what reached the Foxglove client."""

    def __init__(self):
        rclpy.init()
        self.node = rclpy.create_node('foxglove_bench_probe')
        self.count, self.on = 0, True
        self.node.create_subscription(Imu, graph.IMU_RAW.name, self._got, INPUT_QOS)
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _got(self, _msg):
        self.count += 1

    def _spin(self):
        while self.on:
            rclpy.spin_once(self.node, timeout_sec=0.1)

    def close(self):
        self.on = False
        self.thread.join()
        self.node.destroy_node()
        rclpy.shutdown()


def run(rate: float, seconds: float) -> dict:
    probe = Probe()
    cmd = [sys.executable, '-m', 'balancin_bringup.launcher', '--foxglove', '0']
    cmd += ['--rate', f'{rate:g}', '--real-time-factor', '1', '--duration', '0']
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines: list[str] = []
    threading.Thread(target=lambda: lines.extend(proc.stdout), daemon=True).start()
    try:
        deadline = time.monotonic() + 180
        while not any(SERVING.search(x) for x in lines):
            if time.monotonic() > deadline or proc.poll() is not None:
                raise RuntimeError('the bridge did not start:\n' + ''.join(lines))
            time.sleep(0.2)
        url = next(m.group(2) for m in map(SERVING.search, list(lines)) if m)
        pid = bridge_pid(proc.pid)
        client = asyncio.run(phase(pid, url, seconds, probe))  # once the data flows
        idle = asyncio.run(phase(pid, None, seconds, probe))
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
        probe.close()
    time.sleep(0.5)  # the pump's last lines
    stop = next((m for m in map(STOPPED.search, lines) if m), None)
    whole = dict(forwarded=int(stop.group(1)), lost=int(stop.group(2))) if stop else {}
    return dict(rate_hz=rate, no_client=idle, one_client=client, bridge_whole_run=whole)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument('--rates', default='100,1000')
    ap.add_argument('--seconds', type=float, default=20.0)
    a = ap.parse_args(argv)
    m0 = machine()
    results = [run(float(r), a.seconds) for r in a.rates.split(',')]
    for r in results:
        print(
            f'{r["rate_hz"]:6.0f} Hz: bridge CPU {r["no_client"]["cpu_pct"]:5.1f} % of a core '
            f'without a client, {r["one_client"]["cpu_pct"]:5.1f} % with one client on every '
            f'channel ({r["one_client"]["client_msgs_per_s"]:.0f} messages/s to it, '
            f'/imu/data_raw at {r["one_client"]["imu_raw_per_s"]:.0f} Hz of {r["rate_hz"]:g}; '
            f'a DDS reader got {r["one_client"]["dds_imu_raw_per_s"]:.0f} Hz); whole run: '
            f'{r["bridge_whole_run"]}'
        )
    m1 = machine()
    print(f'machine: {m0["nproc"]} cores, load average {m0["loadavg"]} -> {m1["loadavg"]}')
    emit(
        'bench_foxglove',
        dict(runs=results, machine_start=m0),
        ', '.join(
            f'{r["rate_hz"]:g} Hz {r["one_client"]["cpu_pct"]:.0f} % of a core' for r in results
        )
        + ' (bridge, one client on every channel)',
    )
    return 0


if __name__ == '__main__':
    sys.exit(main())
