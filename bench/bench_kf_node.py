"""Message rate the balancin_kf node sustains in its own process with zero loss.

Starts ``python -m balancin_kf.node`` as a subprocess (private ROS domain,
loopback DDS), then from this process publishes imu/data_raw at increasing
rates for a few seconds each and counts imu/data coming back (matched by
stamp).  Prints rate vs loss and the highest zero-loss rate; asserts nothing.

    ./env.sh python bench/bench_kf_node.py [--seconds 3] [--rates 500,1000,2000,4000]

Caveats: on a 2-core machine this process (publisher + counter, Python) and
the node share the CPU, so at the top rates the bench itself may be the
bottleneck: the achieved send rate is printed next to the requested one.
"""

import argparse
import math
import os
import subprocess
import sys
import time

from balancin_common import dds

G = 9.80665


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--seconds', type=float, default=3.0)
    ap.add_argument('--rates', default='500,1000,2000,4000')
    a = ap.parse_args()
    rates = [float(r) for r in a.rates.split(',')]

    dds.apply_defaults()
    os.environ.setdefault('ROS_DOMAIN_ID', str(150 + os.getpid() % 60))
    import rclpy
    from rclpy.experimental import EventsExecutor
    from sensor_msgs.msg import Imu

    from balancin_common.runtime import SENSOR_QOS

    node_proc = subprocess.Popen(
        [
            sys.executable,
            '-m',
            'balancin_kf.node',
            '--ros-args',
            '--log-level',
            'error',
            '-p',
            'max_gap:=10.0',
        ],
        env=dict(os.environ),
    )
    rclpy.init()
    print(
        f'node: python -m balancin_kf.node (pid {node_proc.pid}); {a.seconds:g} s per rate',
        flush=True,
    )
    bench = rclpy.create_node('bench_kf_node')
    pub = bench.create_publisher(Imu, 'imu/data_raw', SENSOR_QOS)
    got = set()

    def on_out(msg):
        got.add(msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec)

    bench.create_subscription(Imu, 'imu/data', on_out, SENSOR_QOS)
    # one thread: publishing paced by spinning the receive side while waiting
    # (spinning the executor in a second thread received nothing here)
    ex = EventsExecutor()
    ex.add_node(bench)

    def spin_for(seconds):
        end = time.perf_counter() + seconds
        while True:
            left = end - time.perf_counter()
            if left <= 0:
                return
            ex.spin_once(timeout_sec=left)

    try:
        t0 = time.monotonic()
        while pub.get_subscription_count() < 1 or bench.count_publishers('imu/data') < 1:
            if time.monotonic() - t0 > 20 or node_proc.poll() is not None:
                print('node did not come up')
                return
            spin_for(0.05)
        spin_for(0.5)
        msg = Imu()
        msg.header.frame_id = 'imu_link'
        stamp_ns = 1_000_000_000_000
        results = []
        print(
            f'{"rate Hz":>9} {"sent":>7} {"sent Hz":>9} {"received":>9} {"lost":>6} {"loss %":>7}'
        )
        for rate in rates:
            n = int(rate * a.seconds)
            period_ns = int(round(1e9 / rate))
            sent = []
            start = time.perf_counter()
            for k in range(n):
                target = start + k / rate
                ex.spin_once(timeout_sec=0.0)  # take what came back
                left = target - time.perf_counter()
                if left > 0:
                    spin_for(left)
                stamp_ns += period_ns
                th = 0.1 * math.sin(stamp_ns * 1e-9)
                msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
                msg.angular_velocity.x = 0.1 * math.cos(stamp_ns * 1e-9) + 0.01
                msg.linear_acceleration.y = G * math.sin(th)
                msg.linear_acceleration.z = G * math.cos(th)
                pub.publish(msg)
                sent.append(stamp_ns)
            elapsed = time.perf_counter() - start
            deadline = time.monotonic() + 3.0  # drain
            while time.monotonic() < deadline and len(got) < len(sent):
                spin_for(0.05)
            spin_for(0.3)
            received = sum(1 for s in sent if s in got)
            got.clear()
            lost = n - received
            results.append((rate, lost))
            print(
                f'{rate:9.0f} {n:7d} {n / elapsed:9.0f} {received:9d} {lost:6d} {100.0 * lost / n:7.2f}',
                flush=True,
            )
        ok = [r for r, lost in results if lost == 0]
        print(f'highest zero-loss rate: {max(ok):.0f} Hz' if ok else 'no zero-loss rate')
    finally:
        node_proc.terminate()
        try:
            node_proc.wait(5)
        except subprocess.TimeoutExpired:
            node_proc.kill()
        ex.shutdown()
        bench.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()
