"""balancin_record as a subprocess: lossless at 1 kHz, clean stop on SIGINT/SIGTERM, SIGKILL recovery.

The recorder runs with reliable readers here: "no message lost" is then a protocol
guarantee, not a matter of CPU load on a shared 2-core machine."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import threading
import time

import pytest
from geometry_msgs.msg import Vector3Stamped
from rclpy.duration import Duration
from rclpy.serialization import serialize_message
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import String

from balancin_bringup import bagio
from balancin_common.runtime import SENSOR_QOS

pytestmark = pytest.mark.ros

RATE = 1000.0
# recorded by default (names match the balancin / imu selection)
TOPICS = {
    '/balancin/ground_truth': JointState,  # known: subscribed before it exists
    '/rectest/imu/data_raw': Imu,  # discovered by the graph scan
    '/rectest/balancin/bias': Vector3Stamped,
    '/rectest/balancin/status': String,  # no header: bag time = last stamp
}
NOT_RECORDED = '/rectest/other'


def make(cls, i):
    sec, nsec = divmod(i * 1_000_000, 1_000_000_000)  # 1 ms steps of simulated time
    if cls is String:
        return String(data=f'status {i}')
    m = cls()
    m.header.stamp.sec, m.header.stamp.nanosec = sec, nsec
    if cls is JointState:
        m.name = ['seesaw_joint']
        m.position, m.velocity, m.effort = [i * 1e-3], [-i * 1e-3], [0.5]
    elif cls is Imu:
        m.angular_velocity.x = i * 1e-4
        m.linear_acceleration.z = 9.8 + i * 1e-6
    else:
        m.vector.x = i * 1e-5
    return m


class Recorder:
    """The recorder subprocess with its output collected by a thread."""

    def __init__(self, out, *extra):
        cmd = [
            sys.executable,
            '-u',
            '-m',
            'balancin_bringup.recorder',
            '--output',
            str(out),
            '--flush-period',
            '0.2',
            '--reliability',
            'reliable',
            *extra,
        ]
        self.proc = subprocess.Popen(
            cmd, env=os.environ, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
        )
        self.lines: list[str] = []
        self.ready = threading.Event()
        self.t = threading.Thread(target=self._pump, daemon=True)
        self.t.start()

    def _pump(self):
        for line in self.proc.stdout:
            self.lines.append(line)
            if 'recording to' in line:
                self.ready.set()

    def stop(self, sig, timeout=15.0) -> int:
        self.proc.send_signal(sig)
        rc = self.proc.wait(timeout=timeout)
        self.t.join(timeout=2.0)
        return rc

    @property
    def output(self):
        return ''.join(self.lines)


def publish_run(node, executor, rec, seconds):
    """Wait until the recorder matched every publisher, publish at 1 kHz; return the bytes."""
    pubs = {t: node.create_publisher(c, t, SENSOR_QOS) for t, c in TOPICS.items()}
    other = node.create_publisher(String, NOT_RECORDED, SENSOR_QOS)
    assert rec.ready.wait(20.0), rec.output
    deadline = time.monotonic() + 20.0
    while any(p.get_subscription_count() < 1 for p in pubs.values()):
        assert time.monotonic() < deadline, 'recorder never subscribed:\n' + rec.output
        executor.spin_once(timeout_sec=0.05)
    time.sleep(0.3)  # matched on our side; give the reader side the same moment
    sent = {t: [] for t in TOPICS}
    n = int(seconds * RATE)
    t0 = time.monotonic()
    for i in range(n):
        for t, c in TOPICS.items():
            # publish the serialized bytes themselves: rclpy leaves CDR padding
            # bytes uninitialised, so only raw publishing pins the exact payload
            data = serialize_message(make(c, i))
            pubs[t].publish(data)
            sent[t].append(data)
        other.publish(String(data='x'))
        lag = t0 + (i + 1) / RATE - time.monotonic()
        if lag > 0:
            time.sleep(lag)
    for p in pubs.values():
        assert p.wait_for_all_acked(__import__('rclpy').duration.Duration(seconds=5))
    return sent


def unpad(data: bytes, n: int) -> bytes:
    """``data`` without the zero bytes DDS appends to reach a 4-byte multiple."""
    if len(data) > n and len(data) - n < 4 and not any(data[n:]):
        return data[:n]
    return data


def check_bag(path, sent, complete=True):
    rd = bagio.open_bag(path)
    assert rd.complete is complete, rd.warning
    assert NOT_RECORDED not in rd.topics
    # besides the topics published here: the recorder's own report on /diagnostics
    assert set(rd.topics) - {'/diagnostics'} == set(TOPICS), rd.topics
    for topic, want in sent.items():
        got = [(t, d) for _, _, t, d in rd.messages([topic])]
        assert len(got) == len(want), (topic, len(got), len(want))
        # byte-identical payloads (DDS pads a payload to a multiple of 4 bytes with zeros)
        assert [unpad(d, len(w)) for (_, d), w in zip(got, want)] == want, topic
        if TOPICS[topic] is not String:  # bag time = header stamp
            assert [t for t, _ in got] == [i * 1_000_000 for i in range(len(want))]
        # deserialisable with the recorded Jazzy definitions
        msg = bagio.deserialize(got[-1][1], rd.topics[topic].msgtype)
        assert msg is not None
    recv = rd.recv_times()
    assert len(recv['/rectest/imu/data_raw']) == len(sent['/rectest/imu/data_raw'])
    rd.close()
    return rd


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM], ids=['SIGINT', 'SIGTERM'])
def test_records_every_message_at_1khz_and_closes_on_signal(ros, executor, tmp_path, sig):
    node = ros.create_node('rec_test_pub')
    executor.add_node(node)
    bag = tmp_path / 'bag'
    rec = Recorder(bag)
    try:
        sent = publish_run(node, executor, rec, 2.5)
        time.sleep(0.3)
        rc = rec.stop(sig)
    finally:
        if rec.proc.poll() is None:
            rec.proc.kill()
        node.destroy_node()
    assert rc == 0, rec.output
    assert (bag / 'metadata.yaml').is_file()
    check_bag(bag, sent)
    # the per-topic counts are printed at the end
    assert (
        f'/rectest/imu/data_raw {len(sent["/rectest/imu/data_raw"]):>8d}'.split()
        == [ln for ln in rec.output.splitlines() if '/rectest/imu/data_raw' in ln][-1].split()
    )
    # metadata.yaml as ros2 bag Jazzy reads it: version 9, mcap, v9 QoS list, type hash
    import yaml

    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['version'] == 9 and meta['storage_identifier'] == 'mcap'
    tm = {
        t['topic_metadata']['name']: t['topic_metadata'] for t in meta['topics_with_message_count']
    }
    imu = tm['/rectest/imu/data_raw']
    assert imu['type_description_hash'] == bagio.typestore().hash_rihs01('sensor_msgs/msg/Imu')
    q = imu['offered_qos_profiles'][0]
    assert (q['reliability'], q['history'], q['durability']) == (
        'reliable',
        'keep_last',
        'volatile',
    )


def test_sigkill_keeps_everything_flushed(ros, executor, tmp_path):
    node = ros.create_node('rec_test_pub_kill')
    executor.add_node(node)
    bag = tmp_path / 'bag'
    rec = Recorder(bag)
    try:
        sent = publish_run(node, executor, rec, 1.5)
        time.sleep(1.0)  # > flush period (0.2 s): everything is on disk
        rec.stop(signal.SIGKILL)
    finally:
        if rec.proc.poll() is None:
            rec.proc.kill()
        node.destroy_node()
    assert not (bag / 'metadata.yaml').exists()
    rd = check_bag(bag, sent, complete=False)
    assert 'not closed' in rd.warning
    # repair gives a closed bag with the same content
    bagio.repair(bag, tmp_path / 'fixed')
    check_bag(tmp_path / 'fixed', sent, complete=True)


def test_cut_off_mcap_reads_up_to_the_last_complete_chunk(tmp_path):
    """A file cut in the middle of a chunk: the complete chunks are read, the loss is named."""
    w = bagio.BagWriter(tmp_path / 'full')
    w.add_topic('/imu/data_raw', 'sensor_msgs/msg/Imu')
    sent = []
    for i in range(3000):
        d = serialize_message(make(Imu, i))
        w.write('/imu/data_raw', d)
        sent.append(d)
        if i % 500 == 499:
            w.flush()  # chunk boundary every 500 messages
    w.close()
    cut = tmp_path / 'cut'
    cut.mkdir()
    src = (tmp_path / 'full' / 'full.mcap').read_bytes()
    (cut / 'cut.mcap').write_bytes(src[: int(len(src) * 0.55)])
    rd = bagio.open_bag(cut)
    got = [d for _, _, _, d in rd.messages()]
    assert not rd.complete
    assert len(got) % 500 == 0 and 0 < len(got) < 3000
    assert got == sent[: len(got)]
    assert 'lost' in rd.warning and 'truncated' in rd.warning
    # garbage is a clear error, not a crash
    bad = tmp_path / 'bad'
    bad.mkdir()
    (bad / 'bad.mcap').write_bytes(b'not an mcap file at all')
    with pytest.raises(bagio.BagError, match='not an MCAP'):
        bagio.open_bag(bad)
    with pytest.raises(bagio.BagError, match='no such bag'):
        bagio.open_bag(tmp_path / 'missing')
    shutil.rmtree(cut)


def test_a_last_take_cut_at_the_stop_deadline_names_what_it_left(ros, tmp_path):
    """The last take ends BAG_CLOSE_RESERVE before ``stop_by``: with ``stop_by`` past and
    500 messages queued, each take takes one (it shows the queue is not empty), names the topic
    in the final report in the bag (ERROR) and in its closing lines; nothing silent."""
    from balancin_bringup.recorder import RecorderNode

    topic = '/rectest/imu/data_raw'
    lines = []
    rec = RecorderNode(tmp_path / 'bag', topics=[topic], log=lines.append, reliability='reliable')
    probe = ros.create_node('cut_take_probe')
    pub = probe.create_publisher(Imu, topic, SENSOR_QOS)
    try:
        deadline = time.monotonic() + 30.0
        while pub.get_subscription_count() < 1 and time.monotonic() < deadline:
            time.sleep(0.05)  # discovery runs in DDS's own threads: no spin needed
            rec.scan()  # the recorder's graph scan subscribes the topic once it sees it
        for i in range(500):
            pub.publish(make(Imu, i))
        assert pub.wait_for_all_acked(Duration(seconds=30.0))  # all queued at the reader
        rec.stop_by = time.monotonic()  # the stop's time is up
        rec.final_report()
        rec.close()
    finally:
        rec.destroy_node()
        probe.destroy_node()
    assert rec.not_taken == {topic}
    assert f'stop deadline with messages queued on {topic}' in '\n'.join(lines)
    _, msgs = bagio.read_typed(tmp_path / 'bag')
    assert len(msgs[topic]) == 2  # one per take past the bound: final report, close
    (st,) = msgs['/diagnostics'][-1][1].status
    kv = {v.key: v.value for v in st.values}
    assert kv['not_taken_at_stop'] == topic and st.level == st.ERROR, kv
