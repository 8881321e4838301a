"""CPU per message of the filter node's input callback, publishing included
(prints figures, asserts nothing).

KalmanFilterNode.take (reading the serialised input, validation, the
estimator, the four output topics) is called in-process on 20,000 seeded
messages at 1 kHz stamps, serialised beforehand as the subscription hands them
over (raw bytes), with every output
matched by a raw best-effort sink in another process (so each publish does its
DDS write), and its process CPU time is divided by the message count.  This
is the part of the node's cost that is ours; the executor's take of the input
is not in it.

    ./env.sh python bench/bench_kf_take.py [--kind bias_kalman]
"""

import argparse
import math
import os
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import rclpy
from _report import emit  # noqa: E402
from rclpy.serialization import serialize_message
from sensor_msgs.msg import Imu

ap = argparse.ArgumentParser()
ap.add_argument(
    '--kind',
    default=None,
    help='filter_type parameter: kalman, bias_kalman or complementary (default: the node default)',
)
a = ap.parse_args()
os.environ.setdefault('ROS_DOMAIN_ID', str(150 + os.getpid() % 60))
rclpy.init()
from rclpy.parameter import Parameter  # noqa: E402

from balancin_kf.node import KalmanFilterNode  # noqa: E402

overrides = [Parameter('filter_type', value=a.kind)] if a.kind else []
node = KalmanFilterNode(parameter_overrides=overrides)
SINK = """
import time
import rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy
from balancin_common import graph
rclpy.init()
n = rclpy.create_node('rawsink')
q = QoSProfile(depth=1000, reliability=ReliabilityPolicy.BEST_EFFORT)
for topic in (graph.IMU_FILTERED, graph.ESTIMATE, graph.GYRO_BIAS, graph.ACCEL_BIAS):
    n.create_subscription(topic.type, topic.name, lambda m: None, q, raw=True)
t0 = time.time()
while time.time() - t0 < 60:
    rclpy.spin_once(n, timeout_sec=0.05)
"""
sub = subprocess.Popen([sys.executable, '-c', SINK])
t0 = time.time()
while (
    node.pub_imu.get_subscription_count() < 1 or node.pub_est.get_subscription_count() < 1
) and time.time() - t0 < 20:
    rclpy.spin_once(node, timeout_sec=0.05)
print('matched', node.pub_imu.get_subscription_count(), node.pub_est.get_subscription_count())
msgs = []
for i in range(20000):
    m = Imu()
    m.header.frame_id = 'imu_link'
    ns = 10**9 + i * 1_000_000
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(ns, 10**9)
    th = 0.1 * math.sin(i * 0.001)
    m.angular_velocity.x = 0.01
    m.linear_acceleration.y = 9.80665 * math.sin(th)
    m.linear_acceleration.z = 9.80665 * math.cos(th)
    m.angular_velocity_covariance[0] = 1e-6
    m.linear_acceleration_covariance[0] = 4e-3
    msgs.append(serialize_message(m))
for m in msgs[:2000]:
    node.take(m)
c0 = time.process_time()
for m in msgs[2000:]:
    node.take(m)
dt = time.process_time() - c0
us = dt / 18000 * 1e6
print(
    f'filter node ({node.est.kind}) take: {us:.2f} us of CPU per message, published {node.published}'
)
emit(
    'kf_take',
    dict(us=us, kind=node.est.kind),
    f'{us:.1f} us CPU per input message ({node.est.kind}, outputs matched)',
)
sub.kill()
