"""balancin_launch --foxglove: the live view, checked by a client that speaks the protocol.

One graph (the launcher's default: simulator, IMU, three filters, and the bridge) runs for
the module at 100 Hz in real time; a ``websockets`` client speaks the Foxglove WebSocket
protocol to it (serverInfo, advertise, subscribe, binary messageData frames: opcode 0x01,
uint32 subscription id, uint64 log time, payload).  Oracles that the bridge did not make:
the topics and types the graph's publishers offer on DDS (discovery), mcap-ros2-support's
decoder built from each advertised schema against rclpy's ``deserialize_message``, and the
messages a DDS subscriber in this process received.

foxglove-sdk 0.30.3 answers only the subprotocol ``foxglove.sdk.v1``, the same protocol as
``foxglove.websocket.v1`` under the SDK's name (what the Foxglove app offers today); the
client offers both.
"""

import array
import asyncio
import json
import os
import re
import signal
import socket
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import websockets
from diagnostic_msgs.msg import DiagnosticArray
from mcap_ros2._dynamic import generate_dynamic
from rclpy.parameter import Parameter
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import Imu

from balancin_bringup import foxglove_bridge
from balancin_bringup.bagio import message_class
from balancin_bringup.launcher import build_graph, parse_args
from balancin_common import graph
from balancin_common.params import ParameterError
from balancin_common.runtime import make_executor
from balancin_common.testing import Collector

pytestmark = pytest.mark.ros

SUBPROTOCOLS = ['foxglove.sdk.v1', 'foxglove.websocket.v1']
MESSAGE_DATA = struct.Struct('<BIQ')  # opcode 0x01, subscription id, log time [ns]
NOT_DATA = {'/rosout', '/parameter_events', *(t.name for t in graph.CONTROL)}
IMU_DATA = '/' + graph.IMU_FILTERED.name
DEADLINE = 60.0  # s, wall: generous, a loaded 2-core machine


class Graph:
    """The launched graph with the bridge, a DDS probe spun in a thread, and the port."""

    def __init__(self, ros):
        self.probe = ros.create_node('foxglove_probe')
        self.imu = Collector(self.probe, Imu, graph.IMU_FILTERED.name)
        self.diag = Collector(self.probe, DiagnosticArray, graph.DIAGNOSTICS.name)
        self.executor = make_executor()
        self.executor.add_node(self.probe)
        self.spinning = True
        self.spinner = threading.Thread(target=self._spin, daemon=True)
        self.spinner.start()
        self.proc, self.lines = None, []
        try:
            self.proc = subprocess.Popen(
                [sys.executable, '-m', 'balancin_bringup.launcher', '--foxglove', '0']
                + ['--duration', '0', '--real-time-factor', '1'],
                stdout=subprocess.PIPE,
                stderr=subprocess.STDOUT,
                text=True,
                env=dict(os.environ),
            )
            threading.Thread(target=self._pump, daemon=True).start()
            served = _wait(lambda: _port(self.lines), DEADLINE)
            assert served, 'the bridge never said where it serves:\n' + ''.join(self.lines)
            self.url, self.n_topics = served
            started = _wait(lambda: len(self.imu) >= 50, 2 * DEADLINE)
            assert started, 'the graph never started:\n' + ''.join(self.lines)
        except BaseException:
            self.close()
            raise

    def _spin(self):
        while self.spinning:
            self.executor.spin_once(timeout_sec=0.1)

    def _pump(self):
        for line in self.proc.stdout:
            self.lines.append(line)

    def data_topics(self) -> dict[str, str]:
        """What the graph publishes on DDS: topic -> type (data topics, published)."""
        return {
            n: t[0]
            for n, t in self.probe.get_topic_names_and_types()
            if n not in NOT_DATA and self.probe.get_publishers_info_by_topic(n)
        }

    def losses(self) -> dict[str, str]:
        """Node -> its latest ``input_missing`` count (every node that reports one)."""
        out = {}
        for arr in list(self.diag.msgs):
            for st in arr.status:
                kv = {v.key: v.value for v in st.values}
                if 'input_missing' in kv:
                    out[st.name] = kv['input_missing']
        return out

    def close(self):
        try:
            if self.proc is not None:
                self.proc.send_signal(signal.SIGINT)
                self.proc.wait(timeout=30)
        finally:
            if self.proc is not None and self.proc.poll() is None:
                self.proc.kill()
            self.spinning = False
            self.spinner.join(timeout=10)
            self.executor.shutdown()
            self.probe.destroy_node()


def _port(lines):
    """(url, number of topics) from the bridge's 'serving N topics on URL' line."""
    found = [re.search(r'serving (\d+) topics on (ws://[\d.]+:\d+)', x) for x in lines]
    m = next((f for f in found if f), None)
    return (m.group(2), int(m.group(1))) if m else None


def _wait(predicate, timeout):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        value = predicate()
        if value:
            return value
        time.sleep(0.05)
    return predicate()


@pytest.fixture(scope='module')
def live(ros):
    g = Graph(ros)
    try:
        yield g
    finally:
        g.close()
    # the graph stops cleanly with the bridge, which says what it forwarded and lost
    time.sleep(0.5)  # the pump's last lines
    assert g.proc.returncode == 0, ''.join(g.lines[-30:])
    assert any('messages forwarded' in x for x in g.lines), ''.join(g.lines[-30:])


async def _connect(live):
    """A client: (connection, serverInfo, {topic: channel}) once every topic is advertised."""
    ws = await websockets.connect(live.url, subprotocols=SUBPROTOCOLS, max_size=None)
    info = json.loads(await asyncio.wait_for(ws.recv(), DEADLINE))
    channels = {}
    while len(channels) < live.n_topics:  # the set is checked against DDS below
        msg = json.loads(await asyncio.wait_for(ws.recv(), DEADLINE))
        if msg['op'] == 'advertise':
            channels.update({c['topic']: c for c in msg['channels']})
    return ws, info, channels


async def _subscribe(ws, channels, topics):
    """Subscribe to ``topics`` (subscription id = channel id); {subscription id: topic}."""
    subs = {channels[t]['id']: t for t in topics}
    await ws.send(
        json.dumps({'op': 'subscribe', 'subscriptions': [{'id': i, 'channelId': i} for i in subs]})
    )
    return subs


async def _frames(ws, subs, enough):
    """messageData frames as (topic, log time, payload) until ``enough(frames)``."""
    frames = []
    end = time.monotonic() + DEADLINE
    while not enough(frames):
        msg = await asyncio.wait_for(ws.recv(), max(end - time.monotonic(), 0.01))
        if isinstance(msg, bytes) and msg[0] == 0x01:
            _, sub, log_time = MESSAGE_DATA.unpack_from(msg)
            frames.append((subs[sub], log_time, msg[MESSAGE_DATA.size :]))
    return frames


def _stamp_ns(msg) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def _same(dyn, msg) -> bool:
    """A decoded mcap-ros2 message equals an rclpy one, field by field."""
    if hasattr(msg, 'get_fields_and_field_types'):
        return all(
            _same(getattr(dyn, f), getattr(msg, f)) for f in msg.get_fields_and_field_types()
        )
    if isinstance(msg, (list, tuple, array.array, np.ndarray)):
        return len(dyn) == len(msg) and all(_same(a, b) for a, b in zip(dyn, msg))
    if isinstance(msg, bytes):
        return bytes([dyn]) == msg
    return dyn == msg


def test_server_info_and_one_channel_per_graph_topic_with_its_ros2msg_schema(live):
    async def run():
        ws, info, channels = await _connect(live)
        subs = await _subscribe(ws, channels, channels)
        frames = await _frames(ws, subs, lambda f: {t for t, _, _ in f} == set(channels))
        await ws.close()
        return ws.subprotocol, info, channels, frames

    protocol, info, channels, frames = asyncio.run(run())
    assert protocol == 'foxglove.sdk.v1'
    assert info['op'] == 'serverInfo' and info['name'] == foxglove_bridge.NODE_NAME
    _wait(lambda: set(live.data_topics()) == set(channels), 30)  # discovery in the probe
    offered = live.data_topics()
    assert {t: c['schemaName'] for t, c in channels.items()} == offered
    assert {c['encoding'] for c in channels.values()} == {'cdr'}
    assert {c['schemaEncoding'] for c in channels.values()} == {'ros2msg'}
    # each schema is the message definition: a decoder built from it reads the bytes as rclpy
    checked = set()
    for topic, log_time, data in frames:
        c = channels[topic]
        if topic in checked:
            continue
        msg = deserialize_message(data, message_class(c['schemaName']))
        dyn = generate_dynamic(c['schemaName'], c['schema'])[c['schemaName']](data)
        assert _same(dyn, msg), (topic, dyn, msg)
        if hasattr(msg, 'header') and topic != graph.DIAGNOSTICS.name:
            assert log_time == _stamp_ns(msg), topic  # log time = header stamp
        checked.add(topic)
    assert checked == set(channels)
    print(f'foxglove check: {len(channels)} channels, schemas decoded on {len(checked)} topics')


def test_imu_data_over_foxglove_equals_what_dds_delivered(live):
    async def run():
        ws, _, channels = await _connect(live)
        subs = await _subscribe(ws, channels, [IMU_DATA])
        frames = await _frames(ws, subs, lambda f: len(f) >= 300)
        await ws.close()
        return frames

    frames = asyncio.run(run())
    got = {}
    for _, log_time, data in frames:
        msg = deserialize_message(data, Imu)
        assert log_time == _stamp_ns(msg)
        got[_stamp_ns(msg)] = msg
    last = max(got)
    assert _wait(lambda: live.imu.msgs and _stamp_ns(live.imu.msgs[-1]) >= last, DEADLINE)
    dds = {_stamp_ns(m): m for m in list(live.imu.msgs)}
    common = sorted(set(got) & set(dds))
    # best-effort readers may drop under load; what arrives is exactly what DDS delivered
    assert len(common) >= 0.9 * len(got), (len(common), len(got))
    assert [got[t] for t in common] == [dds[t] for t in common]
    print(f'foxglove check: /imu/data {len(common)} messages equal to the DDS subscriber')


async def _text_garbage(ws, channels):
    for text in ('not json {', '[1, 2]', '{"op": "nosuch"}', '{"op": "subscribe"}'):
        await ws.send(text)


async def _binary_garbage(ws, channels):
    for junk in (b'\x99junk', b'\x01', b'', bytes(range(256)) * 64):
        await ws.send(junk)


async def _unknown_channel(ws, channels):
    unknown = max(c['id'] for c in channels.values()) + 1000
    await ws.send(
        json.dumps({'op': 'subscribe', 'subscriptions': [{'id': 1, 'channelId': unknown}]})
    )
    await ws.send(json.dumps({'op': 'unsubscribe', 'subscriptionIds': [424242]}))


async def _abort_mid_stream(ws, channels):
    subs = await _subscribe(ws, channels, channels)
    await _frames(ws, subs, lambda f: len(f) >= 50)
    ws.transport.abort()  # no close handshake: the TCP connection just ends


async def _stall_mid_stream(ws, channels):
    await _subscribe(ws, channels, channels)
    await asyncio.sleep(3.0)  # reads nothing while the server queues for it


@pytest.mark.parametrize(
    'abuse',
    [_text_garbage, _binary_garbage, _unknown_channel, _abort_mid_stream, _stall_mid_stream],
)
def test_a_bad_client_never_stops_the_server_or_the_graph(live, abuse):
    async def run():
        ws, _, channels = await _connect(live)
        try:
            await abuse(ws, channels)
        finally:
            ws.transport.abort()
        fresh, _, channels = await _connect(live)
        subs = await _subscribe(fresh, channels, [IMU_DATA])
        frames = await _frames(fresh, subs, lambda f: len(f) >= 20)
        await fresh.close()
        return frames

    assert len(asyncio.run(run())) >= 20  # a fresh client still gets data
    assert live.proc.poll() is None, ''.join(live.lines[-20:])
    n = len(live.diag)
    assert _wait(lambda: len(live.diag) > n + 5, DEADLINE)  # newer reports than the abuse
    losses = live.losses()
    assert len(losses) == 4 and set(losses.values()) == {'0'}, losses  # imu + 3 filters


def test_launcher_option_adds_the_bridge_the_clock_waits_for(tmp_path):
    a = parse_args(['--foxglove', '--chain', 'gx1:3dm_gx1', '--record', str(tmp_path / 'bag')])
    assert a.foxglove == foxglove_bridge.DEFAULT_PORT
    specs = build_graph(a)
    bridge = next(s for s in specs if s.name == foxglove_bridge.NODE_NAME)
    sim = specs[-1]
    assert bridge.label in sim.params['wait_for_nodes'].split(',')
    # it serves what the recorder records: every topic the graph publishes
    recorder = next(s for s in specs if s.name == graph.RECORDER_NODE).extra_args
    ready = recorder[recorder.index('--ready-topics') + 1 :]
    ready = ready[: next((i for i, x in enumerate(ready) if x.startswith('--')), len(ready))]
    assert bridge.params['topics'].split(',') == ready
    assert '/gx1/consider/imu/data' in ready and '/clock' in ready
    assert parse_args([]).foxglove is None
    with pytest.raises(SystemExit):
        parse_args(['--foxglove', '70000'])


def test_the_bridge_refuses_a_foreign_topic_and_a_busy_port(ros):
    with pytest.raises(ParameterError, match="parameter 'topics'.*/not_ours"):
        foxglove_bridge.FoxgloveBridge(parameter_overrides=[Parameter('topics', value='/not_ours')])
    with socket.socket() as busy:
        busy.bind(('127.0.0.1', 0))
        busy.listen()
        port = busy.getsockname()[1]
        with pytest.raises(ParameterError, match=f"'host'/'port'.*127.0.0.1:{port}"):
            foxglove_bridge.FoxgloveBridge(parameter_overrides=[Parameter('port', value=port)])


LAYOUT = Path(__file__).resolve().parents[1] / 'src/balancin_bringup/config/foxglove-layout.json'
SCRIPT_TOPIC = '/studio_script/tilt_error'


def _resolves(msg, path: str) -> bool:
    """``.a.b[0]`` names a field of the rclpy message ``msg`` (an index: of an array field)."""
    for name, index in re.findall(r'\.(\w+)(?:\[(\d+)\])?', path):
        if name not in msg.get_fields_and_field_types():
            return False
        msg = getattr(msg, name)
        if index:
            if not (isinstance(msg, (list, array.array)) or int(index) < len(msg)):
                return False
            msg = None
    return True


def test_every_layout_path_names_a_field_of_a_served_topic():
    layout = json.loads(LAYOUT.read_text())
    served = {'/' + t.lstrip('/') for t in foxglove_bridge.DEFAULT_TOPICS}
    (script,) = layout['userNodes'].values()
    code = script['sourceCode']
    inputs = re.findall(r'"(/[\w/]+)"', code.split('export const output')[0])
    assert inputs and set(inputs) <= served, set(inputs) - served
    assert f'export const output = "{SCRIPT_TOPIC}"' in code
    declared = set(re.findall(r'(\w+): number', code.split('type Output = {')[1].split('};')[0]))
    paths = [p['value'] for c in layout['configById'].values() for p in c['paths']]
    assert paths
    for path in paths:
        topic, field = re.match(r'(/[\w/]+)(\..*)', path).groups()
        if topic == SCRIPT_TOPIC:
            assert field[1:] in declared, path
        else:
            assert topic in served, path
            assert _resolves(foxglove_bridge.graph_topic(topic).type(), field), path
    # the four views of the issue: tilt (true and every estimate), error +-3 sigma, both biases
    titles = ' '.join(c['foxglovePanelTitle'] for c in layout['configById'].values())
    for words in ('Tilt θ', '±3σ', 'Gyro bias', 'Accelerometer biases'):
        assert words in titles
