"""What one message costs to publish and to take in rclpy (prints, asserts nothing).

Publish side (this process, one best-effort reader in another process, so each
write does its DDS send): build a sensor_msgs/Imu, ``publish(msg)`` of a built
message, ``serialize_message``, ``publish(bytes)`` of those bytes, and
``CdrTemplate.pack`` + ``publish(bytes)`` as the graph's nodes do
(balancin_common/serialized.py), µs per call; ``template_ratio`` = (build +
publish(msg)) / (pack + publish(bytes)): what the CDR templates buy per message.

Take side (a subscriber process on the EventsExecutor, spun as the nodes spin,
fed at 2 kHz by a publisher of ready bytes): process CPU per message received
as an Imu object, as raw bytes, and as a rosgraph_msgs/Clock object (what every
``use_sim_time`` node pays per /clock); ``raw_take_ratio`` = object / raw: what
the raw takes buy.

    ./env.sh python bench/bench_publish_take.py [--n 20000]
"""

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _report import emit  # noqa: E402

SUB = """
import sys, time
import rclpy
from rclpy.experimental import EventsExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.task import Future
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu
mode, n = sys.argv[1], int(sys.argv[2])
rclpy.init()
node = rclpy.create_node('take_cost')
cnt = [0]
q = QoSProfile(depth=5000, reliability=ReliabilityPolicy.BEST_EFFORT)
typ = Clock if mode == 'clock' else Imu
node.create_subscription(typ, 'bench_' + mode, lambda m: cnt.__setitem__(0, cnt[0] + 1), q,
                         raw=(mode == 'raw'))
ex = EventsExecutor()
ex.add_node(node)
while cnt[0] == 0:
    ex.spin_once(timeout_sec=0.1)
c0, k0 = time.process_time(), cnt[0]
end = time.time() + 3.0 + n / 2000.0
while time.time() < end and cnt[0] < n:
    ex.spin_until_future_complete(Future(), timeout_sec=0.1)
print((time.process_time() - c0) / max(cnt[0] - k0, 1) * 1e6, cnt[0])
"""


def timed(fn, n):
    t = time.perf_counter()
    for i in range(n):
        fn(i)
    return (time.perf_counter() - t) / n * 1e6


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--n', type=int, default=20000)
    a = ap.parse_args()
    os.environ.setdefault('ROS_DOMAIN_ID', str(150 + os.getpid() % 60))
    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rclpy.serialization import serialize_message
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import Imu

    from balancin_common.serialized import STAMP, CdrTemplate, fields_of

    rclpy.init()
    node = rclpy.create_node('publish_cost')
    q = QoSProfile(depth=5000, reliability=ReliabilityPolicy.BEST_EFFORT)
    fig = {}
    # publish side: one reader (a take-cost subscriber on raw bytes) in another process
    pub = node.create_publisher(Imu, 'bench_raw', q)
    sink = subprocess.Popen([sys.executable, '-c', SUB, 'raw', str(10 * a.n)])
    while pub.get_subscription_count() < 1:
        time.sleep(0.05)
    time.sleep(1.0)

    def build(i):
        m = Imu()
        m.header.frame_id = 'imu_link'
        m.header.stamp.sec = i
        m.angular_velocity.x, m.linear_acceleration.z = 0.1, 9.8
        return m

    msg = build(0)
    data = serialize_message(msg)
    tpl = CdrTemplate(msg, STAMP + fields_of('angular_velocity') + fields_of('linear_acceleration'))
    fig['build_imu_us'] = timed(build, a.n)
    fig['publish_msg_us'] = timed(lambda i: pub.publish(msg), a.n)
    fig['serialize_us'] = timed(lambda i: serialize_message(msg), a.n)
    fig['publish_bytes_us'] = timed(lambda i: pub.publish(data), a.n)
    fig['pack_publish_us'] = timed(
        lambda i: pub.publish(tpl.pack(i, 0, 0.1, 0.2, 0.3, 0.4, 0.5, 9.8)), a.n
    )
    sink.kill()
    for k, v in fig.items():
        print(f'{k:18s} {v:7.2f} us')
    # take side: a subscriber process per mode, fed ready bytes at 2 kHz
    for mode, typ in (('obj', Imu), ('raw', Imu), ('clock', Clock)):
        p = node.create_publisher(typ, 'bench_' + mode, q)
        sub = subprocess.Popen([sys.executable, '-c', SUB, mode, str(a.n)], stdout=subprocess.PIPE)
        while p.get_subscription_count() < 1:
            time.sleep(0.05)
        time.sleep(1.0)
        payload = serialize_message(typ())
        t0 = time.perf_counter()
        for i in range(a.n):
            p.publish(payload)
            while time.perf_counter() < t0 + (i + 1) / 2000.0:
                pass
        us, got = sub.communicate(timeout=60)[0].split()
        fig[f'take_{mode}_us'] = float(us)
        print(f'take {mode:5s}: {float(us):7.1f} us of process CPU per message ({got} received)')
    # what each mechanism buys: a node without CDR templates builds and publishes a message
    fig['template_ratio'] = (fig['build_imu_us'] + fig['publish_msg_us']) / fig['pack_publish_us']
    fig['raw_take_ratio'] = fig['take_obj_us'] / fig['take_raw_us']
    emit(
        'publish_take',
        fig,
        f'build+publish(msg) {fig["build_imu_us"] + fig["publish_msg_us"]:.1f} vs CDR template '
        f'pack+publish(bytes) {fig["pack_publish_us"]:.1f} us (x{fig["template_ratio"]:.1f}); '
        f'take Imu {fig["take_obj_us"]:.0f} vs raw {fig["take_raw_us"]:.0f} us '
        f'(x{fig["raw_take_ratio"]:.1f}), Clock {fig["take_clock_us"]:.0f} us',
    )


if __name__ == '__main__':
    main()
